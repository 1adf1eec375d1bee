//! `--sss auto`: what it loads, where it sends queries, and that the mixture
//! of the model and the walk leaves no seam where a smooth object crosses the
//! thickness threshold.

use std::path::PathBuf;

use glam::{Affine3A, Vec3};
use sss::geometry::procedural::Shape;
use sss::inference::ModelSource;
use sss::render::scene::{Camera, Environment, Material, Object, Scene, SubsurfaceMedium, Surface};
use sss::render::{Method, RenderOptions, Renderer};

fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// One object of `medium` seen from +z at distance 4, lit by `environment`.
fn scene(shape: Shape, medium: SubsurfaceMedium, environment: Environment) -> Scene {
    Scene {
        source: PathBuf::from("test-auto"),
        camera: Camera {
            world_from_camera: Affine3A::from_translation(Vec3::new(0.0, 0.0, 4.0)),
            yfov: 30f32.to_radians(),
            aspect_ratio: Some(1.0),
        },
        objects: vec![Object {
            name: "object".into(),
            mesh: shape.mesh(64).unwrap(),
            material: 0,
            attributes: Default::default(),
        }],
        materials: vec![Material {
            name: "medium".into(),
            emission: Vec3::ZERO,
            surface: Surface::Subsurface(medium),
            textures: Default::default(),
        }],
        environment: Some(environment),
        punctual_lights: Vec::new(),
        images: Vec::new(),
    }
}

fn medium(sigma_t: f64, albedo: f64, g: f64, eta: f64) -> SubsurfaceMedium {
    SubsurfaceMedium {
        sigma_t: [sigma_t; 3],
        albedo: [albedo; 3],
        g,
        eta,
        roughness: 0.0,
    }
}

fn sphere() -> Shape {
    Shape::Sphere { radius: 1.0 }
}

/// Where the walk is cheaper than the model, or the medium is outside the
/// model's ranges, `auto` loads no model: a missing one is no error.
#[test]
fn auto_loads_no_model_where_nothing_asks_it() {
    let white = Environment::Constant(Vec3::ONE);
    for m in [
        medium(20.0, 0.5, 0.0, 1.33),
        medium(200.0, 0.9999, 0.5, 2.0),
        medium(200.0, 0.9999, -0.3, 1.33),
    ] {
        let s = scene(sphere(), m, white.clone());
        let options = RenderOptions {
            model: ModelSource::Dir(PathBuf::from("/nonexistent/model")),
            ..RenderOptions::fixed(Method::Auto, [8, 8], 2, 1, ModelSource::Dir(model_dir()))
        };
        let mut renderer = Renderer::new(&s, options).expect("no model is needed");
        let (_, stats) = renderer.render().unwrap();
        assert_eq!(stats.backend, None);
        assert!(stats.sss.queries > 0);
        assert_eq!(stats.sss.auto_learned, 0);
    }
}

/// A dense, barely absorbing medium on a sphere many kernels wide goes to
/// the model; and the model's absence is then an error that names it.
#[test]
fn auto_asks_the_model_for_dense_media() {
    let s = scene(
        sphere(),
        medium(200.0, 0.9999, 0.5, 1.33),
        Environment::Constant(Vec3::ONE),
    );
    let options = RenderOptions::fixed(Method::Auto, [16, 16], 4, 1, ModelSource::Dir(model_dir()));
    let mut renderer = Renderer::new(&s, options.clone()).unwrap();
    let (_, stats) = renderer.render().unwrap();
    assert!(stats.backend.is_some());
    assert!(stats.sss.learned_share() > 0.95, "{}", stats.sss.learned_share());
    let missing = RenderOptions {
        model: ModelSource::Dir(PathBuf::from("/nonexistent/model")),
        ..options
    };
    let err = Renderer::new(&s, missing).err().expect("the model is needed");
    assert!(err.to_string().contains("/nonexistent/model"), "{err}");
}

/// Mean and standard error of `pixels` (one channel) in rings of the image
/// about its centre, out to `rings` rings over `radius` pixels.
fn ring_means(pixels: &[Vec3], size: usize, radius: f64, rings: usize) -> Vec<(f64, f64)> {
    let mut values = vec![Vec::new(); rings];
    for (i, p) in pixels.iter().enumerate() {
        let (x, y) = ((i % size) as f64 + 0.5, (i / size) as f64 + 0.5);
        let r = ((x - 0.5 * size as f64).powi(2) + (y - 0.5 * size as f64).powi(2)).sqrt() / radius;
        if r < 1.0 {
            values[(r * rings as f64) as usize].push(f64::from(p.x));
        }
    }
    values
        .iter()
        .map(|v| {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
            (mean, (var / n).sqrt())
        })
        .collect()
}

/// A lens (an ellipsoid 0.04 thick at its centre, 0 at its rim) lit from
/// behind: light crosses its rim more than its centre, and its far side is
/// beyond the kernel everywhere but at the very rim, so the thickness crosses
/// `auto`'s threshold over a band of rings and part of the lens goes to the
/// model, part to the walk. Per ring, `auto` lies
/// between the two (it is their mixture). A hard switch would step by the
/// whole gap between them from one ring to the next; `auto`'s ramp spreads
/// the change over several rings, so no step of `auto` exceeds the larger of
/// the two methods' own steps by more than 45% of their gap, plus 4 standard
/// errors.
#[test]
fn no_seam_where_a_smooth_object_crosses_the_threshold() {
    let lens = Shape::Superquadric {
        exponents: (1.0, 1.0),
        half_extents: Vec3::new(1.0, 1.0, 0.02),
    };
    // The centre is 16 transport free paths thick, at the top of the
    // opacity ramp (6 to 16); where the lens is under 6 (r > 0.93) everything
    // goes to the walk.
    let m = medium(400.0, 0.999, 0.0, 1.33);
    // Bright behind the lens (z < 0), dark in front: what is seen is transmitted.
    let behind = Environment::Map {
        width: 4,
        height: 1,
        texels: vec![Vec3::ZERO, Vec3::ONE, Vec3::ONE, Vec3::ZERO],
        strength: 1.0,
    };
    let s = scene(lens, m, behind);
    let size = 48;
    // The lens (radius 1) fills radius 1 / tan(15 deg) / 4 of the half-image.
    let radius = 0.5 * size as f64 / (4.0 * 15f64.to_radians().tan());
    let rings = 12;
    let profile = |method| {
        let options = RenderOptions {
            threads: rayon::current_num_threads(),
            ..RenderOptions::fixed(method, [size as u32; 2], 64, 3, ModelSource::Dir(model_dir()))
        };
        let mut renderer = Renderer::new(&s, options).unwrap();
        let (film, stats) = renderer.render().unwrap();
        (ring_means(&film.pixels(), size, 0.95 * radius, rings), stats)
    };
    let (auto, stats) = profile(Method::Auto);
    let share = stats.sss.learned_share();
    assert!(
        share > 0.1 && share < 0.9,
        "auto sent {share} to the model: no crossing to test"
    );
    let (learned, _) = profile(Method::Learned);
    let (walk, _) = profile(Method::Volpath);
    for i in 0..rings {
        let ((a, sa), (l, sl), (w, sw)) = (auto[i], learned[i], walk[i]);
        let slack = 4.0 * (sa * sa + sl.max(sw).powi(2)).sqrt();
        eprintln!("ring {i}: auto {a:.4} +- {sa:.4}, learned {l:.4} +- {sl:.4}, walk {w:.4} +- {sw:.4}");
        assert!(
            a >= l.min(w) - slack && a <= l.max(w) + slack,
            "ring {i}: auto {a} is not between learned {l} and the walk {w}"
        );
        if i > 0 {
            let step = |p: &[(f64, f64)]| (p[i].0 - p[i - 1].0).abs();
            let gap = |j: usize| (learned[j].0 - walk[j].0).abs();
            let noise = 4.0 * (sa * sa + auto[i - 1].1.powi(2)).sqrt();
            let bound = step(&learned).max(step(&walk)) + 0.45 * gap(i).max(gap(i - 1)) + noise;
            assert!(
                step(&auto) <= bound,
                "rings {}-{i}: auto steps by {}, past {bound} (learned {}, the walk {})",
                i - 1,
                step(&auto),
                step(&learned),
                step(&walk)
            );
        }
    }
}

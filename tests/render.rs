//! The renderer's physics and bookkeeping, on scenes built in code: the
//! furnace (no energy gain, volpath exact), method agreement on a sphere,
//! the metallic-roughness BRDF's furnace, determinism across thread counts, the stratified sampler's gain and its
//! agreement with independent sampling, skipping what a scene does not use, and
//! the `render` binary's refusal of bad arguments.

use std::path::PathBuf;

use glam::{Affine3A, Vec3};
use sss::geometry::procedural::Shape;
use sss::inference::{BackendChoice, ModelSource};
use sss::render::metallic_roughness::MetallicRoughness;
use sss::render::sampler::SamplerKind;
use sss::render::scene::{Camera, Environment, Material, Object, Scene, SubsurfaceMedium, Surface};
use sss::render::{Method, RenderOptions, Renderer};

fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models")
}

fn options(method: Method, spp: u32, size: u32) -> RenderOptions {
    RenderOptions::fixed(method, [size; 2], spp, 7, ModelSource::Dir(model_dir()))
}

/// A camera at distance 4 on +z looking at the origin, framing a unit sphere.
fn camera() -> Camera {
    Camera {
        world_from_camera: Affine3A::from_translation(Vec3::new(0.0, 0.0, 4.0)),
        yfov: 32f32.to_radians(),
        aspect_ratio: Some(1.0),
    }
}

/// A unit SSS sphere alone in a constant environment.
fn sphere_scene(medium: SubsurfaceMedium, environment: f32) -> Scene {
    Scene {
        source: PathBuf::from("test-sphere"),
        camera: camera(),
        objects: vec![Object {
            name: "sphere".into(),
            mesh: Shape::Sphere { radius: 1.0 }.mesh(48).unwrap(),
            material: 0,
            attributes: Default::default(),
        }],
        materials: vec![Material {
            name: "medium".into(),
            emission: Vec3::ZERO,
            surface: Surface::Subsurface(medium),
            textures: Default::default(),
        }],
        environment: Some(Environment::Constant(Vec3::splat(environment))),
        punctual_lights: Vec::new(),
        images: Vec::new(),
    }
}

/// Mean and standard error of the pixels that see the sphere (the centre disc).
fn disc_mean(pixels: &[Vec3], size: u32, channel: usize) -> (f64, f64) {
    let c = size as f32 / 2.0;
    let values: Vec<f64> = (0..size * size)
        .filter(|&i| {
            let (x, y) = ((i % size) as f32 + 0.5 - c, (i / size) as f32 + 0.5 - c);
            (x * x + y * y).sqrt() < 0.6 * c
        })
        .map(|i| f64::from(pixels[i as usize][channel]))
        .collect();
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn render(scene: &Scene, options: RenderOptions) -> (Vec<Vec3>, sss::render::RenderStats) {
    let mut renderer = Renderer::new(scene, options).unwrap();
    let (film, stats) = renderer.render().unwrap();
    (film.pixels(), stats)
}

/// Furnace: albedo 1, eta 1, white environment. Every method returns at most
/// the environment's radiance; volpath returns it within noise.
#[test]
fn furnace_no_energy_gain() {
    let medium = SubsurfaceMedium {
        sigma_t: [10.0; 3],
        albedo: [1.0; 3],
        g: 0.0,
        eta: 1.0,
        roughness: 0.0,
    };
    let scene = sphere_scene(medium, 1.0);
    for method in Method::ALL {
        let (pixels, stats) = render(&scene, options(method, 16, 24));
        let (mean, se) = disc_mean(&pixels, 24, 1);
        eprintln!("furnace {method}: {mean:.4} +- {se:.4}; {}", stats.summary());
        assert!(pixels.iter().all(|p| p.is_finite()), "{method}: non-finite pixel");
        assert!(mean <= 1.0 + 4.0 * se + 1e-6, "{method}: energy gain {mean} +- {se}");
        if method == Method::Volpath || method == Method::VolpathDiffuse {
            assert!((mean - 1.0).abs() <= 4.0 * se + 1e-6, "{method}: {mean} +- {se}");
        }
    }
}

/// A monochrome sphere in a uniform white environment: the exit direction
/// does not matter there, so volpath, volpath-diffuse and volpath-poly (the
/// quadric is exact) agree within noise; learned and the diffusion baselines
/// are reported against volpath.
#[test]
fn methods_agree_on_a_sphere() {
    let medium = SubsurfaceMedium {
        sigma_t: [20.0; 3],
        albedo: [0.95; 3],
        g: 0.5,
        eta: 1.33,
        roughness: 0.0,
    };
    let scene = sphere_scene(medium, 1.0);
    let size = 24;
    let results: Vec<(Method, f64, f64)> = Method::ALL
        .into_iter()
        .map(|method| {
            let (pixels, stats) = render(&scene, options(method, 48, size));
            let (mean, se) = disc_mean(&pixels, size, 0);
            eprintln!("sphere {method}: {mean:.4} +- {se:.4}; {}", stats.summary());
            (method, mean, se)
        })
        .collect();
    let &(_, reference, reference_se) = results.iter().find(|r| r.0 == Method::Volpath).unwrap();
    for &(method, mean, se) in &results {
        let combined = (se * se + reference_se * reference_se).sqrt();
        let relative = (mean - reference) / reference;
        eprintln!(
            "{method} vs volpath: relative error {relative:+.4} ({:.1} combined SE)",
            (mean - reference) / combined
        );
        if method == Method::Learned {
            // Reported; the bound only catches a broken pipeline.
            assert!(relative.abs() < 0.25, "learned vs volpath: {relative}");
        } else if method.is_diffusion() {
            // Reported; measured -11% (diffusion) and -25% (pbd): their planar
            // profiles reach past a sphere of 20 mean free paths. Their
            // accuracy is tested against adding-doubling (rust/diffusion).
            assert!(relative.abs() < 0.4, "{method} vs volpath: {relative}");
        } else {
            assert!(
                (mean - reference).abs() <= 4.0 * combined,
                "{method}: {mean} vs {reference} +- {combined}"
            );
        }
    }
}

/// Same seed and spp give the same image on 1 and 2 threads, for every method
/// (chromatic medium: the channel split is exercised).
#[test]
fn deterministic_across_thread_counts() {
    let medium = SubsurfaceMedium {
        sigma_t: [8.0, 12.0, 20.0],
        albedo: [0.9, 0.8, 0.95],
        g: 0.3,
        eta: 1.4,
        roughness: 0.0,
    };
    let scene = sphere_scene(medium, 1.0);
    for method in Method::ALL {
        let images: Vec<Vec<Vec3>> = [1, 2]
            .into_iter()
            .map(|threads| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| render(&scene, options(method, 4, 16)).0)
            })
            .collect();
        assert!(
            images[0] == images[1],
            "{method}: images differ between 1 and 2 threads"
        );
        assert!(
            images[0].iter().any(|p| p.x != p.z),
            "{method}: chromatic medium rendered grey"
        );
    }
}

/// Glass of eta 1 that absorbs (Beer-Lambert) in a white environment: the
/// ray through the centre crosses the unit sphere along a chord of 2, so the
/// centre pixel is exp(-2 sigma_a) per channel, to 0.2% (the pixel's rays
/// cross chords at least 1.9988 long).
#[test]
fn absorbing_glass_follows_beer_lambert() {
    let mut scene = sphere_scene(PLAIN_MEDIUM, 1.0);
    let sigma_a = Vec3::new(0.5, 1.0, 2.0);
    scene.materials[0].surface = Surface::Dielectric {
        eta: 1.0,
        absorption: sigma_a,
        roughness: 0.0,
    };
    let size = 33;
    let (pixels, _) = render(&scene, options(Method::Volpath, 4, size));
    let centre = pixels[(size * size / 2) as usize];
    let expected = (-2.0 * sigma_a).exp();
    assert!(
        ((centre - expected) / expected).abs().max_element() < 2e-3,
        "{centre} vs {expected}"
    );
}

/// A white metallic-roughness sphere in a white furnace, as a conductor and
/// as a dielectric layer over a white base, from roughness 0.05 to 1: the
/// disc returns the environment within 4 standard errors and 0.5%, neither
/// gaining nor losing (single-scattering GGX alone would lose 7-69% at
/// normal incidence from roughness 0.5 on).
#[test]
fn glossy_sphere_in_a_furnace_keeps_its_energy() {
    let mut scene = sphere_scene(PLAIN_MEDIUM, 1.0);
    let size = 24;
    for roughness in [0.05, 0.3, 0.6, 1.0] {
        for metallic in [1.0, 0.0] {
            let brdf = MetallicRoughness::new(Vec3::ONE, metallic, roughness, 1.5, 1.0, Vec3::ONE);
            scene.materials[0].surface = Surface::Glossy(Box::new(brdf));
            let (pixels, _) = render(&scene, options(Method::Volpath, 16, size));
            assert!(pixels.iter().all(|p| p.is_finite()));
            let (mean, se) = disc_mean(&pixels, size, 1);
            eprintln!("glossy furnace r {roughness} m {metallic}: {mean:.4} +- {se:.4}");
            assert!(
                (mean - 1.0).abs() <= 4.0 * se + 5e-3,
                "r {roughness} m {metallic}: {mean} +- {se}"
            );
        }
    }
}

/// Rough boundaries in a white furnace, from roughness 0.05 to 1: a
/// non-absorbing medium of index 1.33 behind a GGX interface returns the
/// environment by every method that walks (within 4 standard errors and
/// 0.5%), and no method gains more than noise or loses more than 5%; so does
/// clear glass of index 1.5. The single-scattering interface alone would
/// lose 0.4-22% per crossing (`volpath::interface`), compounded over the
/// internal reflections.
#[test]
fn rough_boundaries_in_a_furnace_keep_their_energy() {
    let size = 24;
    for roughness in [0.05, 0.3, 0.53, 1.0] {
        let medium = SubsurfaceMedium {
            sigma_t: [10.0; 3],
            albedo: [1.0; 3],
            g: 0.0,
            eta: 1.33,
            roughness,
        };
        let mut scene = sphere_scene(medium, 1.0);
        for method in Method::ALL {
            let (pixels, stats) = render(&scene, options(method, 16, size));
            assert!(pixels.iter().all(|p| p.is_finite()), "{method}: non-finite pixel");
            let (mean, se) = disc_mean(&pixels, size, 1);
            eprintln!(
                "rough furnace r {roughness} {method}: {mean:.4} +- {se:.4}; {}",
                stats.summary()
            );
            assert!(
                mean <= 1.0 + 4.0 * se + 1e-6,
                "r {roughness} {method}: energy gain {mean} +- {se}"
            );
            // A planar profile loses what its tail would carry past a finite
            // object: measured, not bounded, for the diffusion baselines.
            if !method.is_diffusion() {
                assert!(mean >= 0.95 - 4.0 * se, "r {roughness} {method}: loses {mean} +- {se}");
            }
            if method.walks_mesh() && method != Method::Auto {
                assert!(
                    (mean - 1.0).abs() <= 4.0 * se + 5e-3,
                    "r {roughness} {method}: {mean} +- {se}"
                );
            }
        }
        scene.materials[0].surface = Surface::Dielectric {
            eta: 1.5,
            absorption: Vec3::ZERO,
            roughness: roughness as f32,
        };
        let (pixels, _) = render(&scene, options(Method::Volpath, 16, size));
        let (mean, se) = disc_mean(&pixels, size, 1);
        eprintln!("rough glass furnace r {roughness}: {mean:.4} +- {se:.4}");
        assert!(
            (mean - 1.0).abs() <= 4.0 * se + 5e-3,
            "glass r {roughness}: {mean} +- {se}"
        );
    }
}

/// A medium for tests that need some SSS material on the sphere.
const PLAIN_MEDIUM: SubsurfaceMedium = SubsurfaceMedium {
    sigma_t: [10.0; 3],
    albedo: [0.9; 3],
    g: 0.0,
    eta: 1.0,
    roughness: 0.0,
};

/// A scene without subsurface materials loads no model and precomputes
/// nothing: it renders with the model folder pointing nowhere and the ONNX
/// backend requested. The same settings fail on an SSS scene, so the test can fail.
#[test]
fn no_subsurface_loads_no_model() {
    let mut scene = sphere_scene(PLAIN_MEDIUM, 1.0);
    let mut o = options(Method::Learned, 2, 8);
    o.model = ModelSource::Dir(PathBuf::from("/nonexistent/model"));
    o.backend = BackendChoice::Onnx;
    let err = Renderer::new(&scene, o.clone())
        .err()
        .expect("an SSS scene needs the model");
    assert!(err.to_string().contains("/nonexistent/model"), "{err}");
    scene.materials[0].surface = Surface::Diffuse {
        albedo: Vec3::splat(0.5),
    };
    let mut renderer = Renderer::new(&scene, o).unwrap();
    let (film, stats) = renderer.render().unwrap();
    assert_eq!(stats.backend, None);
    assert_eq!(stats.sss.queries, 0);
    // A white-lit diffuse sphere of albedo 0.5 in a white furnace: exactly 0.5 on average.
    let (mean, se) = disc_mean(&film.pixels(), 8, 0);
    assert!((mean - 0.5).abs() < 4.0 * se + 1e-3, "{mean} +- {se}");
}

/// A diffuse sphere of albedo 0.5 in a white furnace is 0.5 in every pixel
/// of its disc, so each pixel's error is known. At 16 spp the stratified
/// sampler's mean squared error is under 0.7 of independent sampling's (it was
/// 0.22: the light and lobe samples of the first bounces are a net per
/// pixel); and both are unbiased, their disc means within 4 standard
/// errors of 0.5.
#[test]
fn zsobol_lowers_the_error_of_a_furnace_and_keeps_its_mean() {
    let mut scene = sphere_scene(PLAIN_MEDIUM, 1.0);
    scene.materials[0].surface = Surface::Diffuse {
        albedo: Vec3::splat(0.5),
    };
    let size = 32;
    let mse = |sampler: SamplerKind| {
        let mut o = options(Method::Volpath, 16, size);
        o.sampler = sampler;
        let (pixels, _) = render(&scene, o);
        let (mean, se) = disc_mean(&pixels, size, 0);
        assert!((mean - 0.5).abs() < 4.0 * se + 1e-4, "{sampler}: {mean} +- {se}");
        let c = size as f32 / 2.0;
        let disc: Vec<f64> = (0..size * size)
            .filter(|&i| {
                let (x, y) = ((i % size) as f32 + 0.5 - c, (i / size) as f32 + 0.5 - c);
                (x * x + y * y).sqrt() < 0.6 * c
            })
            .map(|i| (f64::from(pixels[i as usize].x) - 0.5).powi(2))
            .collect();
        disc.iter().sum::<f64>() / disc.len() as f64
    };
    let (stratified, independent) = (mse(SamplerKind::ZSobol), mse(SamplerKind::Independent));
    eprintln!("furnace MSE: zsobol {stratified:.3e}, independent {independent:.3e}");
    assert!(
        stratified < 0.7 * independent,
        "zsobol {stratified} vs independent {independent}"
    );
}

/// The two samplers render the tiny scene (floor, area light, SSS objects)
/// alike, per method: block means within 5 combined standard errors plus 1%.
#[test]
fn the_samplers_agree_on_the_tiny_scene() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scene = sss::render::gltf_scene::load(&root.join("scenes/tiny.gltf"), &Default::default()).unwrap();
    let (width, height) = (48, 36);
    for method in [Method::Learned, Method::Volpath] {
        let blocks: Vec<Vec<(f64, f64)>> = SamplerKind::ALL
            .into_iter()
            .map(|sampler| {
                let mut o = options(method, 32, width);
                o.height = height;
                o.sampler = sampler;
                let (pixels, _) = render(&scene, o);
                block_means(&pixels, width as usize, height as usize, 12)
            })
            .collect();
        for (i, (&(a, sa), &(b, sb))) in blocks[0].iter().zip(&blocks[1]).enumerate() {
            let tolerance = 5.0 * (sa * sa + sb * sb).sqrt() + 0.01 * b;
            assert!(
                (a - b).abs() <= tolerance,
                "{method}: block {} channel {}: zsobol {a} vs independent {b} (tolerance {tolerance})",
                i / 3,
                i % 3
            );
        }
    }
}

/// Block means (12 x 12 pixel blocks) of an image per channel, with the
/// standard error of each from the spread of its pixels.
fn block_means(pixels: &[Vec3], width: usize, height: usize, block: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for by in (0..height).step_by(block) {
        for bx in (0..width).step_by(block) {
            let block_pixels: Vec<Vec3> = (by..(by + block).min(height))
                .flat_map(|y| (bx..(bx + block).min(width)).map(move |x| pixels[y * width + x]))
                .collect();
            for c in 0..3 {
                let values: Vec<f64> = block_pixels.iter().map(|p| f64::from(p[c])).collect();
                let n = values.len() as f64;
                let mean = values.iter().sum::<f64>() / n;
                let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
                out.push((mean, (var / n).sqrt()));
            }
        }
    }
    out
}

/// Asserts that every 12 x 12 block mean of `pixels` lies within 5 standard
/// errors (from the block's own pixels) plus 2% of `expected`'s; returns the
/// worst block's share of its tolerance.
fn assert_blocks_match(pixels: &[Vec3], expected: &[Vec3], width: u32, height: u32, what: &str) -> f64 {
    let got = block_means(pixels, width as usize, height as usize, 12);
    let want = block_means(expected, width as usize, height as usize, 12);
    let mut worst: f64 = 0.0;
    for (i, (&(g, se), &(r, _))) in got.iter().zip(&want).enumerate() {
        let tolerance = 5.0 * se + 0.02 * r;
        worst = worst.max((g - r).abs() / tolerance.max(1e-9));
        assert!(
            (g - r).abs() <= tolerance,
            "{what}: block {} channel {}: {g} vs reference {r} (tolerance {tolerance})",
            i / 3,
            i % 3
        );
    }
    worst
}

/// The tiny scene per method at 32 spp against stored 512-spp references
/// (tests/reference, made by the command in its README). Tolerance per 12 x 12
/// block and channel: 5 standard errors of the block mean (the spread of its
/// pixels, which also holds image structure, so it is conservative) plus 2%
/// of the reference. On the machine that made the references the low-spp
/// image is a prefix of the same sample streams, so a change of method,
/// Fresnel, MIS or scaling by a few percent shows up as a failure.
#[test]
fn tiny_scene_matches_stored_references() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scene = sss::render::gltf_scene::load(&root.join("scenes/tiny.gltf"), &Default::default()).unwrap();
    let (width, height) = (48, 36);
    for method in Method::ALL {
        let reference = root.join(format!("tests/reference/tiny-{method}.exr"));
        let (w, h, expected) = sss::render::film::read_exr(&reference).unwrap();
        assert_eq!((w, h), (width, height), "{}", reference.display());
        let mut o = options(method, 32, width);
        o.height = height;
        o.seed = 9;
        let (pixels, _) = render(&scene, o);
        let worst = assert_blocks_match(&pixels, &expected, width, height, method.name());
        eprintln!("{method}: worst block at {worst:.2} of its tolerance");
    }
}

/// A textured Lambertian floor (nearest-filtered, repeating checker) and a
/// clay box under an area light, at 64 spp, against Mitsuba 3's render of
/// the same file at 1024 spp (tests/reference/textured-mitsuba.exr, made by
/// bench/eval/textured_reference.py, which reads the texture through its own
/// glTF reader): every 12 x 12 block within 5 standard errors plus 2%. A
/// flipped v, a linear instead of an sRGB decode or a shifted texel centre
/// each move blocks of the checker by far more.
#[test]
fn a_textured_scene_agrees_with_mitsuba() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scene = sss::render::gltf_scene::load(&root.join("scenes/textured.gltf"), &Default::default()).unwrap();
    let (width, height) = (160, 120);
    let reference = root.join("tests/reference/textured-mitsuba.exr");
    let (w, h, expected) = sss::render::film::read_exr(&reference).unwrap();
    assert_eq!((w, h), (width, height), "{}", reference.display());
    let mut o = options(Method::Volpath, 64, width);
    o.height = height;
    let (pixels, _) = render(&scene, o);
    let worst = assert_blocks_match(&pixels, &expected, width, height, "textured against Mitsuba");
    eprintln!("textured against Mitsuba: worst block at {worst:.2} of its tolerance");
}

/// Descriptor features beyond the model's training range are clamped (and
/// counted), not extrapolated: a sphere far smaller than the medium's kernel
/// has curvature coefficients of many training standard deviations.
#[test]
fn out_of_range_descriptors_are_clamped() {
    let range = sss::inference::ModelFiles::open(&model_dir())
        .unwrap()
        .training_range(sss::render::sss::TRAINING_SIGMAS);
    assert_eq!(range.len(), sss::dataset::FEATURES.len());
    assert!(range
        .iter()
        .all(|&(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi));
    let medium = |sigma_t: f64| SubsurfaceMedium {
        sigma_t: [sigma_t; 3],
        albedo: [0.9; 3],
        g: 0.0,
        eta: 1.0,
        roughness: 0.0,
    };
    let (_, dense) = render(&sphere_scene(medium(20.0), 1.0), options(Method::Learned, 2, 8));
    assert_eq!(
        dense.sss.clamped_features, 0,
        "a unit sphere at sigma_t 20 is inside the range"
    );
    let (pixels, thin) = render(&sphere_scene(medium(0.05), 1.0), options(Method::Learned, 2, 8));
    assert!(thin.sss.clamped_features > 0, "{:?}", thin.sss);
    assert!(pixels.iter().all(|p| p.is_finite() && p.max_element() <= 1.5));
}

/// The `render` binary refuses bad arguments and files in one line that names
/// them, before it loads anything, and never panics.
#[test]
fn render_cli_refuses_bad_input() {
    let missing = std::env::temp_dir().join(format!("sss-render-cli-{}/none.gltf", std::process::id()));
    let cases: [(&[&str], &str); 8] = [
        (&["--env", "1,x,2"], "--env 1,x,2"),
        (&["--env", "1,1,1", "--env-strength", "nan"], "strength NaN"),
        (&["--env", "1,-1,1"], "colour [1, -1, 1]"),
        (&["--spp", "0"], "--spp"),
        (&["--res", "0"], "--res 0"),
        (&["--time-budget", "nan"], "--time-budget NaN"),
        (&["--time-budget", "1e300"], "at most"),
        (&[missing.to_str().unwrap()], "none.gltf"),
    ];
    for (args, needle) in cases {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_render"))
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            stderr.contains(needle) && !stderr.contains("panicked"),
            "{args:?}: {stderr}"
        );
    }
}

/// `render` takes its model from the binary, so it renders the learned
/// method from a folder that holds no `models/`; `--model` still overrides
/// it, and a folder without a model is named in the error. `--out` names
/// the images as given, dots and all, or the scene's inside a folder.
#[test]
fn render_finds_its_model_from_any_folder() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let folder = std::env::temp_dir().join(format!("sss-render-anywhere-{}", std::process::id()));
    std::fs::create_dir_all(&folder).unwrap();
    let scene = root.join("scenes/tiny.gltf");
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_render"))
            .current_dir(&folder)
            .arg(&scene)
            .args(["--sss", "learned", "--spp", "1", "--res", "8", "6", "--out", "image"])
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(folder.join("image.exr").is_file());
    let out = run(&["--model", root.join("models").to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A dot in the name is part of it; a trailing .exr is the format's.
    let cases = [
        ("cell-0.25", "cell-0.25"),
        ("named.exr", "named"),
        ("upper.EXR", "upper"),
        ("renders/", "renders/tiny"),
    ];
    for (name, written) in cases {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_render"))
            .current_dir(&folder)
            .arg(&scene)
            .args(["--sss", "volpath", "--spp", "1", "--res", "8", "6", "--out", name])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        for extension in ["exr", "png"] {
            let path = folder.join(format!("{written}.{extension}"));
            assert!(path.is_file(), "--out {name} did not write {}", path.display());
        }
    }
    let out = run(&["--model", "no-such-model"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("no-such-model/model.json"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&folder).unwrap();
}

//! Scenes: the committed scenes against the code that writes them, the writer
//! against the loader, and the loader against broken files.

use std::path::{Path, PathBuf};

use glam::{Affine3A, Vec3};
use serde_json::{json, Value};
use sss::geometry::procedural::Shape;
use sss::geometry::TriangleMesh;
use sss::render::gltf_scene::{load, EnvironmentOverride, EnvironmentSource, LoadOptions};
use sss::render::scene::{Environment, PunctualLight, Scene, SubsurfaceMedium, Surface};
use sss::scenes;
use sss::scenes::writer::{MaterialSpec, SceneBuilder, SurfaceSpec, VolumeSpec};

fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sss-render-scene-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn committed(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(name)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1.0)
}

#[test]
fn committed_scenes_are_what_the_code_writes() {
    let dir = temp_dir("regenerate");
    for (name, scene) in scenes::all().unwrap() {
        scene.write(&dir.join(format!("{name}.gltf"))).unwrap();
        for file in [format!("{name}.gltf"), format!("{name}.bin")] {
            let fresh = std::fs::read(dir.join(&file)).unwrap();
            let kept = std::fs::read(committed(&file)).unwrap_or_default();
            assert!(fresh == kept, "scenes/{file} differs from the code: run `sss scenes`");
        }
        assert!(std::fs::metadata(dir.join(format!("{name}.bin"))).unwrap().len() < 1_500_000);
    }
    // A second write gives the same bytes.
    let (name, scene) = scenes::all().unwrap().swap_remove(0);
    let path = dir.join("again.gltf");
    scene.write(&path).unwrap();
    let first = std::fs::read(dir.join(format!("{name}.bin"))).unwrap();
    assert_eq!(std::fs::read(path.with_extension("bin")).unwrap(), first);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn load_committed(name: &str) -> Scene {
    load(&committed(&format!("{name}.gltf")), &LoadOptions::default()).unwrap()
}

fn media(scene: &Scene) -> Vec<SubsurfaceMedium> {
    let used = scene.objects.iter().map(|o| &scene.materials[o.material].surface);
    used.filter_map(|s| match s {
        Surface::Subsurface(m) => Some(*m),
        _ => None,
    })
    .collect()
}

#[test]
fn committed_scenes_load() {
    let default = load_committed("default");
    let sss = media(&default);
    assert_eq!(sss.len(), 4);
    for m in &sss {
        assert!(close(m.g, 0.9), "g = {}", m.g);
        assert!(m.albedo.iter().all(|&a| a > 0.8), "{m:?}");
        assert!(m.sigma_t.iter().all(|&s| (2000.0..=5000.0).contains(&s)), "{m:?}");
        assert!((1.33..=1.5).contains(&(m.eta as f32)), "{m:?}");
    }
    // Everything but the light rests on the floor, whose top is at y = 0.
    for object in &default.objects {
        let (lo, hi) = object.mesh.bounds();
        match object.name.as_str() {
            "floor/floor" => assert!(hi.y.abs() < 1e-5, "floor top {}", hi.y),
            "light/light" => assert!(lo.y > 0.5),
            name => assert!(lo.y.abs() < 1e-4, "{name} bottom at {}", lo.y),
        }
    }
    assert!(matches!(default.environment, Some(Environment::Constant(c)) if c == Vec3::splat(0.08)));
    assert_eq!(default.camera.aspect_ratio, Some(4.0 / 3.0));
    let forward = default.camera.world_from_camera.transform_vector3(Vec3::NEG_Z);
    assert!((forward.y + 0.5).abs() < 1e-5, "30 degrees down: {forward}");

    let furnace = load_committed("furnace");
    assert_eq!(furnace.objects.len(), 1);
    let expected = SubsurfaceMedium {
        sigma_t: [10.0; 3],
        albedo: [1.0; 3],
        g: 0.0,
        eta: 1.0,
        roughness: 0.0,
    };
    assert_eq!(media(&furnace), [expected]);
    assert!(matches!(furnace.environment, Some(Environment::Constant(c)) if c == Vec3::ONE));
    assert!(furnace.punctual_lights.is_empty());

    let sphere = load_committed("sphere");
    let [m] = media(&sphere)[..] else { panic!() };
    assert!(m.is_monochrome() && m.sigma_t[0] == 20.0 && m.albedo[0] == 0.95 && m.g == 0.5 && m.eta == 1.33);
    assert!(matches!(
        sphere.punctual_lights[..],
        [PunctualLight::Directional { .. }]
    ));

    let no_sss = load_committed("no-sss");
    assert!(media(&no_sss).is_empty());
    assert!(no_sss.materials.iter().any(|m| m.surface
        == Surface::Dielectric {
            eta: 1.5,
            absorption: Vec3::ZERO,
            roughness: 0.0,
        }));

    let tiny = load_committed("tiny");
    assert_eq!(media(&tiny).len(), 1);
    assert!(tiny.objects.iter().map(|o| o.mesh.indices.len()).sum::<usize>() < 1000);

    // The gallery: what each image is meant to show must be in its file.
    let metals = load_committed("gallery-metals");
    let glossy = metals
        .materials
        .iter()
        .filter(|m| matches!(m.surface, Surface::Glossy(_)));
    assert_eq!(glossy.count(), 4);
    let rough = load_committed("gallery-rough");
    assert_eq!(
        media(&rough).iter().map(|m| m.roughness).collect::<Vec<_>>(),
        [0.0, 0.5, 1.0]
    );
    let textured = load_committed("gallery-textured");
    assert_eq!(textured.images.len(), 2);
    assert!(textured
        .materials
        .iter()
        .all(|m| m.textures.base_color.is_some() || m.emission != Vec3::ZERO));
    let viewer = load_committed("gallery-viewer");
    let [m] = media(&viewer)[..] else { panic!() };
    assert!((m.roughness - 0.53).abs() < 1e-6 && (m.eta - 1.38).abs() < 1e-6);
    // Framed from +z and lit by the white environment, as a viewer would.
    assert!(matches!(viewer.environment, Some(Environment::Constant(c)) if c == Vec3::ONE));
    assert!(viewer.camera.world_from_camera.translation.z > 0.0);
}

/// The evaluation scenes of Figs. 1, 10 and 11: what each is for must hold in
/// the committed files.
#[test]
fn evaluation_scenes_have_their_figures_properties() {
    let soap = load_committed("soap");
    let bars: Vec<_> = soap
        .objects
        .iter()
        .filter(|o| matches!(soap.materials[o.material].surface, Surface::Subsurface(_)))
        .collect();
    assert_eq!(bars.len(), 3);
    assert!(media(&soap)
        .iter()
        .all(|m| close(m.g, 0.9) && m.albedo.iter().all(|&a| a > 0.8)));
    for bar in bars {
        let mesh = &bar.mesh;
        assert!(mesh.topology().is_closed(), "{}", bar.name);
        let (lo, hi) = mesh.bounds();
        let height = hi.y - lo.y;
        assert!(lo.y.abs() < 1e-4, "{} bottom at {}", bar.name, lo.y);
        // Groove floors face up like the top but lie well below it.
        let engraved = mesh
            .positions
            .iter()
            .zip(&mesh.normals)
            .filter(|(p, n)| n.y > 0.95 && p.y > lo.y + 0.5 * height && p.y < hi.y - 0.05 * height)
            .count();
        assert!(engraved > 10, "{}: {engraved} vertices in grooves", bar.name);
    }

    let taper = load_committed("taper");
    let [m] = media(&taper)[..] else {
        panic!("{:?}", media(&taper))
    };
    assert!(m.is_monochrome() && m.g == 0.95 && m.albedo[0] == 0.99999 && m.eta == 1.5);
    let wedge = &taper.objects.iter().find(|o| o.name == "taper/taper").unwrap().mesh;
    let (lo, hi) = wedge.bounds();
    let thickness = |x: f32| {
        let near = wedge.positions.iter().filter(|p| (p.x - x).abs() < 1e-4);
        near.fold(0.0f32, |t, p| t.max(2.0 * p.z.abs()))
    };
    let optical = |x: f32| m.sigma_t[0] * f64::from(thickness(x));
    assert!(
        close(optical(lo.x), 100.0) && (optical(hi.x) - 1.0).abs() < 1e-3,
        "{}",
        optical(hi.x)
    );
    let emissive = taper
        .objects
        .iter()
        .filter(|o| taper.materials[o.material].emission == Vec3::splat(5.0));
    let black = taper.objects.iter().filter(|o| {
        let material = &taper.materials[o.material];
        material.emission == Vec3::ZERO && material.surface == Surface::Diffuse { albedo: Vec3::ZERO }
    });
    assert_eq!((emissive.count(), black.count()), (32, 32));
    assert!(taper.environment.is_none() && taper.punctual_lights.is_empty());

    let matrix = load_committed("matrix");
    let mut rows: Vec<(usize, Vec<(f32, f32)>)> = Vec::new();
    for object in &matrix.objects {
        if !matches!(matrix.materials[object.material].surface, Surface::Subsurface(_)) {
            continue;
        }
        let (lo, hi) = object.mesh.bounds();
        assert!(lo.y.abs() < 1e-4, "{} bottom at {}", object.name, lo.y);
        let entry = ((lo.x + hi.x) / 2.0, (hi - lo).max_element());
        match rows.iter_mut().find(|(material, _)| *material == object.material) {
            Some((_, row)) => row.push(entry),
            None => rows.push((object.material, vec![entry])),
        }
    }
    assert_eq!(rows.len(), 4);
    for (material, row) in &mut rows {
        assert_eq!(row.len(), 4, "material {material}");
        row.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(row.windows(2).all(|w| w[1].1 < 0.8 * w[0].1), "left to right: {row:?}");
    }
    let mut media = media(&matrix);
    media.dedup();
    let summary: Vec<_> = media
        .iter()
        .map(|m| (m.albedo[0], m.g, m.eta, m.is_monochrome()))
        .collect();
    assert_eq!(
        summary,
        [
            (0.6, 0.0, 1.0, true),
            (0.99, 0.0, 1.5, true),
            (0.99, 0.9, 1.5, true),
            (0.95, 0.9, 1.33, false)
        ]
    );
    assert!(matrix.camera.aspect_ratio.is_some_and(|a| a >= 4.0 / 3.0));
}

fn volume_spec() -> VolumeSpec {
    VolumeSpec {
        attenuation_color: Vec3::new(0.5, 0.4, 0.3),
        attenuation_distance: 0.1,
        multiscatter_color: Vec3::new(0.8, 0.7, 0.6),
        scatter_anisotropy: 0.2,
        ior: 1.4,
        roughness: 0.0,
    }
}

const EXACT: SubsurfaceMedium = SubsurfaceMedium {
    sigma_t: [30.0, 20.0, 10.0],
    albedo: [0.9, 0.8, 0.7],
    g: -0.3,
    eta: 1.2,
    roughness: 0.0,
};

/// Two SSS spheres (materials 0: volume, 1: extras) under an area light
/// (material 2), with a camera.
fn base_scene() -> SceneBuilder {
    let mut scene = SceneBuilder::new();
    let volume = scene.material(
        "jelly",
        &MaterialSpec {
            surface: SurfaceSpec::Volume(volume_spec()),
            emission: Vec3::ZERO,
        },
    );
    let exact = scene.material(
        "exact",
        &MaterialSpec {
            surface: SurfaceSpec::Medium(EXACT),
            emission: Vec3::ZERO,
        },
    );
    let light = scene.material("light", &MaterialSpec::emitter(Vec3::splat(5.0)));
    let ball = Shape::Sphere { radius: 0.5 }.mesh(3).unwrap();
    scene.object("ball", &ball, volume, Affine3A::IDENTITY);
    scene.object("exact", &ball, exact, Affine3A::from_translation(Vec3::X * 1.5));
    let panel = Shape::Slab {
        thickness: 0.01,
        half_width: 1.0,
    }
    .mesh(1)
    .unwrap();
    scene.object("panel", &panel, light, Affine3A::from_translation(Vec3::Y * 3.0));
    scene.camera(Vec3::new(0.0, 1.0, 4.0), Vec3::ZERO, Vec3::Y, 45.0, 1.5);
    scene
}

#[test]
fn written_scenes_load_back() {
    let dir = temp_dir("round-trip");
    let mut scene = base_scene();
    let glass = scene.material(
        "glass",
        &MaterialSpec {
            surface: SurfaceSpec::Dielectric { ior: 1.7 },
            emission: Vec3::ZERO,
        },
    );
    let cube = Shape::RoundedBox {
        half_extents: Vec3::new(0.2, 0.3, 0.4),
        radius: 0.05,
    }
    .mesh(2)
    .unwrap();
    let mirrored = Affine3A::from_scale(Vec3::new(-1.0, 2.0, 1.0)) * Affine3A::from_translation(Vec3::Z);
    scene.object("cube", &cube, glass, mirrored);
    let red = scene.material(
        "red",
        &MaterialSpec {
            surface: SurfaceSpec::Diffuse {
                color: Vec3::new(0.7, 0.1, 0.1),
            },
            emission: Vec3::new(0.2, 0.0, 0.0),
        },
    );
    scene.object("red", &cube, red, Affine3A::from_translation(Vec3::NEG_X));
    scene.environment_constant(Vec3::new(0.1, 0.2, 0.3));
    scene.point_light("bulb", Vec3::new(1.0, 2.0, 3.0), Vec3::new(1.0, 0.5, 0.25), 4.0);
    scene.spot_light("spot", Vec3::Y, Vec3::NEG_Y, Vec3::ONE, 3.0, 0.2, 0.5);
    scene.directional_light("sun", Vec3::new(1.0, -1.0, 0.0), Vec3::ONE, 2.0);
    let path = dir.join("round trip.gltf");
    scene.write(&path).unwrap();
    let loaded = load(&path, &LoadOptions::default()).unwrap();

    let names: Vec<&str> = loaded.materials.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["jelly", "exact", "light", "glass", "red"]);
    let Surface::Subsurface(jelly) = loaded.materials[0].surface else {
        panic!("{:?}", loaded.materials[0])
    };
    let v = volume_spec();
    for c in 0..3 {
        let sigma_t = -f64::from(v.attenuation_color[c]).ln() / 0.1;
        assert!(close(jelly.sigma_t[c], sigma_t), "{jelly:?}");
        let a = f64::from(v.multiscatter_color[c]);
        let s = 4.09712 + 4.20863 * a - (9.59217 + 41.6808 * a + 17.7126 * a * a).sqrt();
        assert!(close(jelly.albedo[c], 1.0 - s * s), "{jelly:?}");
    }
    assert!(close(jelly.g, 0.2) && close(jelly.eta, 1.4));
    assert_eq!(loaded.materials[1].surface, Surface::Subsurface(EXACT));
    assert_eq!(loaded.materials[2].emission, Vec3::splat(5.0));
    assert_eq!(
        loaded.materials[3].surface,
        Surface::Dielectric {
            eta: 1.7,
            absorption: Vec3::ZERO,
            roughness: 0.0,
        }
    );
    assert_eq!(
        loaded.materials[4].surface,
        Surface::Diffuse {
            albedo: Vec3::new(0.7, 0.1, 0.1)
        }
    );
    assert_eq!(loaded.materials[4].emission, Vec3::new(0.2, 0.0, 0.0));

    let objects: Vec<(&str, usize, usize)> = loaded
        .objects
        .iter()
        .map(|o| (o.name.as_str(), o.mesh.indices.len(), o.material))
        .collect();
    let ball = Shape::Sphere { radius: 0.5 }.mesh(3).unwrap().indices.len();
    let cubes = cube.indices.len();
    assert_eq!(
        objects,
        [
            ("ball/ball", ball, 0),
            ("exact/exact", ball, 1),
            ("panel/panel", 2 * 6, 2),
            ("cube/cube", cubes, 3),
            ("red/red", cubes, 4)
        ]
    );
    // The mirrored cube is still closed and wound outward.
    let mirrored_cube = &loaded.objects[3].mesh;
    assert!(mirrored_cube.topology().is_closed());
    let (lo, hi) = mirrored_cube.bounds();
    assert!((lo - Vec3::new(-0.2, -0.6, 0.6)).abs().max_element() < 1e-5, "{lo}");
    assert!((hi - Vec3::new(0.2, 0.6, 1.4)).abs().max_element() < 1e-5, "{hi}");
    let centre = (lo + hi) / 2.0;
    for f in 0..mirrored_cube.indices.len() {
        assert!(mirrored_cube.face_normal(f).dot(mirrored_cube.triangle(f)[0] - centre) > 0.0);
    }

    let camera = loaded.camera;
    assert!(close(f64::from(camera.yfov), 45f64.to_radians()));
    assert_eq!(camera.aspect_ratio, Some(1.5));
    let eye = camera.world_from_camera.transform_point3(Vec3::ZERO);
    let forward = camera.world_from_camera.transform_vector3(Vec3::NEG_Z);
    let up = camera.world_from_camera.transform_vector3(Vec3::Y);
    assert!((eye - Vec3::new(0.0, 1.0, 4.0)).length() < 1e-5);
    assert!((forward - -Vec3::new(0.0, 1.0, 4.0).normalize()).length() < 1e-5);
    assert!(up.y > 0.9 && up.dot(forward).abs() < 1e-5);

    assert!(matches!(loaded.environment, Some(Environment::Constant(c)) if c == Vec3::new(0.1, 0.2, 0.3)));
    let [PunctualLight::Point { position, intensity }, PunctualLight::Spot {
        position: spot_position,
        direction: spot_direction,
        intensity: spot_intensity,
        inner_cone,
        outer_cone,
    }, PunctualLight::Directional { direction, irradiance }] = loaded.punctual_lights[..]
    else {
        panic!("{:?}", loaded.punctual_lights)
    };
    assert_eq!(
        (position, intensity),
        (Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, 2.0, 1.0))
    );
    assert!((spot_position - Vec3::Y).length() < 1e-6 && (spot_direction - Vec3::NEG_Y).length() < 1e-6);
    assert_eq!((spot_intensity, inner_cone, outer_cone), (Vec3::splat(3.0), 0.2, 0.5));
    assert!((direction - Vec3::new(1.0, -1.0, 0.0).normalize()).length() < 1e-6);
    assert_eq!(irradiance, Vec3::splat(2.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The base scene written to a fresh folder as `name.gltf`, its JSON changed by `edit`.
fn edited(name: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let path = temp_dir(name).join(format!("{name}.gltf"));
    base_scene().write(&path).unwrap();
    let mut json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut json);
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    path
}

/// Loads `path`, expecting an error that names the file and contains every `needle`.
fn assert_fails(path: &Path, options: &LoadOptions, needles: &[&str]) {
    let message = match load(path, options) {
        Ok(_) => panic!("{} loaded", path.display()),
        Err(e) => e.to_string(),
    };
    assert!(message.contains(&path.display().to_string()), "{message}");
    for needle in needles {
        assert!(message.contains(needle), "expected '{needle}' in: {message}");
    }
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

fn refuses(name: &str, edit: impl FnOnce(&mut Value), needles: &[&str]) {
    assert_fails(&edited(name, edit), &LoadOptions::default(), needles);
}

#[test]
fn the_base_scene_loads() {
    let path = edited("base", |_| {});
    let scene = load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(media(&scene).len(), 2);
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn broken_files_are_refused() {
    let path = edited("malformed", |_| {});
    std::fs::write(&path, "{ \"asset\": ").unwrap();
    assert_fails(&path, &LoadOptions::default(), &["EOF"]);

    let path = edited("missing-bin", |_| {});
    std::fs::remove_file(path.with_extension("bin")).unwrap();
    assert_fails(&path, &LoadOptions::default(), &["buffer 'missing-bin.bin'"]);

    let path = edited("short-bin", |_| {});
    std::fs::write(path.with_extension("bin"), [0u8; 64]).unwrap();
    assert_fails(&path, &LoadOptions::default(), &["buffer 'short-bin.bin'", "64 bytes"]);

    refuses(
        "lines",
        |j| j["meshes"][0]["primitives"][0]["mode"] = json!(1),
        &["mesh 'ball'", "triangle"],
    );

    // The same scene as binary glTF loads; cut short anywhere, it is named truncated
    // (the gltf crate says only "failed to fill whole buffer").
    let glb = binary(&edited("glb", |_| {}));
    assert_eq!(media(&load(&glb, &LoadOptions::default()).unwrap()).len(), 2);
    let bytes = std::fs::read(&glb).unwrap();
    for cut in [6, 100, bytes.len() / 2, bytes.len() - 4] {
        std::fs::write(&glb, &bytes[..cut]).unwrap();
        let message = match load(&glb, &LoadOptions::default()) {
            Ok(_) => panic!("cut at {cut}: loaded"),
            Err(e) => e.to_string(),
        };
        assert!(message.contains("truncated binary glTF"), "cut at {cut}: {message}");
    }
    std::fs::remove_dir_all(glb.parent().unwrap()).unwrap();
}

/// A `.glb` beside `gltf`: its JSON with the one buffer embedded as the BIN chunk.
fn binary(gltf: &Path) -> PathBuf {
    let mut json: Value = serde_json::from_slice(&std::fs::read(gltf).unwrap()).unwrap();
    let mut bin = std::fs::read(gltf.with_extension("bin")).unwrap();
    json["buffers"] = json!([{ "byteLength": bin.len() }]);
    let mut text = serde_json::to_vec(&json).unwrap();
    text.resize(text.len().next_multiple_of(4), b' ');
    bin.resize(bin.len().next_multiple_of(4), 0);
    let mut out = Vec::new();
    let total = 12 + 8 + text.len() + 8 + bin.len();
    for word in [0x4654_6C67, 2, total as u32, text.len() as u32, 0x4E4F_534A] {
        out.extend_from_slice(&u32::to_le_bytes(word));
    }
    out.extend_from_slice(&text);
    for word in [bin.len() as u32, 0x004E_4942] {
        out.extend_from_slice(&u32::to_le_bytes(word));
    }
    out.extend_from_slice(&bin);
    let path = gltf.with_extension("glb");
    std::fs::write(&path, out).unwrap();
    path
}

/// The accessor of the first primitive's `attribute` (or its "indices").
fn accessor<'a>(j: &'a mut Value, attribute: &str) -> &'a mut Value {
    let primitive = &j["meshes"][0]["primitives"][0];
    let index = match attribute {
        "indices" => &primitive["indices"],
        _ => &primitive["attributes"][attribute],
    };
    let index = index.as_u64().unwrap() as usize;
    &mut j["accessors"][index]
}

/// The buffer view of the first primitive's `attribute` (or its "indices").
fn buffer_view<'a>(j: &'a mut Value, attribute: &str) -> &'a mut Value {
    let index = accessor(j, attribute)["bufferView"].as_u64().unwrap() as usize;
    &mut j["bufferViews"][index]
}

/// Files on which the gltf crate would panic, loop forever or read garbage:
/// each is refused with the element named.
#[test]
fn malformed_accessors_and_node_graphs_are_refused() {
    refuses(
        "position-index",
        |j| j["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(999),
        &["POSITION", "accessor 999 does not exist"],
    );
    refuses(
        "float-indices",
        |j| accessor(j, "indices")["componentType"] = json!(5126),
        &["mesh 'ball'", "indices", "Scalar of F32"],
    );
    refuses(
        "integer-positions",
        |j| accessor(j, "POSITION")["componentType"] = json!(5125),
        &["POSITION", "Vec3 of U32, expected Vec3 of F32"],
    );
    refuses(
        "short-stride",
        |j| buffer_view(j, "POSITION")["byteStride"] = json!(4),
        &["POSITION", "byteStride 4"],
    );
    refuses(
        "count-past-view",
        |j| accessor(j, "NORMAL")["count"] = json!(1_000_000),
        &["NORMAL", "1000000 elements", "run past buffer view"],
    );
    refuses(
        "view-past-buffer",
        |j| buffer_view(j, "indices")["byteOffset"] = json!(1 << 30),
        &["indices", "runs past its buffer"],
    );
    refuses(
        "node-cycle",
        |j| j["nodes"][0]["children"] = json!([0]),
        &["node 0 is reached twice"],
    );
}

/// A file without a perspective camera is framed from +z: the camera sits on
/// the bounds' centre line, out of the bounds, and the bounding sphere fits
/// its view. `camera` picks one of several, and one past the last is refused.
#[test]
fn cameras_are_picked_or_made() {
    let no_camera = |j: &mut Value| {
        j.as_object_mut().unwrap().remove("cameras");
        for node in j["nodes"].as_array_mut().unwrap() {
            node.as_object_mut().unwrap().remove("camera");
        }
    };
    let orthographic = |j: &mut Value| {
        j["cameras"][0] = json!({ "type": "orthographic",
            "orthographic": { "xmag": 1.0, "ymag": 1.0, "znear": 0.1, "zfar": 10.0 } })
    };
    for (name, edit) in [
        ("no-camera", &no_camera as &dyn Fn(&mut Value)),
        ("orthographic", &orthographic),
    ] {
        let path = edited(name, edit);
        let scene = load(&path, &LoadOptions::default()).unwrap();
        let eye = scene.camera.world_from_camera.translation;
        let points: Vec<Vec3> = scene
            .objects
            .iter()
            .flat_map(|o| o.mesh.positions.iter().copied())
            .collect();
        let (lo, hi) = points
            .iter()
            .fold((points[0], points[0]), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let (centre, radius) = (0.5 * (lo + hi), 0.5 * (hi - lo).length());
        assert!(
            (eye.x - centre.x).abs() < 1e-4 && (eye.y - centre.y).abs() < 1e-4,
            "{name}: {eye}"
        );
        let distance = eye.z - centre.z;
        assert!(distance > radius, "{name}: inside the bounds");
        let half_angle = (radius / distance).asin();
        assert!(
            (2.0 * half_angle - scene.camera.yfov).abs() < 1e-4,
            "{name}: the view does not fit the bounds"
        );
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
    let two_cameras = edited("two-cameras", |j| {
        let cameras = j["cameras"].as_array_mut().unwrap();
        let mut second = cameras[0].clone();
        second["perspective"]["yfov"] = json!(0.25);
        cameras.push(second);
        let nodes = j["nodes"].as_array_mut().unwrap();
        nodes.push(json!({ "camera": 1, "translation": [0.0, 0.0, 9.0] }));
        let index = nodes.len() - 1;
        j["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(index));
    });
    let pick = |camera| {
        load(
            &two_cameras,
            &LoadOptions {
                camera,
                ..Default::default()
            },
        )
    };
    assert_ne!(pick(None).unwrap().camera.yfov, 0.25);
    let second = pick(Some(1)).unwrap().camera;
    assert_eq!((second.yfov, second.world_from_camera.translation.z), (0.25, 9.0));
    assert_fails(
        &two_cameras,
        &LoadOptions {
            camera: Some(2),
            ..Default::default()
        },
        &["--camera 2", "2 perspective cameras"],
    );
}

#[test]
fn out_of_range_media_are_refused() {
    let volume = |j: &mut Value| j["materials"][0]["extensions"].clone();
    refuses(
        "albedo",
        |j| j["materials"][1]["extras"]["albedo"] = json!(1.5),
        &["'exact'", "albedo = 1.5"],
    );
    refuses(
        "g",
        |j| j["materials"][0]["extensions"]["KHR_materials_volume_scatter"]["scatterAnisotropy"] = json!(1.0),
        &["'jelly'", "g = 1"],
    );
    refuses(
        "g-extras",
        |j| j["materials"][1]["extras"]["g"] = json!(1.0),
        &["'exact'", "g = 1"],
    );
    refuses(
        "distance",
        |j| j["materials"][0]["extensions"]["KHR_materials_volume"]["attenuationDistance"] = json!(-0.5),
        &["'jelly'", "attenuationDistance = -0.5"],
    );
    refuses(
        "no-distance",
        |j| {
            let v = &mut j["materials"][0]["extensions"]["KHR_materials_volume"];
            v.as_object_mut().unwrap().remove("attenuationDistance");
        },
        &["'jelly'", "attenuationDistance = inf"],
    );
    refuses(
        "white",
        |j| j["materials"][0]["extensions"]["KHR_materials_volume"]["attenuationColor"] = json!([1.0, 0.5, 0.5]),
        &["'jelly'", "attenuationColor"],
    );
    refuses(
        "eta",
        |j| j["materials"][0]["extensions"]["KHR_materials_ior"]["ior"] = json!(0.5),
        &["'jelly'", "eta = 0.5"],
    );
    refuses(
        "eta-extras",
        |j| j["materials"][1]["extras"]["eta"] = json!(5.0),
        &["'exact'", "eta = 5"],
    );
    refuses(
        "sigma",
        |j| j["materials"][1]["extras"]["sigma_t"] = json!("dense"),
        &["'exact'", "extras"],
    );
    refuses(
        "colour",
        |j| j["materials"][2]["pbrMetallicRoughness"]["baseColorFactor"] = json!([1.5, 0.0, 0.0, 1.0]),
        &["'light'", "baseColorFactor"],
    );
    // The volume alone (no scatter extension) is absorbing glass, not a
    // medium: -ln(attenuationColor) / attenuationDistance per unit length.
    let glass = edited("glass", |j| {
        let mut extensions = volume(j);
        extensions
            .as_object_mut()
            .unwrap()
            .remove("KHR_materials_volume_scatter");
        j["materials"][0]["extensions"] = extensions;
    });
    let scene = load(&glass, &LoadOptions::default()).unwrap();
    let Surface::Dielectric { eta, absorption, .. } = scene.materials[0].surface else {
        panic!("{:?}", scene.materials[0].surface)
    };
    let expected = -Vec3::new(0.5, 0.4, 0.3).map(f32::ln) / 0.1;
    assert!(
        eta == 1.4 && (absorption - expected).abs().max_element() < 1e-4,
        "{absorption}"
    );
    std::fs::remove_dir_all(glass.parent().unwrap()).unwrap();
    refuses(
        "glass-colour",
        |j| {
            let mut extensions = volume(j);
            extensions
                .as_object_mut()
                .unwrap()
                .remove("KHR_materials_volume_scatter");
            extensions["KHR_materials_volume"]["attenuationColor"] = json!([0.0, 0.5, 0.5]);
            j["materials"][0]["extensions"] = extensions;
        },
        &["'jelly'", "attenuationColor"],
    );
}

/// A file where nothing emits is lit by a white environment; an environment
/// given to the loader replaces the file's, and one that emits nothing
/// either is refused.
#[test]
fn a_dark_scene_is_lit_and_the_environment_can_be_given() {
    let dark = edited("dark", |j| {
        j["materials"][2].as_object_mut().unwrap().retain(|k, _| k == "name")
    });
    let scene = load(&dark, &LoadOptions::default()).unwrap();
    assert!(matches!(scene.environment, Some(Environment::Constant(c)) if c == Vec3::ONE));
    let given = |source, strength| LoadOptions {
        environment: Some(EnvironmentOverride { source, strength }),
        ..Default::default()
    };
    let scene = load(&dark, &given(EnvironmentSource::Color(Vec3::new(0.5, 1.0, 0.0)), 2.0)).unwrap();
    assert!(matches!(scene.environment, Some(Environment::Constant(c)) if c == Vec3::new(1.0, 2.0, 0.0)));
    let sky = dark.with_file_name("sky.exr");
    exr::prelude::write_rgb_file(&sky, 4, 2, |x, _| (x as f32, 1.0, 0.5)).unwrap();
    let scene = load(&dark, &given(EnvironmentSource::Map(sky.clone()), 3.0)).unwrap();
    assert!(matches!(
        scene.environment,
        Some(Environment::Map {
            width: 4,
            height: 2,
            strength: 3.0,
            ..
        })
    ));
    let message = load(
        &dark,
        &given(EnvironmentSource::Map(dark.with_file_name("none.hdr")), 1.0),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(message.contains("none.hdr"), "{message}");
    assert_fails(
        &dark,
        &given(EnvironmentSource::Color(Vec3::ZERO), 1.0),
        &["nothing emits light"],
    );
    let negative = |j: &mut Value| j["materials"][2]["emissiveFactor"] = json!([-1.0, 0.0, 0.0]);
    refuses("negative-emission", negative, &["'light'", "emission"]);
}

/// Writes a base scene with `mesh` added under the SSS material 0.
fn with_mesh(name: &str, mesh: &TriangleMesh) -> PathBuf {
    let mut scene = base_scene();
    let path = temp_dir(name).join(format!("{name}.gltf"));
    let material = scene.material(
        "wax",
        &MaterialSpec {
            surface: SurfaceSpec::Medium(EXACT),
            emission: Vec3::ZERO,
        },
    );
    scene.object("extra", mesh, material, Affine3A::from_translation(Vec3::NEG_X * 2.0));
    scene.write(&path).unwrap();
    path
}

#[test]
fn sss_meshes_must_be_closed_and_are_wound_outward() {
    let ball = Shape::Sphere { radius: 0.5 }.mesh(2).unwrap();
    let open = TriangleMesh::new("open", ball.positions.clone(), ball.indices[2..].to_vec(), None).unwrap();
    let boundary = open.topology().boundary_edges;
    assert_eq!(boundary, 4);
    let path = with_mesh("open", &open);
    let lenient = LoadOptions {
        allow_open_sss: true,
        ..Default::default()
    };
    let scene = load(&path, &lenient).unwrap();
    assert_eq!(scene.objects[3].mesh.indices.len(), open.indices.len());
    assert_fails(
        &path,
        &LoadOptions::default(),
        &[
            "mesh 'extra/extra'",
            "material 'wax' (subsurface)",
            "not closed: 4 boundary edges",
        ],
    );

    let inward: Vec<[u32; 3]> = ball.indices.iter().map(|&[a, b, c]| [a, c, b]).collect();
    let inside_out = TriangleMesh::new("inward", ball.positions.clone(), inward, None).unwrap();
    let path = with_mesh("inward", &inside_out);
    let scene = load(&path, &LoadOptions::default()).unwrap();
    let mesh = &scene.objects[3].mesh;
    let centre = Vec3::NEG_X * 2.0;
    for f in 0..mesh.indices.len() {
        assert!(mesh.face_normal(f).dot(mesh.triangle(f)[0] - centre) > 0.0);
    }
    let v = mesh.indices[0][0] as usize;
    assert!(mesh.normals[v].dot(mesh.positions[v] - centre) > 0.0);
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();

    // A closed surface around no volume: one triangle, front and back.
    let flat = TriangleMesh::new(
        "flat",
        vec![Vec3::ZERO, Vec3::X, Vec3::Y],
        vec![[0, 1, 2], [0, 2, 1]],
        None,
    )
    .unwrap();
    assert!(flat.topology().is_closed());
    assert_fails(
        &with_mesh("flat", &flat),
        &LoadOptions::default(),
        &["'extra/extra'", "no volume"],
    );
}

#[test]
fn degenerate_only_meshes_are_refused() {
    let path = edited("degenerate", |_| {});
    let json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    // Point every index of the ball at vertex 0.
    let view = &json["bufferViews"][json["accessors"][2]["bufferView"].as_u64().unwrap() as usize];
    let offset = view["byteOffset"].as_u64().unwrap() as usize;
    let length = view["byteLength"].as_u64().unwrap() as usize;
    let mut bin = std::fs::read(path.with_extension("bin")).unwrap();
    bin[offset..offset + length].fill(0);
    std::fs::write(path.with_extension("bin"), bin).unwrap();
    assert_fails(
        &path,
        &LoadOptions::default(),
        &["ball/ball", "no non-degenerate triangles"],
    );
}

#[test]
fn environment_maps() {
    let dir = temp_dir("maps");
    let mut scene = base_scene();
    scene.environment_constant(Vec3::ONE);
    let path = dir.join("maps.gltf");
    scene.write(&path).unwrap();
    let with_map = |map: Value| {
        let mut json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        json["scenes"][0]["extras"]["environment"] = map;
        std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
        load(&path, &LoadOptions::default())
    };
    let texel = |x: usize, y: usize| Vec3::new(x as f32, y as f32, 0.5);
    exr::prelude::write_rgb_file(dir.join("sky.exr"), 4, 2, |x, y| {
        let t = texel(x, y);
        (t.x, t.y, t.z)
    })
    .unwrap();
    image::Rgb32FImage::from_fn(4, 2, |x, y| image::Rgb(texel(x as usize, y as usize).to_array()))
        .save(dir.join("sky.hdr"))
        .unwrap();
    for file in ["sky.exr", "sky.hdr"] {
        let scene = with_map(json!({ "map": file, "strength": 2.0 })).unwrap();
        let Some(Environment::Map {
            width,
            height,
            texels,
            strength,
        }) = scene.environment
        else {
            panic!("{file}: {:?}", scene.environment)
        };
        assert_eq!((width, height, strength), (4, 2, 2.0));
        assert_eq!(texels[4 + 3], texel(3, 1), "{file}");
    }
    exr::prelude::write_rgb_file(dir.join("bad.exr"), 2, 2, |x, _| (-(x as f32), 0.0, 0.0)).unwrap();
    let message = with_map(json!({ "map": "bad.exr" })).err().unwrap().to_string();
    assert!(
        message.contains("bad.exr") && message.contains("texel (1, 0)"),
        "{message}"
    );
    let message = with_map(json!({ "map": "none.exr" })).err().unwrap().to_string();
    assert!(message.contains("none.exr"), "{message}");
    let message = with_map(json!({ "color": [1, 1, 1], "map": "sky.exr" }))
        .err()
        .unwrap()
        .to_string();
    assert!(
        message.contains("maps.gltf") && message.contains("exactly one"),
        "{message}"
    );
    let message = with_map(json!({ "color": [-1, 1, 1] })).err().unwrap().to_string();
    assert!(message.contains("maps.gltf") && message.contains("color"), "{message}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// glTF's core material: a metal or a specular layer is the metallic-roughness
/// BRDF; specularFactor 0 without metal is exactly a Lambertian; factors out
/// of their ranges are refused by name. glTF's default metallicFactor is 1.
#[test]
fn metallic_roughness_materials_load() {
    let surface = |edit: &dyn Fn(&mut Value)| {
        let path = edited("metallic-roughness", |j| edit(&mut j["materials"][2]));
        let scene = load(&path, &LoadOptions::default()).unwrap();
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
        scene.materials[2].surface.clone()
    };
    let glossy = |s: &Surface| matches!(s, Surface::Glossy(_));
    // The light's material, a Lambertian as written (specularFactor 0).
    assert!(matches!(surface(&|_| {}), Surface::Diffuse { albedo } if albedo == Vec3::ZERO));
    assert!(glossy(&surface(&|m| {
        m.as_object_mut().unwrap().retain(|k, _| k == "name");
    })));
    assert!(glossy(&surface(&|m| {
        m["extensions"]["KHR_materials_specular"]["specularFactor"] = json!(0.5);
    })));
    assert!(glossy(&surface(&|m| {
        m["pbrMetallicRoughness"]["metallicFactor"] = json!(0.2);
    })));
    for (key, value, needle) in [
        ("metallicFactor", 1.5, "metallicFactor 1.5"),
        ("roughnessFactor", -0.1, "roughnessFactor -0.1"),
    ] {
        refuses(
            "bad-factor",
            |j| j["materials"][2]["pbrMetallicRoughness"][key] = json!(value),
            &["material 'light'", needle, "[0, 1]"],
        );
    }
    // A transmissive material's roughnessFactor is its boundary's, checked alike.
    refuses(
        "bad-sss-roughness",
        |j| j["materials"][0]["pbrMetallicRoughness"]["roughnessFactor"] = json!(1.5),
        &["roughnessFactor 1.5", "[0, 1]"],
    );
    refuses(
        "bad-specular",
        |j| j["materials"][2]["extensions"]["KHR_materials_specular"]["specularColorFactor"] = json!([1, -1, 1]),
        &["material 'light'", "specularColorFactor"],
    );
}

/// Issue 37's viewer asset: no camera, no light, and an SSS material with a
/// public sample's parameters (transmission 1; attenuation (0.368, 0.486,
/// 0.396) over 0.0169 with a thickness texture; multiscatter (0.168, 0.527,
/// 0.591); ior 1.38; roughness 0.53; an occlusion texture). `render` draws
/// it with a warning for each thing it leaves out, and a finite image; the
/// boundary is rough, as the file says.
#[test]
fn a_viewer_asset_renders_with_warnings() {
    let path = edited("viewer-asset", |j| {
        j.as_object_mut().unwrap().remove("cameras");
        for node in j["nodes"].as_array_mut().unwrap() {
            node.as_object_mut().unwrap().remove("camera");
        }
        j["materials"][2].as_object_mut().unwrap().retain(|k, _| k == "name");
        j["images"] = json!([{ "uri": "ao.png" }]);
        j["textures"] = json!([{ "source": 0 }]);
        let m = &mut j["materials"][0];
        m["occlusionTexture"] = json!({ "index": 0 });
        m["pbrMetallicRoughness"]["roughnessFactor"] = json!(0.53);
        m["extensions"] = json!({
            "KHR_materials_transmission": { "transmissionFactor": 1.0 },
            "KHR_materials_ior": { "ior": 1.38 },
            "KHR_materials_volume": {
                "thicknessFactor": 1.0,
                "thicknessTexture": { "index": 0 },
                "attenuationDistance": 0.0169,
                "attenuationColor": [0.368, 0.486, 0.396]
            },
            "KHR_materials_volume_scatter": { "multiscatterColor": [0.168, 0.527, 0.591] }
        });
    });
    let image = path.with_file_name("image");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_render"))
        .arg(&path)
        .args(["--spp", "2", "--res", "32", "24", "--out"])
        .arg(&image)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for needle in [
        "no camera",
        "nothing emits light",
        "occlusionTexture",
        "KHR_materials_volume.thicknessTexture",
    ] {
        assert!(stderr.contains(needle), "no warning with '{needle}' in: {stderr}");
    }
    assert!(!stderr.contains("roughnessFactor"), "{stderr}");
    let (_, _, pixels) = sss::render::film::read_exr(&image.with_extension("exr")).unwrap();
    assert!(pixels.iter().all(|p| p.is_finite()) && pixels.iter().any(|p| p.max_element() > 0.0));
    let scene = load(&path, &LoadOptions::default()).unwrap();
    let Surface::Subsurface(medium) = scene.materials[0].surface else {
        panic!("{:?}", scene.materials[0].surface)
    };
    assert!((medium.roughness - 0.53).abs() < 1e-6, "{}", medium.roughness);
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

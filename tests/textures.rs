//! Textured glTF assets that the tests write themselves: a textured
//! Lambertian in a white furnace shows its texture exactly, a textured SSS
//! object takes its albedo from the texture, the texture's sampler,
//! transform, formats and vertex colours are read as glTF says, and a bad
//! texture is an error that names it.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use glam::{Affine2, Affine3A, Vec2, Vec3};
use image::{ImageFormat, RgbaImage};
use serde_json::{json, Value};
use sss::geometry::procedural::Shape;
use sss::geometry::TriangleMesh;
use sss::inference::ModelSource;
use sss::medium::{albedo_from_multiscatter, multiscatter_from_albedo};
use sss::render::gltf_scene::{load, LoadOptions};
use sss::render::metallic_roughness::MetallicRoughness;
use sss::render::scene::SubsurfaceMedium;
use sss::render::texture::{Filter, Wrap};
use sss::render::{Method, RenderOptions, Renderer};
use sss::scenes::writer::{MaterialSpec, SceneBuilder, SurfaceSpec};

/// 4 x 4 texels, each a different colour, row 0 at the top.
fn checker() -> RgbaImage {
    RgbaImage::from_fn(4, 4, |x, y| {
        image::Rgba([40 + 60 * x as u8, 30 + 70 * y as u8, 200 - 40 * x as u8, 255])
    })
}

fn encoded(image: &RgbaImage, format: ImageFormat) -> Vec<u8> {
    let mut bytes = Cursor::new(Vec::new());
    match format {
        ImageFormat::WebP => image
            .write_with_encoder(image::codecs::webp::WebPEncoder::new_lossless(&mut bytes))
            .unwrap(),
        ImageFormat::Jpeg => image::DynamicImage::ImageRgba8(image.clone())
            .to_rgb8()
            .write_to(&mut bytes, format)
            .unwrap(),
        _ => image.write_to(&mut bytes, format).unwrap(),
    }
    bytes.into_inner()
}

fn srgb_to_linear(code: u8) -> f32 {
    let c = f32::from(code) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The square [-1, 1]^2 at z = 0, facing +z, with uv (0, 0) at its top left.
fn quad() -> (TriangleMesh, Vec<Vec2>) {
    let positions = vec![
        Vec3::new(-1.0, 1.0, 0.0),
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(1.0, 1.0, 0.0),
    ];
    let uv = positions
        .iter()
        .map(|p| Vec2::new(0.5 + 0.5 * p.x, 0.5 - 0.5 * p.y))
        .collect();
    let mesh = TriangleMesh::new("quad", positions, vec![[0, 1, 2], [0, 2, 3]], Some(vec![Vec3::Z; 4])).unwrap();
    (mesh, uv)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sss-textures-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A white Lambertian quad that fills the frame of a camera on +z, textured
/// by `texture` (nearest, clamped), in a white environment; `edit` changes
/// the JSON before it is written.
fn textured_quad(name: &str, texture: &[u8], mime_type: &str, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let mut scene = SceneBuilder::new();
    let material = scene.material("paper", &MaterialSpec::diffuse(Vec3::ONE));
    let texture = scene.texture(texture, mime_type, true, 33071);
    scene.base_color_texture(material, texture);
    let (mesh, uv) = quad();
    scene.object_with_texcoords("quad", &mesh, Some(&uv), material, Affine3A::IDENTITY);
    let yfov = 40f32;
    let distance = 1.0 / (0.5 * yfov.to_radians()).tan();
    scene.camera(Vec3::Z * distance, Vec3::ZERO, Vec3::Y, yfov, 1.0);
    scene.environment_constant(Vec3::ONE);
    let path = temp_dir(name).join(format!("{name}.gltf"));
    scene.write(&path).unwrap();
    let mut json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut json);
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    path
}

fn remove(path: &Path) {
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

/// Renders `path` at 64 x 64 and returns, per texel of the 4 x 4 texture,
/// the mean and standard error of the pixels well inside it, per channel.
fn texel_means(path: &Path) -> Vec<[(f64, f64); 3]> {
    let scene = load(path, &LoadOptions::default()).unwrap();
    let model = ModelSource::Dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models"));
    let options = RenderOptions::fixed(Method::Volpath, [64, 64], 16, 3, model);
    let (film, _) = Renderer::new(&scene, options).unwrap().render().unwrap();
    let pixels = film.pixels();
    let mut means = Vec::new();
    for ty in 0..4 {
        for tx in 0..4 {
            let values: Vec<Vec3> = (2..14)
                .flat_map(|y| (2..14).map(move |x| (16 * ty + y) * 64 + 16 * tx + x))
                .map(|i| pixels[i])
                .collect();
            let n = values.len() as f64;
            means.push(std::array::from_fn(|c| {
                let mean = values.iter().map(|v| f64::from(v[c])).sum::<f64>() / n;
                let var = values.iter().map(|v| (f64::from(v[c]) - mean).powi(2)).sum::<f64>() / (n - 1.0);
                (mean, (var / n).sqrt())
            }));
        }
    }
    means
}

/// In a white furnace a Lambertian returns its albedo, so every texel of the
/// quad renders as its own sRGB-decoded colour, within 4 standard errors
/// and 0.5%. COLOR_0 multiplies it: here the quad's normals (0, 0, 1) read
/// as vertex colours, which leave only the blue channel.
#[test]
fn a_textured_lambertian_in_a_furnace_shows_its_texture() {
    let texture = checker();
    let check = |means: &[[(f64, f64); 3]], tint: Vec3| {
        for (i, mean) in means.iter().enumerate() {
            let texel = texture.get_pixel(i as u32 % 4, i as u32 / 4).0;
            for c in 0..3 {
                let expected = f64::from(srgb_to_linear(texel[c]) * tint[c]);
                let (m, se) = mean[c];
                assert!(
                    (m - expected).abs() <= 4.0 * se + 5e-3 * expected.max(0.1),
                    "texel {i} channel {c}: {m} +- {se}, expected {expected}"
                );
            }
        }
    };
    let path = textured_quad("furnace", &encoded(&texture, ImageFormat::Png), "image/png", |_| {});
    check(&texel_means(&path), Vec3::ONE);
    remove(&path);
    let path = textured_quad("colors", &encoded(&texture, ImageFormat::Png), "image/png", |j| {
        let normals = j["meshes"][0]["primitives"][0]["attributes"]["NORMAL"].clone();
        j["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = normals;
    });
    check(&texel_means(&path), Vec3::Z);
    remove(&path);
}

/// The sampler, KHR_texture_transform (with its texCoord override, and on
/// the normal texture too) and the image formats are read as glTF defines
/// them; WebP through
/// EXT_texture_webp without a fallback decodes to the PNG's texels, JPEG to
/// within its compression error.
#[test]
fn samplers_transforms_and_formats_load() {
    let png = encoded(&checker(), ImageFormat::Png);
    let path = textured_quad("transform", &png, "image/png", |j| {
        j["samplers"][0] = json!({ "magFilter": 9729, "wrapS": 33648, "wrapT": 10497 });
        j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"] = json!({
            "KHR_texture_transform": { "offset": [0.5, 0.0], "rotation": std::f32::consts::FRAC_PI_2, "scale": [2.0, 1.0], "texCoord": 0 }
        });
        // The normal texture's info is another type in the gltf crate: its
        // transform is read from the raw extension.
        j["materials"][0]["normalTexture"] = json!({
            "index": 0,
            "extensions": { "KHR_texture_transform": { "offset": [0.25, 0.0] } }
        });
        j["extensionsUsed"] = json!(["KHR_texture_transform"]);
    });
    let scene = load(&path, &LoadOptions::default()).unwrap();
    let (normal, _) = scene.materials[0].textures.normal.unwrap();
    assert_eq!(normal.transform.transform_point2(Vec2::ZERO), Vec2::new(0.25, 0.0));
    let texture = scene.materials[0].textures.base_color.unwrap();
    assert_eq!(texture.sampler.wrap, [Wrap::MirroredRepeat, Wrap::Repeat]);
    assert_eq!(texture.sampler.filter, Filter::Bilinear);
    let p = texture.transform.transform_point2(Vec2::new(1.0, 0.0));
    assert!((p - Vec2::new(0.5, -2.0)).length() < 1e-6, "{p}");
    assert_eq!(scene.images.len(), 1);
    assert_eq!(
        scene.images[0].texels,
        checker().pixels().map(|p| p.0).collect::<Vec<_>>()
    );
    remove(&path);

    let webp = encoded(&checker(), ImageFormat::WebP);
    let path = textured_quad("webp", &webp, "image/webp", |j| {
        j["textures"][0] = json!({ "sampler": 0, "extensions": { "EXT_texture_webp": { "source": 0 } } });
        j["extensionsUsed"] = json!(["EXT_texture_webp"]);
    });
    let scene = load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(
        scene.images[0].texels,
        checker().pixels().map(|p| p.0).collect::<Vec<_>>()
    );
    assert_eq!(
        scene.materials[0].textures.base_color.unwrap().transform,
        Affine2::IDENTITY
    );
    remove(&path);

    let jpeg = encoded(&checker(), ImageFormat::Jpeg);
    let path = textured_quad("jpeg", &jpeg, "image/jpeg", |_| {});
    let scene = load(&path, &LoadOptions::default()).unwrap();
    let worst = scene.images[0]
        .texels
        .iter()
        .zip(checker().pixels())
        .flat_map(|(a, b)| (0..3).map(move |c| (i32::from(a[c]) - i32::from(b.0[c])).abs()))
        .max()
        .unwrap();
    assert!(worst < 40, "JPEG texels differ by up to {worst}");
    remove(&path);
}

/// Missing and corrupt images, KTX2 textures and texture coordinate sets
/// that the primitive lacks are errors that name the file and the texture.
#[test]
fn bad_textures_are_clear_errors() {
    let png = encoded(&checker(), ImageFormat::Png);
    let fails = |name: &str, bytes: &[u8], edit: &dyn Fn(&mut Value), needles: &[&str]| {
        let path = textured_quad(name, bytes, "image/png", edit);
        let message = match load(&path, &LoadOptions::default()) {
            Ok(_) => panic!("{name}: loaded"),
            Err(e) => e.to_string(),
        };
        assert!(message.contains(&*path.to_string_lossy()), "{name}: {message}");
        for needle in ["material 'paper'", "baseColorTexture"].iter().chain(needles) {
            assert!(message.contains(needle), "{name}: no '{needle}' in: {message}");
        }
        remove(&path);
    };
    fails(
        "missing",
        &png,
        &|j| j["images"][0] = json!({ "uri": "missing.png" }),
        &["image 'missing.png'"],
    );
    fails("corrupt", &png[..png.len() / 2], &|_| {}, &["image 0"]);
    fails(
        "ktx2",
        &png,
        &|j| {
            j["textures"][0] = json!({ "extensions": { "KHR_texture_basisu": { "source": 0 } } });
            j["extensionsUsed"] = json!(["KHR_texture_basisu"]);
        },
        &["texture 0", "KTX2"],
    );
    fails(
        "texcoord",
        &png,
        &|j| j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = json!(1),
        &["TEXCOORD_1"],
    );
}

/// A unit sphere of a chromatic medium whose baseColorTexture darkens its
/// right half (x > 0; planar uv from the front), in a white environment.
fn textured_sphere(name: &str, medium: SubsurfaceMedium, right: u8, textured: bool) -> PathBuf {
    let mut scene = SceneBuilder::new();
    let material = scene.material(
        "skin",
        &MaterialSpec {
            surface: SurfaceSpec::Medium(medium),
            emission: Vec3::ZERO,
        },
    );
    let sphere = Shape::Sphere { radius: 1.0 }.mesh(48).unwrap();
    let uv: Vec<Vec2> = sphere
        .positions
        .iter()
        .map(|p| Vec2::new(0.5 + 0.5 * p.x, 0.5 - 0.5 * p.y))
        .collect();
    if textured {
        let image = RgbaImage::from_fn(2, 1, |x, _| {
            image::Rgba(if x == 0 { [255; 4] } else { [right, right, right, 255] })
        });
        let texture = scene.texture(&encoded(&image, ImageFormat::Png), "image/png", true, 33071);
        scene.base_color_texture(material, texture);
    }
    scene.object_with_texcoords("sphere", &sphere, Some(&uv), material, Affine3A::IDENTITY);
    scene.camera(Vec3::Z * 4.0, Vec3::ZERO, Vec3::Y, 32.0, 1.0);
    scene.environment_constant(Vec3::ONE);
    let path = temp_dir(name).join(format!("{name}.gltf"));
    scene.write(&path).unwrap();
    path
}

/// Mean and standard error of the green channel over the pixels of a 48 x 48
/// image whose x lies in `columns` (as a share of the width from the left)
/// and whose y is within 0.2 of the centre.
fn region(pixels: &[Vec3], columns: std::ops::Range<f32>) -> (f64, f64) {
    let values: Vec<f64> = (0..48 * 48)
        .filter(|i| {
            let (x, y) = ((i % 48) as f32 / 48.0, (i / 48) as f32 / 48.0);
            columns.contains(&x) && (y - 0.5).abs() < 0.2
        })
        .map(|i| f64::from(pixels[i].y))
        .collect();
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn render_at(path: &Path, method: Method, spp: u32) -> Vec<Vec3> {
    let scene = load(path, &LoadOptions::default()).unwrap();
    let model = ModelSource::Dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models"));
    let options = RenderOptions::fixed(method, [48, 48], spp, 5, model);
    Renderer::new(&scene, options).unwrap().render().unwrap().0.pixels()
}

/// The paper's textured case: the albedo at each entry comes from the
/// texture, scaling the medium's multiple-scattering colour. Far from the
/// texture's edge, the volumetric walk over the textured sphere sees each
/// half as an untextured sphere of that half's albedo (within 4 combined
/// standard errors and 1%), and the learned and auto methods, which ask the
/// model with the albedo at the entry and fit its kernel, follow the walk.
#[test]
fn a_textured_sss_object_follows_its_texture() {
    let base = SubsurfaceMedium {
        sigma_t: [30.0; 3],
        albedo: [0.98; 3],
        g: 0.0,
        eta: 1.33,
        roughness: 0.0,
    };
    let right = 128u8;
    let tint = f64::from(srgb_to_linear(right));
    let dark = albedo_from_multiscatter(multiscatter_from_albedo(0.98) * tint);
    let (left_columns, right_columns) = (0.25..0.4, 0.6..0.75);
    let path = textured_sphere("sss", base, right, true);
    let textured = render_at(&path, Method::Volpath, 32);
    let plain = |albedo: f64| {
        let path = textured_sphere(
            &format!("plain-{albedo}"),
            SubsurfaceMedium {
                albedo: [albedo; 3],
                ..base
            },
            right,
            false,
        );
        let pixels = render_at(&path, Method::Volpath, 32);
        remove(&path);
        pixels
    };
    let (bright, darker) = (plain(0.98), plain(dark));
    for (name, columns, reference) in [
        ("left", left_columns.clone(), &bright),
        ("right", right_columns.clone(), &darker),
    ] {
        let (m, se) = region(&textured, columns.clone());
        let (r, rse) = region(reference, columns);
        eprintln!("volpath {name}: textured {m:.4} +- {se:.4}, untextured {r:.4} +- {rse:.4}");
        assert!(
            (m - r).abs() <= 4.0 * se.hypot(rse) + 0.01 * r,
            "{name}: {m} +- {se} vs {r} +- {rse}"
        );
    }
    let (l, _) = region(&textured, left_columns.clone());
    let (r, _) = region(&textured, right_columns.clone());
    assert!(r < 0.8 * l, "the texture darkens the right half: {l} vs {r}");
    for method in [Method::Learned, Method::Auto] {
        let pixels = render_at(&path, method, 32);
        for (name, columns) in [("left", left_columns.clone()), ("right", right_columns.clone())] {
            let (m, se) = region(&pixels, columns.clone());
            let (v, vse) = region(&textured, columns);
            eprintln!(
                "{method} {name}: {m:.4} +- {se:.4} against volpath {v:.4} +- {vse:.4} ({:+.1}%)",
                100.0 * (m / v - 1.0)
            );
            assert!(
                (m - v).abs() <= 4.0 * se.hypot(vse) + 0.08 * v,
                "{method} {name}: {m} vs {v}"
            );
        }
    }
    remove(&path);
}

/// metallicRoughnessTexture scales metallicFactor by its blue channel and
/// roughnessFactor by its green (linear values). In a white furnace a flat
/// surface returns its directional albedo, so each texel of a quad renders
/// as the albedo that the BRDF of its own factors predicts for the pixel's
/// view direction, within 4 standard errors and 1%.
#[test]
fn a_metallic_roughness_texture_sets_metal_and_roughness_per_texel() {
    let image = RgbaImage::from_fn(4, 4, |x, y| image::Rgba([0, 40 + 60 * y as u8, 85 * x as u8, 255]));
    let path = textured_quad("metal", &encoded(&image, ImageFormat::Png), "image/png", |j| {
        let m = &mut j["materials"][0];
        m.as_object_mut().unwrap().remove("extensions");
        m["pbrMetallicRoughness"] = json!({
            "baseColorFactor": [0.5, 0.5, 0.5, 1.0],
            "metallicFactor": 1.0,
            "roughnessFactor": 0.8,
            "metallicRoughnessTexture": { "index": 0 }
        });
    });
    let means = texel_means(&path);
    let tan = (0.5f32 * 40f32.to_radians()).tan();
    for (i, mean) in means.iter().enumerate() {
        let (tx, ty) = (i % 4, i / 4);
        let texel = image.get_pixel(tx as u32, ty as u32).0;
        let brdf = MetallicRoughness::new(
            Vec3::splat(0.5),
            f32::from(texel[2]) / 255.0,
            0.8 * f32::from(texel[1]) / 255.0,
            1.5,
            1.0,
            Vec3::ONE,
        );
        // The mean over the block's pixels of the albedo at each one's view cosine.
        let expected = (2..14)
            .flat_map(|y| (2..14).map(move |x| (16 * tx + x, 16 * ty + y)))
            .map(|(x, y)| {
                let ndc = Vec2::new((x as f32 + 0.5) / 32.0 - 1.0, 1.0 - (y as f32 + 0.5) / 32.0) * tan;
                f64::from(brdf.albedo(1.0 / ndc.extend(1.0).length()).y)
            })
            .sum::<f64>()
            / 144.0;
        let (m, se) = mean[1];
        assert!(
            (m - expected).abs() <= 4.0 * se + 0.01 * expected,
            "texel {i}: {m} +- {se}, expected {expected}"
        );
    }
    remove(&path);
}

/// normalTexture bends the shading normal in the tangent frame that
/// MikkTSpace gives the quad's uv (the file has no TANGENT): +x along u,
/// +y up the image. Under a directional light a Lambertian returns
/// E cos / pi with the bent normal's cosine, so the left half (tilted
/// towards +x) and the right half (tilted up, +y) each render as that
/// cosine predicts, within 4 standard errors and 0.5%; a tangent frame
/// flipped or turned in either axis would be off by 10% or more.
#[test]
fn a_normal_texture_bends_the_shading_normal() {
    let tilt = 30f32.to_radians();
    let encode = |n: Vec3| n.to_array().map(|c| (255.0 * (0.5 + 0.5 * c)).round() as u8);
    let [l, r] = [
        Vec3::new(tilt.sin(), 0.0, tilt.cos()),
        Vec3::new(0.0, tilt.sin(), tilt.cos()),
    ]
    .map(encode);
    let image = RgbaImage::from_fn(2, 1, |x, _| {
        let [r, g, b] = if x == 0 { l } else { r };
        image::Rgba([r, g, b, 255])
    });
    let wi = Vec3::new(0.6, 0.3, 0.74).normalize();
    let path = textured_quad("normal", &encoded(&image, ImageFormat::Png), "image/png", |j| {
        let m = &mut j["materials"][0];
        m["pbrMetallicRoughness"]
            .as_object_mut()
            .unwrap()
            .remove("baseColorTexture");
        m["normalTexture"] = json!({ "index": 0 });
        j["scenes"][0].as_object_mut().unwrap().remove("extras");
        j["extensionsUsed"] = json!(["KHR_lights_punctual", "KHR_materials_specular"]);
        j["extensions"] = json!({ "KHR_lights_punctual": { "lights": [
            { "type": "directional", "color": [1.0, 1.0, 1.0], "intensity": 2.0 }
        ] } });
        let rotation = glam::Quat::from_rotation_arc(Vec3::NEG_Z, -wi);
        let nodes = j["nodes"].as_array_mut().unwrap();
        nodes.push(json!({ "rotation": rotation.to_array(), "extensions": { "KHR_lights_punctual": { "light": 0 } } }));
        let count = nodes.len();
        j["scenes"][0]["nodes"] = json!((0..count).collect::<Vec<_>>());
    });
    let means = texel_means(&path);
    let decode = |c: [u8; 3]| (Vec3::from(c.map(|c| f32::from(c) / 255.0)) * 2.0 - Vec3::ONE).normalize();
    for (i, mean) in means.iter().enumerate() {
        let bent = decode(if i % 4 < 2 { l } else { r });
        let expected = f64::from(2.0 * bent.dot(wi) / std::f32::consts::PI);
        let (m, se) = mean[1];
        assert!(
            (m - expected).abs() <= 4.0 * se + 5e-3 * expected,
            "block {i}: {m} +- {se}, expected {expected}"
        );
    }
    remove(&path);
}

/// emissiveTexture scales emissiveFactor: a black quad that emits through
/// the checker shows each texel times the factor, which the camera's rays
/// see directly (within 0.1%).
#[test]
fn an_emissive_texture_scales_the_emission() {
    let texture = checker();
    let path = textured_quad("emissive", &encoded(&texture, ImageFormat::Png), "image/png", |j| {
        let m = &mut j["materials"][0];
        m["pbrMetallicRoughness"] = json!({ "baseColorFactor": [0.0, 0.0, 0.0, 1.0], "metallicFactor": 0.0 });
        m["emissiveFactor"] = json!([1.0, 0.5, 1.0]);
        m["emissiveTexture"] = json!({ "index": 0 });
    });
    let means = texel_means(&path);
    for (i, mean) in means.iter().enumerate() {
        let texel = texture.get_pixel(i as u32 % 4, i as u32 / 4).0;
        for (c, factor) in [1.0, 0.5, 1.0].into_iter().enumerate() {
            let expected = f64::from(srgb_to_linear(texel[c]) * factor);
            let (m, _) = mean[c];
            assert!(
                (m - expected).abs() <= 1e-3 * expected + 1e-6,
                "texel {i} channel {c}: {m}, expected {expected}"
            );
        }
    }
    remove(&path);
}

/// On an SSS material, KHR_materials_volume_scatter's multiscatterColorTexture
/// (the name KHR_materials_scatter gives it) is the albedo's texture, in the
/// base colour texture's place: the same texture under either name renders
/// the same image, sample for sample.
#[test]
fn a_multiscatter_texture_is_the_sss_albedo_texture() {
    let medium = SubsurfaceMedium {
        sigma_t: [30.0; 3],
        albedo: [0.98; 3],
        g: 0.0,
        eta: 1.33,
        roughness: 0.0,
    };
    let path = textured_sphere("base-named", medium, 100, true);
    let by_base_color = render_at(&path, Method::Volpath, 4);
    let mut json: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let m = &mut json["materials"][0];
    let info = m["pbrMetallicRoughness"]
        .as_object_mut()
        .unwrap()
        .remove("baseColorTexture")
        .unwrap();
    m["extensions"]["KHR_materials_volume_scatter"] = json!({ "multiscatterColorTexture": info });
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    let scene = load(&path, &LoadOptions::default()).unwrap();
    assert!(scene.materials[0].textures.base_color.is_some());
    assert_eq!(render_at(&path, Method::Volpath, 4), by_base_color);
    remove(&path);
}

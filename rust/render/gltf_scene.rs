//! glTF 2.0 (.gltf/.glb) to [`Scene`]: the default (or first) scene's node
//! hierarchy in world space, one [`Object`] per triangle primitive instance.
//!
//! Materials, one per glTF material (primitives without one get a grey diffuse
//! of albedo 0.8). Textures ([`super::gltf_texture`]): `baseColorTexture`
//! (sRGB) and `COLOR_0` scale the base colour, or an SSS material's
//! multiple-scattering colour at each entry (not glass's);
//! `metallicRoughnessTexture`, `normalTexture` and `emissiveTexture` do what
//! glTF says; every other texture is left out, with a warning that names it:
//!
//! * emission = `emissiveFactor` x `KHR_materials_emissive_strength` (default 1).
//! * **Subsurface** when the material has `KHR_materials_volume_scatter` (read
//!   raw: the gltf crate does not know it) or SSS keys in its `extras`. Per RGB
//!   channel, sigma_t = -ln(`attenuationColor`) / `attenuationDistance`
//!   (KHR_materials_volume; the colour must lie in (0, 1) and the distance be
//!   finite and > 0, as the walk needs sigma_t > 0); the single-scattering
//!   albedo comes from `multiscatterColor` A (default 0) by the Kulla-Conty
//!   inversion of the KHR_materials_volume_scatter draft,
//!   albedo = 1 - (4.09712 + 4.20863 A - sqrt(9.59217 + 41.6808 A + 17.7126 A^2))^2,
//!   clamped to [0, 1]; g = `scatterAnisotropy` (default 0); eta =
//!   `KHR_materials_ior` (default 1.5). Material `extras`
//!   `{"sigma_t": [r, g, b] or x, "albedo": [r, g, b] or x, "g": x, "eta": x}`
//!   override any of these. The ranges are those of [`WalkMedium::new`].
//!   `roughnessFactor` > 0 makes the boundary a rough (GGX) dielectric.
//! * else **Dielectric** when `KHR_materials_transmission` has a factor > 0
//!   (eta = ior, default 1.5), absorbing inside by Beer-Lambert where
//!   `KHR_materials_volume` gives an attenuation: -ln(attenuationColor) /
//!   attenuationDistance per unit length; rough by `roughnessFactor`.
//! * else the **metallic-roughness** BRDF of `baseColorFactor` (rgb),
//!   `metallicFactor` and `roughnessFactor`, its dielectric layer set by the
//!   ior and `KHR_materials_specular` (`specularFactor`,
//!   `specularColorFactor`). Without metal or specular layer
//!   (`specularFactor` 0) it is exactly a Lambertian, and shaded as one
//!   (**Diffuse**).
//!
//! An SSS object must be a closed mesh (the walk needs an inside), unless
//! [`LoadOptions::allow_open_sss`]; a closed one wound inward is flipped.
//!
//! The environment is the `"environment"` key of the scene's `extras` (else the
//! asset's): `{"color": [r, g, b]}` or `{"map": "file.exr" | "file.hdr",
//! "strength": s}`, the map relative to the glTF file. KHR_lights_punctual
//! lights shine along their node's -z; `range` is ignored (the renderer's
//! lights fall off physically). The camera is the first perspective camera in
//! the node hierarchy (or the one [`LoadOptions::camera`] picks), its node's
//! scale removed.
//!
//! Viewer assets often carry neither camera nor light. A file without a
//! perspective camera is framed from +z, as glTF viewers do; one where
//! nothing emits is lit by a white environment; each with a warning.

use std::path::{Path, PathBuf};

use glam::{Affine3A, Mat4, Vec2, Vec3, Vec4};
use serde::Deserialize;
use serde_json::Value;

use super::gltf_texture::{Images, Transform};
use super::metallic_roughness::MetallicRoughness;
use super::scene::{
    Camera, Environment, Material, MaterialTextures, Object, PunctualLight, Scene, SubsurfaceMedium, Surface,
    VertexAttributes,
};
use super::texture::Encoding;
use crate::error::{Error, Result};
use crate::geometry::load::{default_scene, import_gltf, world_nodes, world_triangles};
use crate::geometry::tangents::mikktspace;
use crate::geometry::TriangleMesh;
use crate::medium::albedo_from_multiscatter;
use crate::volpath::WalkMedium;

/// What [`load`] tolerates and overrides.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Keep SSS objects whose mesh is not closed, with a warning, instead of
    /// failing: for a quick look at a scene, not for a correct image (the walk
    /// can leave such a mesh through a hole).
    pub allow_open_sss: bool,
    /// The perspective camera to render through, by its place in node order
    /// (None: the first).
    pub camera: Option<usize>,
    /// Light the scene with this environment instead of the file's.
    pub environment: Option<EnvironmentOverride>,
}

/// An environment given on the command line: a colour or a radiance map
/// (.exr or .hdr, equirectangular), scaled by `strength`.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentOverride {
    pub source: EnvironmentSource,
    pub strength: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub enum EnvironmentSource {
    Color(Vec3),
    Map(PathBuf),
}

/// Vertical field of view of the camera that frames a file without one.
const FRAMING_YFOV: f32 = 0.7; // 40 degrees

/// Albedo of the primitives that have no material.
const DEFAULT_ALBEDO: f32 = 0.8;

/// Index of refraction when KHR_materials_ior is absent (glTF's default).
const DEFAULT_IOR: f32 = 1.5;

/// Loads and validates a scene; every error names the file and the element.
pub fn load(path: &Path, options: &LoadOptions) -> Result<Scene> {
    let (document, buffers) = import_gltf(path)?;
    let scene = default_scene(path, &document)?;
    let nodes = world_nodes(path, &scene)?;
    let mut images = Images::new(path, &document, &buffers);
    let mut materials = document
        .materials()
        .map(|m| material(path, &m, &mut images))
        .collect::<Result<Vec<_>>>()?;
    let mut default_material = None;
    let mut objects = Vec::new();
    for (node, world_from_node) in &nodes {
        let Some(mesh) = node.mesh() else { continue };
        for primitive in mesh.primitives() {
            let material = match primitive.material().index() {
                Some(index) => index,
                None => *default_material.get_or_insert_with(|| {
                    materials.push(Material {
                        name: "default".into(),
                        emission: Vec3::ZERO,
                        surface: Surface::Diffuse {
                            albedo: Vec3::splat(DEFAULT_ALBEDO),
                        },
                        textures: Default::default(),
                    });
                    materials.len() - 1
                }),
            };
            let name = object_name(node, &mesh, primitive.index());
            let t = world_triangles(path, &mesh, &primitive, &buffers, *world_from_node)?;
            let mut attributes = vertex_attributes(path, &name, &materials[material], t.texcoords, t.colors)?;
            let mesh = TriangleMesh::new(name.clone(), t.positions, t.indices, Some(t.normals))
                .map_err(|e| Error::file(path, e.to_string()))?;
            if mesh.dropped_degenerate > 0 {
                log::warn!(
                    "{}: mesh '{name}': dropped {} degenerate triangles",
                    path.display(),
                    mesh.dropped_degenerate
                );
            }
            let mesh = match materials[material].surface {
                Surface::Subsurface(_) => closed_outward(path, mesh, &materials[material].name, options)?,
                _ => mesh,
            };
            // After every change to the faces: the frames are per corner.
            if let Some((normal, _)) = materials[material].textures.normal {
                attributes.tangents = Some(match t.tangents {
                    Some(tangents) => mesh.indices.iter().flatten().map(|&i| tangents[i as usize]).collect(),
                    None => mikktspace(&mesh, &attributes.texcoords[normal.texcoord])
                        .map_err(|e| Error::file(path, format!("mesh '{name}': tangents: {e}")))?,
                });
            }
            objects.push(Object {
                name,
                mesh,
                material,
                attributes,
            });
        }
    }
    let camera = camera(path, &nodes, &objects, options.camera)?;
    let punctual_lights = punctual_lights(path, &nodes)?;
    let mut environment = match &options.environment {
        Some(o) => Some(override_environment(o)?),
        None => environment(path, &document, &scene)?,
    };
    let emits = objects
        .iter()
        .any(|o| materials[o.material].emission.max_element() > 0.0)
        || environment.as_ref().is_some_and(emits_light)
        || punctual_lights.iter().any(|&l| power(l).max_element() > 0.0);
    if !emits {
        if options.environment.is_some() {
            return Err(Error::file(path, "nothing emits light, the given environment included"));
        }
        log::warn!(
            "{}: nothing emits light (no emissive material, environment or punctual light); \
             lit by a white environment of radiance 1 (--env sets another)",
            path.display()
        );
        environment = Some(Environment::Constant(Vec3::ONE));
    }
    Ok(Scene {
        source: path.to_path_buf(),
        camera,
        objects,
        materials,
        environment,
        punctual_lights,
        images: images.decoded,
    })
}

/// The property of KHR_materials_volume_scatter that holds a texture of its
/// multiscatterColor.
const MULTISCATTER_TEXTURE: &str = "multiscatterColorTexture";

/// What a primitive's material reads of its texture coordinates and colours:
/// the set its base colour texture names (which must exist), and COLOR_0 on
/// every surface but glass.
fn vertex_attributes(
    path: &Path,
    object: &str,
    material: &Material,
    texcoords: Vec<Vec<Vec2>>,
    colors: Option<Vec<Vec4>>,
) -> Result<VertexAttributes> {
    let has_base_color = !matches!(material.surface, Surface::Dielectric { .. });
    for (name, texture) in material.textures.iter() {
        if texture.texcoord >= texcoords.len() {
            return Err(Error::file(
                path,
                format!(
                    "mesh '{object}': material '{}' reads TEXCOORD_{} for its {name}, \
                     which the primitive lacks (texture coordinate sets: {})",
                    material.name,
                    texture.texcoord,
                    texcoords.len()
                ),
            ));
        }
    }
    if colors.is_some() && !has_base_color {
        log::warn!(
            "{}: mesh '{object}': COLOR_0 is ignored: material '{}' is glass",
            path.display(),
            material.name
        );
    }
    Ok(VertexAttributes {
        texcoords: if material.textures.iter().next().is_some() {
            texcoords
        } else {
            Vec::new()
        },
        colors: colors.filter(|_| has_base_color),
        tangents: None,
    })
}

/// "node/mesh", with "#k" for primitive k of a mesh that has several.
fn object_name(node: &gltf::Node, mesh: &gltf::Mesh, primitive: usize) -> String {
    let node_name = node
        .name()
        .map_or_else(|| format!("node{}", node.index()), str::to_owned);
    let mesh_name = mesh
        .name()
        .map_or_else(|| format!("mesh{}", mesh.index()), str::to_owned);
    if mesh.primitives().len() > 1 {
        format!("{node_name}/{mesh_name}#{primitive}")
    } else {
        format!("{node_name}/{mesh_name}")
    }
}

/// SSS parameters given directly in a material's `extras`.
#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct MediumExtras {
    sigma_t: Option<Channels>,
    albedo: Option<Channels>,
    g: Option<f64>,
    eta: Option<f64>,
}

/// One value for all three channels, or one each.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(untagged)]
enum Channels {
    Gray(f64),
    Rgb([f64; 3]),
}

impl Channels {
    fn rgb(self) -> [f64; 3] {
        match self {
            Channels::Gray(x) => [x; 3],
            Channels::Rgb(rgb) => rgb,
        }
    }
}

/// The KHR_materials_volume_scatter draft's parameters.
#[derive(Debug, Deserialize)]
#[serde(default, rename_all = "camelCase")]
struct VolumeScatter {
    multiscatter_color: [f64; 3],
    scatter_anisotropy: f64,
}

impl Default for VolumeScatter {
    fn default() -> Self {
        VolumeScatter {
            multiscatter_color: [0.0; 3],
            scatter_anisotropy: 0.0,
        }
    }
}

fn material(path: &Path, m: &gltf::Material, images: &mut Images) -> Result<Material> {
    let name = m
        .name()
        .map_or_else(|| format!("material{}", m.index().unwrap_or(0)), str::to_owned);
    let fail = |message: String| Error::file(path, format!("material '{name}': {message}"));
    let pbr = m.pbr_metallic_roughness();
    let emission = Vec3::from(m.emissive_factor()) * m.emissive_strength().unwrap_or(1.0);
    if !(emission.is_finite() && emission.min_element() >= 0.0) {
        return Err(fail(format!("emission {emission} must be finite and >= 0")));
    }
    let ior = m.ior().unwrap_or(DEFAULT_IOR);
    let roughness = pbr.roughness_factor();
    if !(0.0..=1.0).contains(&roughness) {
        return Err(fail(format!("roughnessFactor {roughness} must lie in [0, 1]")));
    }
    let surface = if let Some(medium) = subsurface(m, ior, roughness, &fail)? {
        Surface::Subsurface(medium)
    } else if m.transmission().is_some_and(|t| t.transmission_factor() > 0.0) {
        if !(ior.is_finite() && ior > 0.0) {
            return Err(fail(format!("ior = {ior}: expected a finite value > 0")));
        }
        Surface::Dielectric {
            eta: ior,
            absorption: absorption(m, &fail)?,
            roughness,
        }
    } else {
        let brdf = metallic_roughness(m, ior, roughness, &fail)?;
        if brdf.is_lambertian() {
            Surface::Diffuse {
                albedo: brdf.base_color(),
            }
        } else {
            Surface::Glossy(Box::new(brdf))
        }
    };
    // An SSS material's multiple-scattering colour may have its own texture
    // (KHR_materials_scatter's name); it takes the base colour's place.
    let multiscatter = m
        .extension_value("KHR_materials_volume_scatter")
        .and_then(|e| e.get(MULTISCATTER_TEXTURE))
        .filter(|_| matches!(surface, Surface::Subsurface(_)));
    let base_color = match multiscatter {
        Some(info) => Some(images.texture_info_json(
            info,
            Encoding::Srgb,
            &format!("material '{name}': KHR_materials_volume_scatter.{MULTISCATTER_TEXTURE}"),
        )?),
        None => None,
    };
    let mut read = |info: Option<gltf::texture::Info>, encoding, what: &str, applies: bool| match info {
        Some(info) if applies => images
            .texture(&info, encoding, &format!("material '{name}': {what}"))
            .map(Some),
        _ => Ok(None),
    };
    let textures = MaterialTextures {
        base_color: match base_color {
            Some(texture) => Some(texture),
            None => read(
                pbr.base_color_texture(),
                Encoding::Srgb,
                "baseColorTexture",
                !matches!(surface, Surface::Dielectric { .. }),
            )?,
        },
        metallic_roughness: read(
            pbr.metallic_roughness_texture(),
            Encoding::Linear,
            "metallicRoughnessTexture",
            matches!(surface, Surface::Glossy(_)),
        )?,
        // The closure's last use: the normal texture's info is of another type.
        emissive: read(
            m.emissive_texture(),
            Encoding::Srgb,
            "emissiveTexture",
            emission != Vec3::ZERO,
        )?,
        normal: match m.normal_texture() {
            Some(normal) if matches!(surface, Surface::Diffuse { .. } | Surface::Glossy(_)) => {
                let what = format!("material '{name}': normalTexture");
                let transform = normal
                    .extension_value("KHR_texture_transform")
                    .map(Transform::from_json);
                let texture = images.texture_at(
                    &normal.texture(),
                    normal.tex_coord(),
                    transform,
                    Encoding::Linear,
                    &what,
                )?;
                Some((texture, normal.scale()))
            }
            _ => None,
        },
    };
    let multiscatter_name = format!("KHR_materials_volume_scatter.{MULTISCATTER_TEXTURE}");
    let mut read_names: Vec<&str> = textures.iter().map(|(name, _)| name).collect();
    if multiscatter.is_some() {
        read_names.retain(|&t| t != "baseColorTexture");
        read_names.push(&multiscatter_name);
    }
    let ignored: Vec<String> = ignored_textures(m)
        .into_iter()
        .filter(|t| !read_names.contains(&t.as_str()))
        .collect();
    // Rasterisers' stand-ins for what a path tracer computes.
    let (unneeded, ignored): (Vec<String>, Vec<String>) = ignored
        .into_iter()
        .partition(|t| t == "occlusionTexture" || t == "KHR_materials_volume.thicknessTexture");
    if !unneeded.is_empty() {
        log::warn!(
            "{}: material '{name}': {} not read: a path tracer computes occlusion and traces \
             the volume's own thickness",
            path.display(),
            unneeded.join(", ")
        );
    }
    if !ignored.is_empty() {
        log::warn!(
            "{}: material '{name}': textures are ignored (factors only): {}",
            path.display(),
            ignored.join(", ")
        );
    }
    Ok(Material {
        name,
        emission,
        surface,
        textures,
    })
}

/// The core material's factors, checked against their ranges (`roughness`
/// already was).
fn metallic_roughness(
    m: &gltf::Material,
    ior: f32,
    roughness: f32,
    fail: &dyn Fn(String) -> Error,
) -> Result<MetallicRoughness> {
    let pbr = m.pbr_metallic_roughness();
    let base = Vec3::from_slice(&pbr.base_color_factor()[..3]);
    if !(base.is_finite() && base.min_element() >= 0.0 && base.max_element() <= 1.0) {
        return Err(fail(format!("baseColorFactor {base} must lie in [0, 1]")));
    }
    let unit = |what: &str, x: f32| {
        if (0.0..=1.0).contains(&x) {
            Ok(x)
        } else {
            Err(fail(format!("{what} {x} must lie in [0, 1]")))
        }
    };
    let metallic = unit("metallicFactor", pbr.metallic_factor())?;
    let (specular, color) = m.specular().map_or((1.0, Vec3::ONE), |s| {
        (s.specular_factor(), Vec3::from(s.specular_color_factor()))
    });
    let specular = unit("KHR_materials_specular.specularFactor", specular)?;
    if !(color.is_finite() && color.min_element() >= 0.0) {
        return Err(fail(format!(
            "KHR_materials_specular.specularColorFactor {color} must be finite and >= 0"
        )));
    }
    if !(ior.is_finite() && ior >= 1.0) {
        return Err(fail(format!("ior = {ior}: expected a finite value >= 1")));
    }
    Ok(MetallicRoughness::new(base, metallic, roughness, ior, specular, color))
}

/// The textures a material names: the core ones, those of the extensions the
/// gltf crate parses, and every `...Texture` property of the others, as
/// "extension.property".
fn ignored_textures(m: &gltf::Material) -> Vec<String> {
    let pbr = m.pbr_metallic_roughness();
    let core = [
        ("baseColorTexture", pbr.base_color_texture().is_some()),
        ("metallicRoughnessTexture", pbr.metallic_roughness_texture().is_some()),
        ("normalTexture", m.normal_texture().is_some()),
        ("occlusionTexture", m.occlusion_texture().is_some()),
        ("emissiveTexture", m.emissive_texture().is_some()),
        (
            "KHR_materials_transmission.transmissionTexture",
            m.transmission().and_then(|t| t.transmission_texture()).is_some(),
        ),
        (
            "KHR_materials_volume.thicknessTexture",
            m.volume().and_then(|v| v.thickness_texture()).is_some(),
        ),
        (
            "KHR_materials_specular.specularTexture",
            m.specular().and_then(|s| s.specular_texture()).is_some(),
        ),
        (
            "KHR_materials_specular.specularColorTexture",
            m.specular().and_then(|s| s.specular_color_texture()).is_some(),
        ),
    ];
    let mut names: Vec<String> = core
        .iter()
        .filter(|(_, used)| *used)
        .map(|(n, _)| n.to_string())
        .collect();
    for (extension, value) in m.extensions().into_iter().flatten() {
        if let Value::Object(properties) = value {
            names.extend(
                properties
                    .keys()
                    .filter(|k| k.ends_with("Texture"))
                    .map(|k| format!("{extension}.{k}")),
            );
        }
    }
    names
}

/// The medium, when the material asks for one (see the module doc), validated
/// per channel by [`WalkMedium::new`].
fn subsurface(
    m: &gltf::Material,
    ior: f32,
    roughness: f32,
    fail: &dyn Fn(String) -> Error,
) -> Result<Option<SubsurfaceMedium>> {
    let extras: MediumExtras = match m.extras() {
        Some(raw) => match serde_json::from_str::<Value>(raw.get()) {
            Ok(value @ Value::Object(_)) => serde_json::from_value(value).map_err(|e| fail(format!("extras: {e}")))?,
            _ => MediumExtras::default(),
        },
        None => MediumExtras::default(),
    };
    let scatter = m.extension_value("KHR_materials_volume_scatter");
    let from_extras = extras.sigma_t.is_some() || extras.albedo.is_some() || extras.g.is_some() || extras.eta.is_some();
    if scatter.is_none() && !from_extras {
        return Ok(None);
    }
    let scatter: VolumeScatter = match scatter {
        Some(value) => {
            serde_json::from_value(value.clone()).map_err(|e| fail(format!("KHR_materials_volume_scatter: {e}")))?
        }
        None => VolumeScatter::default(),
    };
    let sigma_t = match extras.sigma_t {
        Some(channels) => channels.rgb(),
        None => sigma_t_from_volume(m, fail)?,
    };
    let albedo = match extras.albedo {
        Some(channels) => channels.rgb(),
        None => {
            let a = scatter.multiscatter_color;
            if !a.iter().all(|c| (0.0..=1.0).contains(c)) {
                return Err(fail(format!("multiscatterColor {a:?} must lie in [0, 1]")));
            }
            a.map(albedo_from_multiscatter)
        }
    };
    let g = extras.g.unwrap_or(scatter.scatter_anisotropy);
    let eta = extras.eta.unwrap_or(f64::from(ior));
    for c in 0..3 {
        WalkMedium::new(sigma_t[c], albedo[c], g, eta).map_err(|e| fail(format!("subsurface medium: {e}")))?;
    }
    Ok(Some(SubsurfaceMedium {
        sigma_t,
        albedo,
        g,
        eta,
        roughness: f64::from(roughness),
    }))
}

/// sigma_t = -ln(attenuationColor) / attenuationDistance, per channel.
fn sigma_t_from_volume(m: &gltf::Material, fail: &dyn Fn(String) -> Error) -> Result<[f64; 3]> {
    let Some(volume) = m.volume() else {
        return Err(fail(
            "subsurface without KHR_materials_volume or extras sigma_t: the extinction is unknown".into(),
        ));
    };
    let distance = volume.attenuation_distance();
    if !(distance.is_finite() && distance > 0.0) {
        return Err(fail(format!(
            "attenuationDistance = {distance}: a subsurface medium needs a finite distance > 0 (sigma_t > 0)"
        )));
    }
    let color = volume.attenuation_color();
    if !color.iter().all(|&c| c > 0.0 && c < 1.0) {
        return Err(fail(format!(
            "attenuationColor {color:?}: each channel must lie in (0, 1) (sigma_t finite and > 0)"
        )));
    }
    Ok(color.map(|c| -f64::from(c).ln() / f64::from(distance)))
}

/// The Beer-Lambert coefficient of a transmissive material's volume (zero
/// without a volume or with an infinite attenuationDistance, glTF's default).
fn absorption(m: &gltf::Material, fail: &dyn Fn(String) -> Error) -> Result<Vec3> {
    let Some(volume) = m.volume().filter(|v| v.attenuation_distance().is_finite()) else {
        return Ok(Vec3::ZERO);
    };
    let distance = volume.attenuation_distance();
    let color = Vec3::from(volume.attenuation_color());
    if !(distance > 0.0 && color.min_element() > 0.0 && color.max_element() <= 1.0) {
        return Err(fail(format!(
            "KHR_materials_volume: attenuationColor {color} in (0, 1] and attenuationDistance {distance} > 0 expected"
        )));
    }
    Ok(-color.map(f32::ln) / distance)
}

/// An SSS boundary must be closed and wound outward: the walk decides inside
/// from the winding.
fn closed_outward(path: &Path, mesh: TriangleMesh, material: &str, options: &LoadOptions) -> Result<TriangleMesh> {
    let t = mesh.topology();
    if !t.is_closed() {
        let message = format!(
            "mesh '{}' has material '{material}' (subsurface) but is not closed: {} boundary edges, \
             {} non-manifold edges, {} inconsistently oriented edges",
            mesh.name, t.boundary_edges, t.non_manifold_edges, t.inconsistent_edges
        );
        if !options.allow_open_sss {
            return Err(Error::file(path, message));
        }
        log::warn!("{}: {message}; kept (allow_open_sss)", path.display());
        return Ok(mesh);
    }
    let volume: f64 = (0..mesh.indices.len())
        .map(|f| {
            let [a, b, c] = mesh.triangle(f).map(|p| p.as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum();
    let (lo, hi) = mesh.bounds();
    if volume.abs() <= 1e-9 * f64::from((hi - lo).max_element()).powi(3) {
        return Err(Error::file(
            path,
            format!("mesh '{}' (subsurface) encloses no volume", mesh.name),
        ));
    }
    if volume > 0.0 {
        return Ok(mesh);
    }
    log::warn!(
        "{}: mesh '{}' is wound inward; flipped it (and its normals) outward",
        path.display(),
        mesh.name
    );
    // Normals come from the same exporter as the winding, so they point inward too.
    Ok(TriangleMesh {
        indices: mesh.indices.iter().map(|&[a, b, c]| [a, c, b]).collect(),
        normals: mesh.normals.iter().map(|&n| -n).collect(),
        ..mesh
    })
}

fn camera(path: &Path, nodes: &[(gltf::Node, Mat4)], objects: &[Object], choice: Option<usize>) -> Result<Camera> {
    let perspective: Vec<_> = nodes
        .iter()
        .filter_map(|(node, world)| match node.camera()?.projection() {
            gltf::camera::Projection::Perspective(p) => Some((node, world, p.yfov(), p.aspect_ratio())),
            gltf::camera::Projection::Orthographic(_) => None,
        })
        .collect();
    let Some(&(node, world_from_node, yfov, aspect_ratio)) = perspective.get(choice.unwrap_or(0)) else {
        if let Some(n) = choice {
            return Err(Error::file(
                path,
                format!("--camera {n}: the file has {} perspective cameras", perspective.len()),
            ));
        }
        let why = if nodes.iter().any(|(n, _)| n.camera().is_some()) {
            "only orthographic cameras, which are not supported"
        } else {
            "no camera"
        };
        let camera =
            framing_camera(objects).ok_or_else(|| Error::file(path, format!("{why}, and no mesh to frame")))?;
        log::warn!("{}: {why}; framing the scene's bounds from +z", path.display());
        return Ok(camera);
    };
    let fail = |message: String| {
        let name = node
            .name()
            .map_or_else(|| format!("node{}", node.index()), str::to_owned);
        Error::file(path, format!("camera node '{name}': {message}"))
    };
    if !(yfov > 0.0 && yfov < std::f32::consts::PI) {
        return Err(fail(format!("yfov = {yfov}: expected radians in (0, pi)")));
    }
    if let Some(aspect) = aspect_ratio.filter(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(fail(format!("aspectRatio = {aspect}: expected a finite value > 0")));
    }
    let (_, rotation, translation) = world_from_node.to_scale_rotation_translation();
    if !(rotation.is_finite() && translation.is_finite()) {
        return Err(fail("degenerate transform".into()));
    }
    Ok(Camera {
        world_from_camera: Affine3A::from_rotation_translation(rotation, translation),
        yfov,
        aspect_ratio,
    })
}

fn punctual_lights(path: &Path, nodes: &[(gltf::Node, Mat4)]) -> Result<Vec<PunctualLight>> {
    let mut lights = Vec::new();
    for (node, world_from_node) in nodes {
        let Some(light) = node.light() else { continue };
        let name = light
            .name()
            .map_or_else(|| format!("light{}", light.index()), str::to_owned);
        let fail = |message: String| Error::file(path, format!("light '{name}': {message}"));
        let (intensity, color) = (light.intensity(), Vec3::from(light.color()));
        if !(intensity.is_finite() && intensity >= 0.0) {
            return Err(fail(format!("intensity = {intensity}: expected a finite value >= 0")));
        }
        if !(color.is_finite() && color.min_element() >= 0.0) {
            return Err(fail(format!("color {color} must be finite and >= 0")));
        }
        let position = world_from_node.transform_point3(Vec3::ZERO);
        let direction = world_from_node.transform_vector3(Vec3::NEG_Z).normalize_or_zero();
        if direction == Vec3::ZERO {
            return Err(fail("its node's transform collapses the -z axis".into()));
        }
        lights.push(match light.kind() {
            gltf::khr_lights_punctual::Kind::Point => PunctualLight::Point {
                position,
                intensity: intensity * color,
            },
            gltf::khr_lights_punctual::Kind::Directional => PunctualLight::Directional {
                direction,
                irradiance: intensity * color,
            },
            gltf::khr_lights_punctual::Kind::Spot {
                inner_cone_angle,
                outer_cone_angle,
            } => {
                if !(0.0 <= inner_cone_angle
                    && inner_cone_angle < outer_cone_angle
                    && outer_cone_angle <= std::f32::consts::FRAC_PI_2)
                {
                    return Err(fail(format!(
                        "cone angles {inner_cone_angle}, {outer_cone_angle}: expected 0 <= inner < outer <= pi/2"
                    )));
                }
                PunctualLight::Spot {
                    position,
                    direction,
                    intensity: intensity * color,
                    inner_cone: inner_cone_angle,
                    outer_cone: outer_cone_angle,
                }
            }
        });
    }
    Ok(lights)
}

/// The `"environment"` entry of the scene's or asset's extras.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvironmentExtras {
    color: Option<[f32; 3]>,
    map: Option<String>,
    strength: Option<f32>,
}

fn environment(path: &Path, document: &gltf::Document, scene: &gltf::Scene) -> Result<Option<Environment>> {
    let entry = |extras: &gltf::json::Extras| -> Result<Option<Value>> {
        let Some(raw) = extras else { return Ok(None) };
        let value: Value = serde_json::from_str(raw.get()).map_err(|e| Error::file(path, format!("extras: {e}")))?;
        Ok(value.get("environment").cloned())
    };
    let Some(value) = entry(scene.extras())?.or(entry(&document.as_json().asset.extras)?) else {
        return Ok(None);
    };
    let fail = |message: String| Error::file(path, format!("environment: {message}"));
    let spec: EnvironmentExtras = serde_json::from_value(value).map_err(|e| fail(e.to_string()))?;
    match (spec.color, spec.map) {
        (Some(color), None) => {
            let color = Vec3::from(color);
            if !(color.is_finite() && color.min_element() >= 0.0) {
                return Err(fail(format!("color {color} must be finite and >= 0")));
            }
            Ok(Some(Environment::Constant(color)))
        }
        (None, Some(map)) => {
            let strength = spec.strength.unwrap_or(1.0);
            if !(strength.is_finite() && strength >= 0.0) {
                return Err(fail(format!("strength = {strength}: expected a finite value >= 0")));
            }
            let map_path = path.parent().unwrap_or(Path::new(".")).join(map);
            let (width, height, texels) = read_radiance_map(&map_path)?;
            Ok(Some(Environment::Map {
                width,
                height,
                texels,
                strength,
            }))
        }
        _ => Err(fail("expected exactly one of \"color\" and \"map\"".into())),
    }
}

/// An equirectangular radiance map: OpenEXR (first RGB(A) layer) or Radiance .hdr.
fn read_radiance_map(path: &Path) -> Result<(usize, usize, Vec<Vec3>)> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let (width, height, texels) = match extension.as_deref() {
        Some("exr") => {
            let image = exr::prelude::read_first_rgba_layer_from_file(
                path,
                |size, _| (size.width(), vec![Vec3::ZERO; size.area()]),
                |(width, texels): &mut (usize, Vec<Vec3>), at, (r, g, b, _): (f32, f32, f32, f32)| {
                    texels[at.y() * *width + at.x()] = Vec3::new(r, g, b);
                },
            )
            .map_err(|e| Error::file(path, e.to_string()))?;
            let size = image.layer_data.size;
            (size.width(), size.height(), image.layer_data.channel_data.pixels.1)
        }
        Some("hdr") => {
            let image = image::open(path)
                .map_err(|e| Error::file(path, e.to_string()))?
                .into_rgb32f();
            let texels = image.pixels().map(|p| Vec3::from(p.0)).collect();
            (image.width() as usize, image.height() as usize, texels)
        }
        _ => {
            return Err(Error::file(
                path,
                "unsupported environment map format (expected .exr or .hdr)",
            ))
        }
    };
    if let Some(i) = texels.iter().position(|t| !(t.is_finite() && t.min_element() >= 0.0)) {
        return Err(Error::file(
            path,
            format!(
                "texel ({}, {}) has radiance {}: expected finite values >= 0",
                i % width,
                i / width,
                texels[i]
            ),
        ));
    }
    Ok((width, height, texels))
}

/// A camera on +z looking down -z at the centre of the objects' bounds, far
/// enough that their bounding sphere fills the height of a [`FRAMING_YFOV`]
/// view. None without vertices.
fn framing_camera(objects: &[Object]) -> Option<Camera> {
    let points = objects.iter().flat_map(|o| o.mesh.positions.iter().copied());
    let (lo, hi) = points.fold(None, |b: Option<(Vec3, Vec3)>, p| {
        Some(b.map_or((p, p), |(lo, hi)| (lo.min(p), hi.max(p))))
    })?;
    let radius = (0.5 * (hi - lo).length()).max(1e-6);
    let distance = radius / (0.5 * FRAMING_YFOV).sin();
    Some(Camera {
        world_from_camera: Affine3A::from_translation(0.5 * (lo + hi) + Vec3::Z * distance),
        yfov: FRAMING_YFOV,
        aspect_ratio: None,
    })
}

/// The environment of [`LoadOptions::environment`].
fn override_environment(o: &EnvironmentOverride) -> Result<Environment> {
    let strength = o.strength;
    if !(strength.is_finite() && strength >= 0.0) {
        return Err(Error::Other(format!(
            "environment strength {strength}: expected a finite value >= 0"
        )));
    }
    match &o.source {
        EnvironmentSource::Color(color) if !(color.is_finite() && color.min_element() >= 0.0) => Err(Error::Other(
            format!("environment colour {color}: expected finite values >= 0"),
        )),
        EnvironmentSource::Color(color) => Ok(Environment::Constant(*color * strength)),
        EnvironmentSource::Map(map) => {
            let (width, height, texels) = read_radiance_map(map)?;
            Ok(Environment::Map {
                width,
                height,
                texels,
                strength,
            })
        }
    }
}

fn emits_light(environment: &Environment) -> bool {
    match environment {
        Environment::Constant(color) => color.max_element() > 0.0,
        Environment::Map { texels, strength, .. } => *strength > 0.0 && texels.iter().any(|t| t.max_element() > 0.0),
    }
}

fn power(light: PunctualLight) -> Vec3 {
    match light {
        PunctualLight::Point { intensity, .. } | PunctualLight::Spot { intensity, .. } => intensity,
        PunctualLight::Directional { irradiance, .. } => irradiance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multiscatter_inversion_spans_zero_to_one_and_increases() {
        assert!(albedo_from_multiscatter(0.0).abs() < 1e-5);
        assert!((albedo_from_multiscatter(1.0) - 1.0).abs() < 1e-4);
        let albedos: Vec<f64> = (0..=100).map(|i| albedo_from_multiscatter(i as f64 / 100.0)).collect();
        assert!(albedos.windows(2).all(|w| w[0] <= w[1]));
        // Multiple scattering darkens: the single-scattering albedo is the brighter one.
        assert!(albedos.iter().enumerate().all(|(i, &a)| a >= i as f64 / 100.0 - 1e-4));
    }
}

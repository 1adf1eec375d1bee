//! glTF 2.0 scenes written from meshes built in code: the project's own scenes
//! ([`super`]) and the loader's tests, in the conventions that
//! [`crate::render::gltf_scene::load`] reads.
//!
//! A scene is `name.gltf` plus `name.bin` (positions and normals as
//! little-endian f32, indices as u32), both complete before either is renamed
//! into place. The output depends only on what was added, in order, so that
//! rewriting an unchanged scene gives identical bytes.

use std::collections::BTreeSet;
use std::path::Path;

use glam::{Affine3A, Quat, Vec2, Vec3};
use serde_json::{json, Map, Value};

use crate::error::{Error, Result};
use crate::geometry::TriangleMesh;
use crate::io::write_atomically;
use crate::render::scene::SubsurfaceMedium;

/// A material to write: a surface and the radiance it emits.
#[derive(Clone, Debug, PartialEq)]
pub struct MaterialSpec {
    pub surface: SurfaceSpec,
    /// Emitted radiance, written as emissiveFactor (at most 1) times
    /// KHR_materials_emissive_strength.
    pub emission: Vec3,
}

/// How a written material scatters light.
#[derive(Clone, Debug, PartialEq)]
pub enum SurfaceSpec {
    /// baseColorFactor, not metallic.
    Diffuse { color: Vec3 },
    /// glTF's metallic-roughness BRDF, its dielectric layer glTF's default
    /// (ior 1.5, specularFactor 1).
    MetallicRoughness { color: Vec3, metallic: f32, roughness: f32 },
    /// KHR_materials_transmission (factor 1) with KHR_materials_ior.
    Dielectric { ior: f32 },
    /// A medium as glTF describes it (KHR_materials_volume + _volume_scatter).
    Volume(VolumeSpec),
    /// A medium given exactly, in the material's `extras` (scalars where the
    /// channels agree).
    Medium(SubsurfaceMedium),
}

/// KHR_materials_volume and KHR_materials_volume_scatter parameters; the
/// loader's module doc has the mapping to sigma_t and albedo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeSpec {
    pub attenuation_color: Vec3,
    pub attenuation_distance: f32,
    pub multiscatter_color: Vec3,
    pub scatter_anisotropy: f32,
    pub ior: f32,
    /// The boundary's roughnessFactor.
    pub roughness: f32,
}

impl MaterialSpec {
    pub fn diffuse(color: Vec3) -> Self {
        MaterialSpec {
            surface: SurfaceSpec::Diffuse { color },
            emission: Vec3::ZERO,
        }
    }

    /// A black diffuse surface that emits `radiance`: an area light.
    pub fn emitter(radiance: Vec3) -> Self {
        MaterialSpec {
            surface: SurfaceSpec::Diffuse { color: Vec3::ZERO },
            emission: radiance,
        }
    }
}

/// Index of a material in its [`SceneBuilder`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaterialId(usize);

/// Index of a texture in its [`SceneBuilder`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TextureId(usize);

/// Collects a scene's pieces as glTF JSON and one binary buffer.
#[derive(Debug, Default)]
pub struct SceneBuilder {
    materials: Vec<Value>,
    nodes: Vec<Value>,
    meshes: Vec<Value>,
    accessors: Vec<Value>,
    buffer_views: Vec<Value>,
    lights: Vec<Value>,
    images: Vec<Value>,
    samplers: Vec<Value>,
    textures: Vec<Value>,
    camera: Option<(Value, Value)>,
    environment: Option<Value>,
    extensions_used: BTreeSet<&'static str>,
    bin: Vec<u8>,
}

impl SceneBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// A pinhole camera at `eye` looking at `target` (replaces an earlier one).
    pub fn camera(&mut self, eye: Vec3, target: Vec3, up: Vec3, yfov_degrees: f32, aspect: f32) -> &mut Self {
        let rotation = glam::camera::model::look_at_quat(eye, target, up.normalize(), Vec3::NEG_Z, Vec3::Y);
        let world_from_camera = Affine3A::from_rotation_translation(rotation, eye);
        let mut node = transform_json(world_from_camera);
        node.insert("name".into(), json!("camera"));
        node.insert("camera".into(), json!(0));
        let camera = json!({
            "type": "perspective",
            "perspective": {
                "yfov": num(yfov_degrees.to_radians()),
                "aspectRatio": num(aspect),
                "znear": 0.001,
            },
        });
        self.camera = Some((Value::Object(node), camera));
        self
    }

    pub fn material(&mut self, name: &str, spec: &MaterialSpec) -> MaterialId {
        let mut material = Map::new();
        material.insert("name".into(), json!(name));
        let mut extensions: Vec<(&'static str, Value)> = Vec::new();
        let (base_color, metallic, roughness) = match &spec.surface {
            SurfaceSpec::Diffuse { color } => {
                // No specular layer: glTF's exact Lambertian.
                extensions.push(("KHR_materials_specular", json!({ "specularFactor": 0.0 })));
                (*color, 0.0, 1.0)
            }
            SurfaceSpec::MetallicRoughness {
                color,
                metallic,
                roughness,
            } => (*color, *metallic, *roughness),
            SurfaceSpec::Dielectric { ior } => {
                extensions.push(("KHR_materials_transmission", json!({ "transmissionFactor": 1.0 })));
                extensions.push(("KHR_materials_ior", json!({ "ior": num(*ior) })));
                (Vec3::ONE, 0.0, 0.0)
            }
            SurfaceSpec::Volume(v) => {
                extensions.push(("KHR_materials_transmission", json!({ "transmissionFactor": 1.0 })));
                // thicknessFactor > 0 marks a volume rather than a thin wall; only
                // rasterisers use its value.
                extensions.push((
                    "KHR_materials_volume",
                    json!({
                        "thicknessFactor": 1.0,
                        "attenuationDistance": num(v.attenuation_distance),
                        "attenuationColor": vec3(v.attenuation_color),
                    }),
                ));
                extensions.push((
                    "KHR_materials_volume_scatter",
                    json!({
                        "multiscatterColor": vec3(v.multiscatter_color),
                        "scatterAnisotropy": num(v.scatter_anisotropy),
                    }),
                ));
                extensions.push(("KHR_materials_ior", json!({ "ior": num(v.ior) })));
                (Vec3::ONE, 0.0, v.roughness)
            }
            SurfaceSpec::Medium(m) => {
                extensions.push(("KHR_materials_transmission", json!({ "transmissionFactor": 1.0 })));
                material.insert(
                    "extras".into(),
                    json!({
                        "sigma_t": channels(m.sigma_t),
                        "albedo": channels(m.albedo),
                        "g": m.g,
                        "eta": m.eta,
                    }),
                );
                (Vec3::ONE, 0.0, m.roughness as f32)
            }
        };
        material.insert(
            "pbrMetallicRoughness".into(),
            json!({
                "baseColorFactor": [num(base_color.x), num(base_color.y), num(base_color.z), 1.0],
                "metallicFactor": num(metallic),
                "roughnessFactor": num(roughness),
            }),
        );
        let strength = spec.emission.max_element();
        if strength > 0.0 {
            material.insert("emissiveFactor".into(), vec3(spec.emission / strength.max(1.0)));
            if strength > 1.0 {
                extensions.push((
                    "KHR_materials_emissive_strength",
                    json!({ "emissiveStrength": num(strength) }),
                ));
            }
        }
        self.add_extensions(&mut material, extensions);
        self.materials.push(Value::Object(material));
        MaterialId(self.materials.len() - 1)
    }

    /// A texture of an encoded image (PNG, JPEG or WebP, by `mime_type`)
    /// stored in the buffer, sampled with `nearest` or bilinear filtering and
    /// glTF's wrap mode codes (10497 repeat, 33071 clamp, 33648 mirror).
    pub fn texture(&mut self, encoded: &[u8], mime_type: &str, nearest: bool, wrap: u32) -> TextureId {
        let offset = self.bin.len();
        self.bin.extend_from_slice(encoded);
        // Accessors that follow stay 4-byte aligned.
        self.bin.resize(self.bin.len().next_multiple_of(4), 0);
        self.buffer_views
            .push(json!({ "buffer": 0, "byteOffset": offset, "byteLength": encoded.len() }));
        self.images
            .push(json!({ "bufferView": self.buffer_views.len() - 1, "mimeType": mime_type }));
        let filter = if nearest { 9728 } else { 9729 };
        self.samplers
            .push(json!({ "magFilter": filter, "minFilter": filter, "wrapS": wrap, "wrapT": wrap }));
        self.textures
            .push(json!({ "source": self.images.len() - 1, "sampler": self.samplers.len() - 1 }));
        TextureId(self.textures.len() - 1)
    }

    /// Gives `material` a baseColorTexture, read through TEXCOORD_0.
    pub fn base_color_texture(&mut self, material: MaterialId, texture: TextureId) -> &mut Self {
        self.materials[material.0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({ "index": texture.0 });
        self
    }

    /// One node with one mesh of one triangle primitive, placed by `world_from_object`.
    pub fn object(
        &mut self,
        name: &str,
        mesh: &TriangleMesh,
        material: MaterialId,
        world_from_object: Affine3A,
    ) -> &mut Self {
        self.object_with_texcoords(name, mesh, None, material, world_from_object)
    }

    /// [`Self::object`] with a TEXCOORD_0 per vertex of `mesh`.
    pub fn object_with_texcoords(
        &mut self,
        name: &str,
        mesh: &TriangleMesh,
        texcoords: Option<&[Vec2]>,
        material: MaterialId,
        world_from_object: Affine3A,
    ) -> &mut Self {
        debug_assert!(texcoords.is_none_or(|t| t.len() == mesh.positions.len()));
        debug_assert!(material.0 < self.materials.len(), "material from another builder");
        let (lo, hi) = mesh
            .positions
            .iter()
            .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
                (lo.min(p), hi.max(p))
            });
        let count = mesh.positions.len();
        let position = self.accessor(
            mesh.positions.iter().flat_map(|p| p.to_array()).map(f32::to_le_bytes),
            json!({ "componentType": 5126, "count": count, "type": "VEC3", "min": vec3(lo), "max": vec3(hi) }),
            ARRAY_BUFFER,
        );
        let normal = self.accessor(
            mesh.normals.iter().flat_map(|n| n.to_array()).map(f32::to_le_bytes),
            json!({ "componentType": 5126, "count": count, "type": "VEC3" }),
            ARRAY_BUFFER,
        );
        let indices = self.accessor(
            mesh.indices.iter().flatten().map(|i| i.to_le_bytes()),
            json!({ "componentType": 5125, "count": 3 * mesh.indices.len(), "type": "SCALAR" }),
            ELEMENT_ARRAY_BUFFER,
        );
        let mut attributes = json!({ "POSITION": position, "NORMAL": normal });
        if let Some(texcoords) = texcoords {
            attributes["TEXCOORD_0"] = json!(self.accessor(
                texcoords.iter().flat_map(|t| t.to_array()).map(f32::to_le_bytes),
                json!({ "componentType": 5126, "count": count, "type": "VEC2" }),
                ARRAY_BUFFER,
            ));
        }
        self.meshes.push(json!({
            "name": name,
            "primitives": [{
                "attributes": attributes,
                "indices": indices,
                "material": material.0,
                "mode": 4,
            }],
        }));
        let mut node = transform_json(world_from_object);
        node.insert("name".into(), json!(name));
        node.insert("mesh".into(), json!(self.meshes.len() - 1));
        self.nodes.push(Value::Object(node));
        self
    }

    /// The same radiance from every direction (scene extras, see the loader).
    pub fn environment_constant(&mut self, radiance: Vec3) -> &mut Self {
        self.environment = Some(json!({ "color": vec3(radiance) }));
        self
    }

    /// A KHR_lights_punctual point light of `intensity` x `color` (W/sr).
    pub fn point_light(&mut self, name: &str, position: Vec3, color: Vec3, intensity: f32) -> &mut Self {
        let light = json!({ "name": name, "type": "point", "color": vec3(color), "intensity": num(intensity) });
        self.light(name, light, Affine3A::from_translation(position))
    }

    /// A spot light shining along `direction`, cone angles in radians.
    #[allow(clippy::too_many_arguments)]
    pub fn spot_light(
        &mut self,
        name: &str,
        position: Vec3,
        direction: Vec3,
        color: Vec3,
        intensity: f32,
        inner_cone: f32,
        outer_cone: f32,
    ) -> &mut Self {
        let light = json!({
            "name": name,
            "type": "spot",
            "color": vec3(color),
            "intensity": num(intensity),
            "spot": { "innerConeAngle": num(inner_cone), "outerConeAngle": num(outer_cone) },
        });
        let rotation = Quat::from_rotation_arc(Vec3::NEG_Z, direction.normalize());
        self.light(name, light, Affine3A::from_rotation_translation(rotation, position))
    }

    /// A directional light travelling along `direction`, `intensity` x `color` in W/m^2.
    pub fn directional_light(&mut self, name: &str, direction: Vec3, color: Vec3, intensity: f32) -> &mut Self {
        let light = json!({ "name": name, "type": "directional", "color": vec3(color), "intensity": num(intensity) });
        let rotation = Quat::from_rotation_arc(Vec3::NEG_Z, direction.normalize());
        self.light(name, light, Affine3A::from_quat(rotation))
    }

    /// Writes `path` (which must end in .gltf) and its buffer next to it, as
    /// `path` with the extension .bin.
    pub fn write(&self, path: &Path) -> Result<()> {
        let bin_path = path.with_extension("bin");
        let uri = match (path.extension(), bin_path.file_name().and_then(|n| n.to_str())) {
            (Some(e), Some(uri)) if e == "gltf" => uri.to_owned(),
            _ => return Err(Error::file(path, "a scene is written as <name>.gltf with a UTF-8 name")),
        };
        let json = serde_json::to_string_pretty(&self.root(&uri)).map_err(|e| Error::file(path, e.to_string()))? + "\n";
        write_atomically(path, |gltf_tmp| {
            std::fs::write(gltf_tmp, json).map_err(|e| Error::io(gltf_tmp, e))?;
            write_atomically(&bin_path, |bin_tmp| {
                std::fs::write(bin_tmp, &self.bin).map_err(|e| Error::io(bin_tmp, e))
            })
        })
    }

    fn root(&self, uri: &str) -> Value {
        let mut nodes = self.nodes.clone();
        let mut cameras = Vec::new();
        if let Some((node, camera)) = &self.camera {
            nodes.push(node.clone());
            cameras.push(camera.clone());
        }
        let mut scene = json!({ "nodes": (0..nodes.len()).collect::<Vec<_>>() });
        if let Some(environment) = &self.environment {
            scene["extras"] = json!({ "environment": environment });
        }
        let mut root = Map::new();
        root.insert(
            "asset".into(),
            json!({ "version": "2.0", "generator": "learned-sss scene_writer" }),
        );
        let mut extensions_used = self.extensions_used.clone();
        if !self.lights.is_empty() {
            extensions_used.insert("KHR_lights_punctual");
            root.insert(
                "extensions".into(),
                json!({ "KHR_lights_punctual": { "lights": self.lights } }),
            );
        }
        if !extensions_used.is_empty() {
            root.insert("extensionsUsed".into(), json!(extensions_used));
        }
        root.insert("scene".into(), json!(0));
        root.insert("scenes".into(), json!([scene]));
        // glTF forbids empty arrays: absent means none.
        for (key, values) in [
            ("nodes", &nodes),
            ("cameras", &cameras),
            ("meshes", &self.meshes),
            ("materials", &self.materials),
            ("accessors", &self.accessors),
            ("bufferViews", &self.buffer_views),
            ("images", &self.images),
            ("samplers", &self.samplers),
            ("textures", &self.textures),
        ] {
            if !values.is_empty() {
                root.insert(key.into(), json!(values));
            }
        }
        if !self.bin.is_empty() {
            root.insert("buffers".into(), json!([{ "uri": uri, "byteLength": self.bin.len() }]));
        }
        Value::Object(root)
    }

    /// Appends 4-byte elements to the buffer as one buffer view and accessor.
    fn accessor(&mut self, elements: impl Iterator<Item = [u8; 4]>, mut accessor: Value, target: u32) -> usize {
        let offset = self.bin.len();
        self.bin.extend(elements.flatten());
        self.buffer_views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": self.bin.len() - offset,
            "target": target,
        }));
        accessor["bufferView"] = json!(self.buffer_views.len() - 1);
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn light(&mut self, name: &str, light: Value, world_from_light: Affine3A) -> &mut Self {
        self.lights.push(light);
        let mut node = transform_json(world_from_light);
        node.insert("name".into(), json!(name));
        node.insert(
            "extensions".into(),
            json!({ "KHR_lights_punctual": { "light": self.lights.len() - 1 } }),
        );
        self.nodes.push(Value::Object(node));
        self
    }

    fn add_extensions(&mut self, object: &mut Map<String, Value>, extensions: Vec<(&'static str, Value)>) {
        if extensions.is_empty() {
            return;
        }
        self.extensions_used.extend(extensions.iter().map(|(name, _)| *name));
        let extensions = extensions.into_iter().map(|(name, value)| (name.to_owned(), value));
        object.insert("extensions".into(), Value::Object(extensions.collect()));
    }
}

/// glTF bufferView targets.
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// A node's translation, rotation and scale, each left out when it is the identity.
fn transform_json(transform: Affine3A) -> Map<String, Value> {
    let (scale, rotation, translation) = transform.to_scale_rotation_translation();
    let mut node = Map::new();
    if translation != Vec3::ZERO {
        node.insert("translation".into(), vec3(translation));
    }
    if rotation != Quat::IDENTITY {
        node.insert("rotation".into(), json!(rotation.to_array().map(num)));
    }
    if scale != Vec3::ONE {
        node.insert("scale".into(), vec3(scale));
    }
    node
}

/// An f32 as the shortest decimal that reads back as the same f32 (0.1, not
/// 0.10000000149011612).
fn num(x: f32) -> Value {
    json!(x.to_string().parse::<f64>().unwrap_or(f64::NAN))
}

fn vec3(v: Vec3) -> Value {
    json!(v.to_array().map(num))
}

/// One number when all channels agree, else three.
fn channels(rgb: [f64; 3]) -> Value {
    if rgb.iter().all(|&c| c == rgb[0]) {
        json!(rgb[0])
    } else {
        json!(rgb)
    }
}

//! The scene the renderer draws: world-space objects with one material each,
//! a camera, and the emitters. Built by [`super::gltf_scene::load`] from a glTF
//! file; nothing here knows about glTF.

use std::path::PathBuf;

use glam::{Affine3A, Vec2, Vec3, Vec4};

use super::metallic_roughness::MetallicRoughness;
use super::texture::{Image, TextureRef};
use crate::geometry::TriangleMesh;

/// Everything a render needs.
pub struct Scene {
    /// The file the scene came from (named in every message about it).
    pub source: PathBuf,
    pub camera: Camera,
    /// One object per glTF primitive instance, in world space.
    pub objects: Vec<Object>,
    pub materials: Vec<Material>,
    pub environment: Option<Environment>,
    pub punctual_lights: Vec<PunctualLight>,
    /// The decoded images that materials' textures read.
    pub images: Vec<Image>,
}

/// A pinhole perspective camera looking down its -z axis (glTF convention).
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    /// Rigid transform (no scale) from camera to world space.
    pub world_from_camera: Affine3A,
    /// Vertical field of view, radians.
    pub yfov: f32,
    /// Width over height, when the file gives one (the default resolution follows it).
    pub aspect_ratio: Option<f32>,
}

/// A triangle mesh in world space and the material it is made of.
pub struct Object {
    /// glTF node and mesh names, for messages.
    pub name: String,
    pub mesh: TriangleMesh,
    /// Index into [`Scene::materials`].
    pub material: usize,
    /// Per vertex of `mesh`: the texture coordinate sets TEXCOORD_0.. that
    /// the material's textures read, and COLOR_0 where the file has it.
    pub attributes: VertexAttributes,
}

/// Vertex attributes beyond position and normal, parallel to the mesh's positions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VertexAttributes {
    pub texcoords: Vec<Vec<Vec2>>,
    /// Linear RGBA.
    pub colors: Option<Vec<Vec4>>,
    /// Where the material has a normal texture: per corner of each face
    /// (face * 3 + k), the tangent and the bitangent's sign (w).
    pub tangents: Option<Vec<Vec4>>,
}

impl VertexAttributes {
    /// Barycentric interpolation over `face` of `mesh`.
    fn interpolate<T>(values: &[T], mesh: &TriangleMesh, face: u32, [b1, b2]: [f32; 2]) -> T
    where
        T: Copy + std::ops::Mul<f32, Output = T> + std::ops::Add<Output = T>,
    {
        let [i0, i1, i2] = mesh.indices[face as usize].map(|i| values[i as usize]);
        i0 * (1.0 - b1 - b2) + i1 * b1 + i2 * b2
    }
}

/// A surface's response to light; `emission` makes it an area light as well.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Emitted radiance (linear RGB), glTF emissiveFactor times emissive strength.
    pub emission: Vec3,
    pub surface: Surface,
    pub textures: MaterialTextures,
}

/// The textures a material reads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MaterialTextures {
    /// baseColorTexture (sRGB, alpha ignored): it scales a Lambertian's
    /// albedo, the metallic-roughness base colour, or an SSS medium's
    /// multiple-scattering colour at each entry.
    pub base_color: Option<TextureRef>,
    /// metallicRoughnessTexture (linear): blue scales metallicFactor, green
    /// roughnessFactor.
    pub metallic_roughness: Option<TextureRef>,
    /// normalTexture (linear), a tangent-space normal per texel, and its
    /// scale of the normal's x and y.
    pub normal: Option<(TextureRef, f32)>,
    /// emissiveTexture (sRGB): it scales the emission.
    pub emissive: Option<TextureRef>,
}

impl MaterialTextures {
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &TextureRef)> {
        [
            ("baseColorTexture", self.base_color.as_ref()),
            ("metallicRoughnessTexture", self.metallic_roughness.as_ref()),
            ("normalTexture", self.normal.as_ref().map(|(t, _)| t)),
            ("emissiveTexture", self.emissive.as_ref()),
        ]
        .into_iter()
        .filter_map(|(name, t)| t.map(|t| (name, t)))
    }
}

impl Scene {
    /// What multiplies the base colour of `object`'s material at a point of
    /// `face`: its baseColorTexture times the vertex colours (glTF's COLOR_0);
    /// one where it has neither.
    pub fn base_color_tint(&self, object: usize, face: u32, barycentric: [f32; 2]) -> Vec3 {
        let o = &self.objects[object];
        let mut tint = Vec3::ONE;
        if let Some(texture) = &self.materials[o.material].textures.base_color {
            tint *= self.lookup(object, texture, face, barycentric).truncate();
        }
        if let Some(colors) = &o.attributes.colors {
            tint *= VertexAttributes::interpolate(colors, &o.mesh, face, barycentric).truncate();
        }
        tint
    }

    /// The shading normal at a point of `face` of `object`, its interpolated
    /// vertex normal `shading` bent by the material's normal texture (glTF's
    /// tangent-space convention: +x along the tangent, +y along w n x t).
    /// Unchanged where the material has none or the face no tangent frame.
    pub fn bent_normal(&self, object: usize, face: u32, barycentric: [f32; 2], shading: Vec3) -> Vec3 {
        let o = &self.objects[object];
        let (Some((texture, scale)), Some(tangents)) =
            (&self.materials[o.material].textures.normal, &o.attributes.tangents)
        else {
            return shading;
        };
        let [b1, b2] = barycentric;
        let corners = &tangents[3 * face as usize..3 * face as usize + 3];
        let tangent = corners[0] * (1.0 - b1 - b2) + corners[1] * b1 + corners[2] * b2;
        // Gram-Schmidt against the normal; a degenerate frame leaves it alone.
        let Some(t) = (tangent.truncate() - shading * shading.dot(tangent.truncate())).try_normalize() else {
            return shading;
        };
        let b = shading.cross(t) * if corners[0].w < 0.0 { -1.0 } else { 1.0 };
        let texel = self.lookup(object, texture, face, barycentric).truncate() * 2.0 - Vec3::ONE;
        let local = Vec3::new(texel.x * scale, texel.y * scale, texel.z);
        (t * local.x + b * local.y + shading * local.z)
            .try_normalize()
            .unwrap_or(shading)
    }

    /// The radiance `object` emits at a point of `face`: its material's
    /// emission times its emissive texture there.
    pub fn emission(&self, object: usize, face: u32, barycentric: [f32; 2]) -> Vec3 {
        let material = &self.materials[self.objects[object].material];
        match &material.textures.emissive {
            Some(texture) => material.emission * self.lookup(object, texture, face, barycentric).truncate(),
            None => material.emission,
        }
    }

    /// `texture` of `object`'s material at a point of `face`.
    pub fn lookup(&self, object: usize, texture: &TextureRef, face: u32, barycentric: [f32; 2]) -> Vec4 {
        let o = &self.objects[object];
        let set = &o.attributes.texcoords[texture.texcoord];
        texture.lookup(
            &self.images,
            VertexAttributes::interpolate(set, &o.mesh, face, barycentric),
        )
    }
}

/// How light interacts with the surface.
#[derive(Clone, Debug, PartialEq)]
pub enum Surface {
    /// Lambertian reflection with this albedo (glTF baseColorFactor).
    Diffuse { albedo: Vec3 },
    /// glTF's metallic-roughness BRDF, when it is not a plain Lambertian.
    Glossy(Box<MetallicRoughness>),
    /// A dielectric interface of relative index `eta` (glass):
    /// KHR_materials_transmission, smooth or GGX-rough by glTF's perceptual
    /// `roughness`. Inside, light is absorbed but not scattered, `absorption`
    /// per unit length and channel (Beer-Lambert; from KHR_materials_volume,
    /// zero without one).
    Dielectric { eta: f32, absorption: Vec3, roughness: f32 },
    /// A homogeneous scattering medium bounded by a dielectric interface
    /// (KHR_materials_volume + KHR_materials_volume_scatter, or `extras`).
    Subsurface(SubsurfaceMedium),
}

/// The interior of an SSS object, per RGB channel, in inverse scene units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubsurfaceMedium {
    pub sigma_t: [f64; 3],
    pub albedo: [f64; 3],
    /// Henyey-Greenstein mean cosine (one value for all channels).
    pub g: f64,
    /// Relative index of refraction, inside over outside.
    pub eta: f64,
    /// glTF perceptual roughness of the boundary: 0 is smooth, else GGX.
    pub roughness: f64,
}

impl SubsurfaceMedium {
    /// All channels equal: one sample serves all three and no split is needed.
    pub fn is_monochrome(&self) -> bool {
        self.sigma_t.iter().all(|&s| s == self.sigma_t[0]) && self.albedo.iter().all(|&a| a == self.albedo[0])
    }
}

/// Light arriving from infinitely far away along rays that leave the scene.
#[derive(Clone, Debug)]
pub enum Environment {
    /// The same radiance from every direction.
    Constant(Vec3),
    /// An equirectangular (latitude-longitude) radiance map, rows from +y (up,
    /// glTF) down, scaled by `strength`. Direction (x, y, z) maps to
    /// u = 0.5 + atan2(x, -z) / 2 pi, v = acos(y) / pi.
    Map {
        width: usize,
        height: usize,
        /// Row-major linear RGB texels.
        texels: Vec<Vec3>,
        strength: f32,
    },
}

impl Environment {
    /// Radiance arriving from unit direction `d` (nearest texel of a map).
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        match self {
            Environment::Constant(c) => *c,
            Environment::Map {
                width,
                height,
                texels,
                strength,
            } => {
                let p = super::sampling::direction_to_equirect(d);
                let x = ((p.x * *width as f32) as usize).min(width - 1);
                let y = ((p.y * *height as f32) as usize).min(height - 1);
                texels[y * width + x] * *strength
            }
        }
    }
}

/// KHR_lights_punctual, in radiometric units: glTF's candela and lux are taken
/// as W/sr and W/m^2 (the renderer has no photometric scale).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PunctualLight {
    /// Radiant intensity (W/sr per channel) from a point.
    Point { position: Vec3, intensity: Vec3 },
    /// A point light restricted to a cone about unit `direction` (where it
    /// shines), with glTF's smooth falloff between the cone angles (radians).
    Spot {
        position: Vec3,
        direction: Vec3,
        intensity: Vec3,
        inner_cone: f32,
        outer_cone: f32,
    },
    /// Irradiance (W/m^2 per channel) on a surface facing the light, arriving
    /// along unit `direction` (the direction the light travels).
    Directional { direction: Vec3, irradiance: Vec3 },
}

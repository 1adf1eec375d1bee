//! The scene the renderer draws: world-space objects with one material each,
//! a camera, and the emitters. Built by [`super::gltf_scene::load`] from a glTF
//! file; nothing here knows about glTF.

use std::path::PathBuf;

use glam::{Affine3A, Vec3};

use super::metallic_roughness::MetallicRoughness;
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
}

/// A surface's response to light; `emission` makes it an area light as well.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Emitted radiance (linear RGB), glTF emissiveFactor times emissive strength.
    pub emission: Vec3,
    pub surface: Surface,
}

/// How light interacts with the surface.
#[derive(Clone, Debug, PartialEq)]
pub enum Surface {
    /// Lambertian reflection with this albedo (glTF baseColorFactor).
    Diffuse { albedo: Vec3 },
    /// glTF's metallic-roughness BRDF, when it is not a plain Lambertian.
    Glossy(Box<MetallicRoughness>),
    /// A smooth dielectric interface of relative index `eta` (glass):
    /// KHR_materials_transmission. Inside, light is absorbed but not
    /// scattered, `absorption` per unit length and channel (Beer-Lambert;
    /// from KHR_materials_volume, zero without one).
    Dielectric { eta: f32, absorption: Vec3 },
    /// A homogeneous scattering medium bounded by a smooth dielectric interface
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

//! Random shape instances for the training set: procedural families (and
//! optional user meshes) under random rotation and anisotropic stretch.
//!
//! The families cover what the descriptor has to recognise: curvature of both
//! signs (spheres, tori with their handle), flat faces and corners (boxes with
//! small rounding, wedges), thin regions (wedge tips, slabs, unions of spheres
//! with narrow necks) and everything in between (superquadrics).

use glam::{Affine3A, Mat3, Quat, Vec3};
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::error::Result;
use crate::geometry::procedural::{blobby_random, Shape};
use crate::geometry::TriangleMesh;

/// Tessellation of procedural instances (the walk runs in the fitted polynomial,
/// so the mesh only feeds the point cloud: moderate resolution suffices).
pub const RESOLUTION: u32 = 24;

/// A shape instance: its mesh (normalised to a unit bounding sphere before the
/// transform) and a spec that regenerates it.
pub struct Instance {
    pub mesh: TriangleMesh,
    /// The shape spec (procedural) or the mesh file name.
    pub source: String,
    pub world_from_object: Affine3A,
}

/// Index of each procedural family in the `family` column of the configs.
pub const FAMILIES: [&str; 7] = [
    "sphere",
    "rounded-box",
    "cylinder",
    "torus",
    "wedge",
    "superquadric",
    "blobby",
];

/// A random procedural shape of family `family` (index into [`FAMILIES`]).
pub fn procedural(family: usize, rng: &mut Pcg64Mcg) -> Shape {
    let u = |rng: &mut Pcg64Mcg, lo: f32, hi: f32| rng.random_range(lo..hi);
    match family {
        0 => Shape::Sphere { radius: 1.0 },
        1 => {
            let half_extents = Vec3::new(1.0, u(rng, 0.2, 1.0), u(rng, 0.1, 1.0));
            let radius = half_extents.min_element() * u(rng, 0.02, 0.9);
            Shape::RoundedBox { half_extents, radius }
        }
        2 => Shape::Cylinder {
            radius: u(rng, 0.1, 1.0),
            half_height: u(rng, 0.2, 1.0),
        },
        3 => {
            let major = 1.0;
            Shape::Torus {
                major,
                minor: major * u(rng, 0.1, 0.7),
            }
        }
        4 => Shape::Wedge {
            length: 2.0,
            base: u(rng, 0.3, 1.0),
            tip: u(rng, 0.02, 0.3),
        },
        5 => Shape::Superquadric {
            exponents: (u(rng, 0.2, 1.6), u(rng, 0.2, 1.6)),
            half_extents: Vec3::new(1.0, u(rng, 0.3, 1.0), u(rng, 0.3, 1.0)),
        },
        _ => blobby_random(rng.random(), rng.random_range(2..7)),
    }
}

/// A random rotation times a random anisotropic stretch (each axis in [0.5, 2]),
/// applied after scaling `mesh` to a unit bounding sphere.
pub fn random_transform(mesh: &TriangleMesh, rng: &mut Pcg64Mcg) -> Affine3A {
    let (centre, radius) = bounding_sphere(mesh);
    let radius = radius.max(f32::MIN_POSITIVE);
    let normalise = Affine3A::from_scale(Vec3::splat(1.0 / radius)) * Affine3A::from_translation(-centre);
    let q = Quat::from_xyzw(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let stretch = Vec3::new(
        2f32.powf(rng.random_range(-1.0..1.0)),
        2f32.powf(rng.random_range(-1.0..1.0)),
        2f32.powf(rng.random_range(-1.0..1.0)),
    );
    Affine3A::from_mat3(Mat3::from_quat(q) * Mat3::from_diagonal(stretch)) * normalise
}

/// A procedural instance of a random family.
pub fn procedural_instance(rng: &mut Pcg64Mcg) -> Result<(usize, Instance)> {
    let family = rng.random_range(0..FAMILIES.len());
    let shape = procedural(family, rng);
    let mesh = shape.mesh(RESOLUTION)?;
    let world_from_object = random_transform(&mesh, rng);
    Ok((
        family,
        Instance {
            mesh: mesh.transformed(world_from_object),
            source: shape.to_string(),
            world_from_object,
        },
    ))
}

/// An instance of a user mesh.
pub fn mesh_instance(mesh: &TriangleMesh, rng: &mut Pcg64Mcg) -> Instance {
    let world_from_object = random_transform(mesh, rng);
    Instance {
        mesh: mesh.transformed(world_from_object),
        source: mesh.name.clone(),
        world_from_object,
    }
}

/// The bounding sphere about the bounds' centre: (centre, radius).
pub fn bounding_sphere(mesh: &TriangleMesh) -> (Vec3, f32) {
    let (lo, hi) = mesh.bounds();
    let centre = (lo + hi) * 0.5;
    let radius = mesh
        .positions
        .iter()
        .map(|p| (*p - centre).length())
        .fold(0.0f32, f32::max);
    (centre, radius)
}

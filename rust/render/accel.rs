//! The scene's ray-intersection structure: all objects in one BVH, with the
//! hit mapped back to its object and that object's own face index.

use glam::Vec3;

use super::scene::Scene;
use crate::geometry::{Bvh, TriangleMesh};

/// A ray's closest surface.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    pub t: f32,
    pub point: Vec3,
    pub object: usize,
    /// Face index within the object's mesh.
    pub face: u32,
    pub barycentric: [f32; 2],
    /// Unit geometric normal, oriented by the winding (outward on closed meshes).
    pub normal: Vec3,
    /// Unit interpolated vertex normal.
    pub shading_normal: Vec3,
}

/// One BVH over the triangles of every object.
pub struct SceneGeometry {
    mesh: TriangleMesh,
    bvh: Bvh,
    /// First face of each object in `mesh`, plus the total at the end.
    face_offsets: Vec<u32>,
    /// Distance a spawned ray's origin is pushed off the surface: well above the
    /// f32 error of intersection points (~6e-8 of the largest coordinate), and
    /// relative only, so that it stays as small against a tiny scene as a large one.
    pub epsilon: f32,
}

impl SceneGeometry {
    pub fn new(scene: &Scene) -> Self {
        let mut mesh = TriangleMesh {
            name: scene.source.display().to_string(),
            positions: Vec::new(),
            normals: Vec::new(),
            indices: Vec::new(),
            dropped_degenerate: 0,
        };
        let mut face_offsets = vec![0];
        for object in &scene.objects {
            let base = mesh.positions.len() as u32;
            mesh.positions.extend(&object.mesh.positions);
            mesh.normals.extend(&object.mesh.normals);
            mesh.indices
                .extend(object.mesh.indices.iter().map(|t| t.map(|i| i + base)));
            face_offsets.push(mesh.indices.len() as u32);
        }
        let bvh = Bvh::new(&mesh);
        let (lo, hi) = bvh.bounds();
        let epsilon = 1e-5 * lo.abs().max(hi.abs()).max_element();
        SceneGeometry {
            mesh,
            bvh,
            face_offsets,
            epsilon,
        }
    }

    /// Bounding sphere (centre, radius) of the scene.
    pub fn bounding_sphere(&self) -> (Vec3, f32) {
        let (lo, hi) = self.bvh.bounds();
        (0.5 * (lo + hi), 0.5 * (hi - lo).length())
    }

    pub fn intersect(&self, origin: Vec3, direction: Vec3, t_max: f32) -> Option<SurfaceHit> {
        let hit = self.bvh.closest_hit(origin, direction, 0.0, t_max)?;
        let object = self.face_offsets.partition_point(|&f| f <= hit.face) - 1;
        let [b1, b2] = hit.barycentric;
        let [i0, i1, i2] = self.mesh.indices[hit.face as usize].map(|i| i as usize);
        let n = &self.mesh.normals;
        let normal = self.mesh.face_normal(hit.face as usize);
        let shading_normal = ((1.0 - b1 - b2) * n[i0] + b1 * n[i1] + b2 * n[i2])
            .try_normalize()
            .unwrap_or(normal);
        Some(SurfaceHit {
            t: hit.t,
            point: hit.point,
            object,
            face: hit.face - self.face_offsets[object],
            barycentric: hit.barycentric,
            normal,
            shading_normal,
        })
    }

    /// Whether the open segment from `a` to `b` is blocked (both ends already
    /// pushed off their surfaces by the caller).
    pub fn occluded(&self, a: Vec3, b: Vec3) -> bool {
        self.bvh.segment_occluded(a, b, 0.0)
    }

    /// Whether anything lies along the ray from `origin` (an infinitely far light).
    pub fn occluded_ray(&self, origin: Vec3, direction: Vec3) -> bool {
        self.bvh.any_hit(origin, direction, 0.0, f32::INFINITY)
    }

    /// `point` pushed off the surface with unit normal `normal` to the side `toward` faces.
    pub fn offset(&self, point: Vec3, normal: Vec3, toward: Vec3) -> Vec3 {
        let n = if normal.dot(toward) >= 0.0 { normal } else { -normal };
        point + n * self.epsilon
    }

    /// The first face index of object `object` in the merged mesh.
    pub fn face_offset(&self, object: usize) -> u32 {
        self.face_offsets[object]
    }
}

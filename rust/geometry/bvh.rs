//! Ray queries against a triangle mesh through an obvhs binary BVH.
//!
//! obvhs's compressed wide BVH (CWBVH) is faster but, in 0.4.0, loses hits that
//! a random walk cannot afford: with a -0.0 direction component it misses
//! everything, and a ray starting 2e-5 below a flat face of a box never reaches
//! the leaf holding that face (both kept as tests below). Its binary BVH
//! traverses both correctly.

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::{
    bvh2::{builder::build_bvh2, Bvh2},
    ray::{Ray, RayHit},
    triangle::Triangle,
    BvhBuildParams,
};

use super::mesh::TriangleMesh;

/// The closest intersection along a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray direction.
    pub t: f32,
    pub face: u32,
    pub point: Vec3,
    /// Barycentric weights of vertices 1 and 2 of `face`.
    pub barycentric: [f32; 2],
}

/// A BVH over one mesh's triangles. Queries take an origin, a unit direction and a
/// maximum distance; `t_min` guards against re-hitting the surface a ray starts on.
pub struct Bvh {
    bvh: Bvh2,
    /// Bounds of the mesh (min, max), kept for O(1) scale queries.
    bounds: (Vec3, Vec3),
    /// Triangles in BVH order, so a leaf's primitives are contiguous in memory.
    triangles: Vec<Triangle>,
}

impl Bvh {
    pub fn new(mesh: &TriangleMesh) -> Self {
        let source: Vec<Triangle> = (0..mesh.indices.len())
            .map(|f| {
                let [v0, v1, v2] = mesh.triangle(f).map(Vec3A::from);
                Triangle { v0, v1, v2 }
            })
            .collect();
        let bvh = build_bvh2(&source, BvhBuildParams::medium_build(), &mut Duration::default());
        let triangles = bvh.primitive_indices.iter().map(|&i| source[i as usize]).collect();
        Bvh {
            bvh,
            bounds: mesh.bounds(),
            triangles,
        }
    }

    /// Bounds (min, max) of the mesh the BVH was built over.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.bounds
    }

    /// Closest hit with t in [t_min, t_max].
    pub fn closest_hit(&self, origin: Vec3, direction: Vec3, t_min: f32, t_max: f32) -> Option<Hit> {
        let ray = Ray::new(origin.into(), direction.into(), t_min, t_max);
        let shear = ShearedRay::new(origin, direction);
        let mut hit = RayHit::none();
        let mut barycentric = [0.0; 2];
        let found = self
            .bvh
            .ray_traverse(ray, &mut hit, |r, id| match shear.intersect(&self.triangles[id]) {
                Some((t, b)) if t >= r.tmin && t <= r.tmax => {
                    barycentric = b;
                    t
                }
                _ => f32::INFINITY,
            });
        // `barycentric` holds the last accepted candidate, which is the closest:
        // traversal shrinks tmax to each accepted t, so later ones are nearer.
        found.then(|| Hit {
            t: hit.t,
            face: self.bvh.primitive_indices[hit.primitive_id as usize],
            point: origin + direction * hit.t,
            barycentric,
        })
    }

    /// Whether anything lies on the ray within [t_min, t_max].
    pub fn any_hit(&self, origin: Vec3, direction: Vec3, t_min: f32, t_max: f32) -> bool {
        let ray = Ray::new(origin.into(), direction.into(), t_min, t_max);
        let shear = ShearedRay::new(origin, direction);
        !self
            .bvh
            .ray_traverse_miss(ray, |r, id| match shear.intersect(&self.triangles[id]) {
                Some((t, _)) if t >= r.tmin && t <= r.tmax => t,
                _ => f32::INFINITY,
            })
    }

    /// Closest hit on the segment a -> b (excluding `t_min` at both ends).
    pub fn segment_closest_hit(&self, a: Vec3, b: Vec3, t_min: f32) -> Option<Hit> {
        let (direction, length) = unit_and_length(b - a)?;
        self.closest_hit(a, direction, t_min, length - t_min)
    }

    /// Whether the segment a -> b is blocked (excluding `t_min` at both ends).
    pub fn segment_occluded(&self, a: Vec3, b: Vec3, t_min: f32) -> bool {
        unit_and_length(b - a).is_some_and(|(d, length)| self.any_hit(a, d, t_min, length - t_min))
    }
}

fn unit_and_length(v: Vec3) -> Option<(Vec3, f32)> {
    let length = v.length();
    (length > 0.0 && length.is_finite()).then(|| (v / length, length))
}

/// A ray prepared for the watertight ray/triangle test of Woop, Benthin and Wald
/// (JCGT 2013): vertices are translated to the origin and sheared so the ray is
/// the +z axis; the edge functions are then evaluated exactly enough that a ray
/// through a shared edge or vertex hits at least one of its triangles. Möller-
/// Trumbore (obvhs's own test) misses such rays, and a random walk leaks there.
struct ShearedRay {
    origin: Vec3A,
    axes: [usize; 3],
    shear: Vec3A,
}

impl ShearedRay {
    fn new(origin: Vec3, direction: Vec3) -> Self {
        let kz = direction.abs().max_position();
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        if direction[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let dz = direction[kz];
        ShearedRay {
            origin: origin.into(),
            axes: [kx, ky, kz],
            shear: Vec3A::new(direction[kx] / dz, direction[ky] / dz, 1.0 / dz),
        }
    }

    /// (t, barycentric weights of v1 and v2), or None on a miss or edge-on triangle.
    #[inline]
    fn intersect(&self, tri: &Triangle) -> Option<(f32, [f32; 2])> {
        let [kx, ky, kz] = self.axes;
        let s = self.shear;
        let (a, b, c) = (tri.v0 - self.origin, tri.v1 - self.origin, tri.v2 - self.origin);
        let (ax, ay) = (a[kx] - s.x * a[kz], a[ky] - s.y * a[kz]);
        let (bx, by) = (b[kx] - s.x * b[kz], b[ky] - s.y * b[kz]);
        let (cx, cy) = (c[kx] - s.x * c[kz], c[ky] - s.y * c[kz]);
        let (mut u, mut v, mut w) = (cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax);
        if u == 0.0 || v == 0.0 || w == 0.0 {
            // Exactly on an edge in f32: decide in f64.
            let d = |p: f32, q: f32, r: f32, t: f32| (f64::from(p) * f64::from(q) - f64::from(r) * f64::from(t)) as f32;
            (u, v, w) = (d(cx, by, cy, bx), d(ax, cy, ay, cx), d(bx, ay, by, ax));
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let t = (u * s.z * a[kz] + v * s.z * b[kz] + w * s.z * c[kz]) / det;
        Some((t, [v / det, w / det]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> TriangleMesh {
        let p: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32) * 2.0 - 1.0)
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let i = quads.iter().flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]]).collect();
        TriangleMesh::new("cube", p, i, None).unwrap()
    }

    #[test]
    fn closest_and_any_hit_on_a_cube() {
        let mesh = cube();
        assert!(mesh.topology().is_closed());
        let bvh = Bvh::new(&mesh);
        let hit = bvh
            .closest_hit(Vec3::new(0.2, 0.3, 5.0), -Vec3::Z, 0.0, f32::INFINITY)
            .unwrap();
        assert!((hit.t - 4.0).abs() < 1e-5);
        assert!((hit.point - Vec3::new(0.2, 0.3, 1.0)).length() < 1e-5);
        assert!(mesh.face_normal(hit.face as usize).dot(Vec3::Z) > 0.99);
        // From inside, every direction hits at the distance to the wall.
        let inside = bvh
            .closest_hit(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0).normalize(), 1e-4, 100.0)
            .unwrap();
        assert!((inside.t - 2f32.sqrt()).abs() < 1e-5);
        // Max distance and t_min are honoured.
        assert!(bvh.closest_hit(Vec3::new(0.0, 0.0, 5.0), -Vec3::Z, 0.0, 3.9).is_none());
        assert!(bvh.any_hit(Vec3::new(0.0, 0.0, 5.0), -Vec3::Z, 0.0, 4.1));
        assert!(!bvh.any_hit(Vec3::new(0.0, 0.0, 5.0), Vec3::Z, 0.0, f32::INFINITY));
        assert!(bvh.segment_occluded(Vec3::ZERO, Vec3::new(0.0, 3.0, 0.0), 1e-4));
        assert!(!bvh.segment_occluded(Vec3::ZERO, Vec3::new(0.0, 0.5, 0.0), 1e-4));
        let s = bvh
            .segment_closest_hit(Vec3::new(0.0, -3.0, 0.0), Vec3::new(0.0, 3.0, 0.0), 1e-4)
            .unwrap();
        assert!((s.point.y + 1.0).abs() < 1e-5);
    }

    /// Against brute force over all triangles for random rays from inside.
    #[test]
    fn matches_brute_force() {
        let mesh = cube();
        let bvh = Bvh::new(&mesh);
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) as f32 * 2.0 - 1.0
        };
        for _ in 0..1000 {
            let o = Vec3::new(next(), next(), next()) * 0.9;
            let d = Vec3::new(next(), next(), next()).normalize();
            let ray = Ray::new_inf(o.into(), d.into());
            let brute = (0..mesh.indices.len())
                .map(|f| {
                    let [v0, v1, v2] = mesh.triangle(f).map(Vec3A::from);
                    Triangle { v0, v1, v2 }.intersect(&ray)
                })
                .fold(f32::INFINITY, f32::min);
            assert!(brute.is_finite(), "Möller-Trumbore reference missed from inside");
            let hit = bvh.closest_hit(o, d, 0.0, f32::INFINITY).unwrap();
            assert!((hit.t - brute).abs() < 1e-5);
            let [b1, b2] = hit.barycentric;
            assert!(b1 >= -1e-4 && b2 >= -1e-4 && b1 + b2 <= 1.0 + 1e-4);
            assert!((hit.point - mesh_point(&mesh, hit.face, hit.barycentric)).length() < 1e-5);
        }
    }

    fn mesh_point(mesh: &TriangleMesh, face: u32, [b1, b2]: [f32; 2]) -> Vec3 {
        let [a, b, c] = mesh.triangle(face as usize);
        a * (1.0 - b1 - b2) + b * b1 + c * b2
    }

    /// Rays aimed exactly at shared edges and vertices of the cube (from the
    /// centre: along diagonals) always hit: no leaks through the seams.
    #[test]
    fn edges_and_vertices_are_watertight() {
        let bvh = Bvh::new(&cube());
        for x in [-1.0f32, -0.0, 0.0, 1.0] {
            for y in [-1.0f32, -0.0, 0.0, 1.0] {
                for z in [-1.0f32, -0.0, 0.0, 1.0] {
                    let d = Vec3::new(x, y, z);
                    if d == Vec3::ZERO {
                        continue;
                    }
                    let hit = bvh.closest_hit(Vec3::ZERO, d.normalize(), 0.0, 10.0);
                    let hit = hit.unwrap_or_else(|| panic!("leak along {d}"));
                    assert!((hit.t - d.length()).abs() < 1e-5);
                }
            }
        }
    }

    /// Two million rays from inside a wide, flat box all find its boundary, and
    /// so does the ray that the wide BVH lost: 1.7e-5 below the top face, going up.
    #[test]
    fn no_ray_escapes_a_flat_box() {
        let mesh = crate::geometry::procedural::Shape::Slab {
            thickness: 1.0,
            half_width: 50.0,
        }
        .mesh(8)
        .unwrap();
        let bvh = Bvh::new(&mesh);
        let mut state = 1u64;
        let mut next = |lo: f32, hi: f32| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((state >> 40) as f32 / (1u64 << 24) as f32)
        };
        for _ in 0..2_000_000 {
            let o = Vec3::new(next(-3.0, 3.0), next(-3.0, 3.0), next(-0.999, -0.001));
            let d = Vec3::new(next(-1.0, 1.0), next(-1.0, 1.0), next(-1.0, 1.0));
            let Some(d) = d.try_normalize() else { continue };
            assert!(bvh.closest_hit(o, d, 0.0, 1000.0).is_some(), "escaped: {o} {d}");
        }
        let o = Vec3::new(1.676_356, -0.604_208, -1.733_314e-5);
        let d = Vec3::new(-0.134_103_25, 0.831_929_8, 0.538_432_1);
        let hit = bvh.closest_hit(o, d, 0.0, 0.03).expect("hit just above the origin");
        assert!((hit.t - 3.2e-5).abs() < 1e-6);
    }
}

//! A lower bound on the distance from any point to a mesh's surface.
//!
//! Deep inside a dense medium most free flights end far from the boundary,
//! yet each asks the BVH whether it crosses it. A flight shorter than the
//! clearance at its start cannot, so the walk skips the query there, and the
//! path, its random numbers and its result stay exactly what they were.
//!
//! The bound comes from a grid of cells of side h. Every triangle is sampled
//! so that each of its points lies within `spacing` (h / 2) of a sample, and
//! the cells holding samples are marked. A distance transform over the 26
//! neighbours gives each cell its Chebyshev distance k, in cells, to the
//! nearest marked one. A point in a cell at distance k is then at least
//! (k - 1) h - spacing from the surface: along the axis where the cells are k
//! apart, k - 1 whole cells lie between it and any sample.

use glam::DVec3;

use super::mesh::TriangleMesh;

/// Cells along the longest side of the mesh's bounding box: on the default
/// scene's volpath render, 64 saved 5% of the time, 128 27% and 160 32%, while
/// the transform's cost grows with the cube (0.1 s per object at 128).
pub const RESOLUTION: usize = 128;

/// Distances (in cells) at and past this are stored as this.
const FAR: u8 = u8::MAX;

pub struct Clearance {
    /// The corner of cell (0, 0, 0).
    origin: DVec3,
    /// Side of a cell.
    h: f64,
    dims: [usize; 3],
    /// Chebyshev distance of each cell to the nearest cell holding a surface sample.
    cells: Vec<u8>,
}

impl Clearance {
    pub fn new(mesh: &TriangleMesh) -> Self {
        let (lo, hi) = mesh.bounds();
        let (lo, hi) = (lo.as_dvec3(), hi.as_dvec3());
        let h = (hi - lo).max_element() / RESOLUTION as f64;
        if !(h.is_finite() && h > 0.0) {
            return Clearance {
                origin: lo,
                h: 0.0,
                dims: [0; 3],
                cells: Vec::new(),
            };
        }
        // One empty cell of margin on every side.
        let origin = lo - DVec3::splat(h);
        let dims = ((hi - origin) / h).to_array().map(|x| x.floor() as usize + 2);
        let mut grid = Clearance {
            origin,
            h,
            dims,
            cells: vec![FAR; dims[0] * dims[1] * dims[2]],
        };
        let spacing = 0.5 * h;
        for f in 0..mesh.indices.len() {
            let [a, b, c] = mesh.triangle(f).map(|v| v.as_dvec3());
            let longest = (b - a).length().max((c - b).length()).max((a - c).length());
            // n steps per edge: each sub-triangle's edges are at most longest / n.
            let n = (longest / spacing).ceil().max(1.0) as usize;
            for i in 0..=n {
                for j in 0..=n - i {
                    let p = a + (b - a) * (i as f64 / n as f64) + (c - a) * (j as f64 / n as f64);
                    if let Some(index) = grid.index(p) {
                        grid.cells[index] = 0;
                    }
                }
            }
        }
        grid.spread();
        grid
    }

    /// The Chebyshev distance transform of the marked (0) cells: two raster
    /// passes over the 3 x 3 x 3 neighbourhood, each cell taking one more than
    /// its smallest neighbour already visited (exact for unit weights). The
    /// grid's outer layer is set to 0 first, which only lowers bounds by the
    /// margin there and keeps every neighbour read inside the grid.
    fn spread(&mut self) {
        let [nx, ny, nz] = self.dims;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    if x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1 {
                        self.cells[x + nx * (y + ny * z)] = 0;
                    }
                }
            }
        }
        // Flat offsets of the 13 neighbours that precede a cell in raster order.
        let mut before = Vec::with_capacity(13);
        for dz in -1..=0isize {
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    if (dz, dy, dx) < (0, 0, 0) {
                        before.push(dx + nx as isize * (dy + ny as isize * dz));
                    }
                }
            }
        }
        let interior = |z: usize, y: usize| (1..nx - 1).map(move |x| x + nx * (y + ny * z));
        let cells = &mut self.cells;
        let mut relax = |i: usize, sign: isize| {
            let mut d = cells[i];
            for &o in &before {
                d = d.min(cells[(i as isize + sign * o) as usize].saturating_add(1));
            }
            cells[i] = d;
        };
        for z in 1..nz - 1 {
            for y in 1..ny - 1 {
                interior(z, y).for_each(|i| relax(i, 1));
            }
        }
        for z in (1..nz - 1).rev() {
            for y in (1..ny - 1).rev() {
                interior(z, y).rev().for_each(|i| relax(i, -1));
            }
        }
    }

    fn index(&self, p: DVec3) -> Option<usize> {
        let c = (p - self.origin) / self.h;
        let [nx, ny, nz] = self.dims;
        // Also false for NaN.
        let inside = c.x >= 0.0 && c.y >= 0.0 && c.z >= 0.0;
        let (x, y, z) = (c.x as usize, c.y as usize, c.z as usize);
        (inside && x < nx && y < ny && z < nz).then(|| x + nx * (y + ny * z))
    }

    /// A distance within which no point of the surface lies from `p`: 0 where
    /// the grid knows nothing (outside it, or near the surface).
    pub fn at(&self, p: DVec3) -> f64 {
        let Some(index) = self.index(p) else { return 0.0 };
        let k = f64::from(self.cells[index]);
        // (k - 1) h less the sampling spacing (h / 2), less 1% of a cell for
        // the rounding of p into its cell and the f32 rounding of a ray
        // origin at p (the BVH's).
        ((k - 1.51) * self.h - 1e-6 * p.abs().max_element()).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::procedural::Shape;
    use crate::geometry::Bvh;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// At random points in and around a tessellated sphere the clearance never
    /// exceeds the distance to the shell that holds the mesh, and deep inside
    /// it is as large as the cells allow (the distance over sqrt 3, less 2.5 cells).
    #[test]
    fn is_a_lower_bound_and_a_useful_one() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(16).unwrap();
        let grid = Clearance::new(&mesh);
        // The tessellated sphere lies between the inscribed radius and 1.
        let inscribed = (0..mesh.indices.len())
            .map(|f| {
                let [a, b, c] = mesh.triangle(f).map(|v| v.as_dvec3());
                let n = (b - a).cross(c - a).normalize();
                a.dot(n).abs()
            })
            .fold(f64::INFINITY, f64::min);
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let mut deep = 0;
        for _ in 0..20_000 {
            let p = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.6 - 1.3;
            let r = p.length();
            // Distance to the surface is at least the distance to the shell [inscribed, 1].
            let lower_true = if r < inscribed {
                inscribed - r
            } else {
                (r - 1.0).max(0.0)
            };
            let bound = grid.at(p);
            assert!(
                bound <= lower_true + 1e-12,
                "{p}: bound {bound} > distance {lower_true}"
            );
            if r < 0.5 {
                deep += 1;
                let floor = (inscribed - r) / 3f64.sqrt() - 2.52 * grid.h;
                assert!(bound >= floor, "{p}: bound {bound} below {floor}");
            }
        }
        assert!(deep > 500);
    }

    /// No ray from a point shorter than its clearance hits the mesh.
    #[test]
    fn no_hit_within_the_clearance() {
        let mesh = Shape::Torus {
            major: 1.0,
            minor: 0.35,
        }
        .mesh(4)
        .unwrap();
        let bvh = Bvh::new(&mesh);
        let grid = Clearance::new(&mesh);
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        let mut skipped = 0;
        for _ in 0..50_000 {
            let p = DVec3::new(rng.random(), rng.random(), rng.random()) * 3.0 - 1.5;
            let bound = grid.at(p);
            if bound == 0.0 {
                continue;
            }
            skipped += 1;
            let d = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - 1.0;
            let Some(d) = d.try_normalize() else { continue };
            let hit = bvh.closest_hit(p.as_vec3(), d.as_vec3(), 0.0, bound as f32);
            assert!(hit.is_none(), "{p} along {d}: hit within the clearance {bound}");
        }
        assert!(skipped > 5_000, "{skipped}");
    }

    #[test]
    fn outside_the_grid_and_on_a_flat_mesh() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(8).unwrap();
        let grid = Clearance::new(&mesh);
        assert_eq!(grid.at(DVec3::splat(10.0)), 0.0);
        assert_eq!(grid.at(DVec3::NAN), 0.0);
        // One triangle: a grid one cell thick plus the margins, bounds below the height.
        let p = [glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y];
        let flat = Clearance::new(&TriangleMesh::new("flat", p.to_vec(), vec![[0, 1, 2]], None).unwrap());
        for z in [0.0, 0.01, 0.02] {
            assert!(flat.at(DVec3::new(0.2, 0.2, z)) <= z);
        }
    }
}

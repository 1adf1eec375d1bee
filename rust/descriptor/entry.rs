//! Descriptors fitted where the light enters, made lazily at render time.
//!
//! The training set fits each cubic at its own entry point. Per-vertex fits
//! blended with barycentrics are a different descriptor wherever triangles are
//! wider than the kernel: each vertex's kernel holds the creases of the facets
//! around it, and the blend carries that curvature to every point of the
//! triangle. On a UV sphere at 9 sigma_n per edge the walk inside the blend
//! reflected 64% more than the walk inside the mesh, and 1.3% at 2.3 sigma_n;
//! the descriptor of a point must not depend on how finely the mesh is cut.
//!
//! So the fit runs at the entry, once per cell: space is cut into cubes of
//! side [`CELL_SIGMA_N`] sigma_n, each split by the octant of the surface
//! normal (the two faces of a sheet thinner than a cell share no fit). The
//! first entry of a batch to reach a cell is fitted; every entry in the cell
//! takes that fit re-centred on itself ([`Cubic::translated`]), at most
//! 0.87 sigma_n away, inside the kernel. Only cells that queries reach are
//! fitted, so nothing is precomputed but the point cloud.

use std::collections::{HashMap, HashSet};
use std::sync::{Mutex, RwLock};
use std::time::Instant;

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::fit::{fit_or_plane, FitOptions, PointCloud};
use super::poly::Cubic;
use super::precompute::{FitTotals, PrecomputeStats};
use crate::error::Result;
use crate::geometry::TriangleMesh;

/// Side of a cell in units of sigma_n: the largest re-centring, the cell's
/// diagonal (the fit is made at the first entry to reach the cell, anywhere
/// in it), is 0.87 sigma_n. Against cells of sigma_n / 4, the four
/// evaluation scenes at 256 spp moved by 0.1-0.4% (relative L2) and their bias
/// against volpath not at all, for a third as many fits; cells of sigma_n
/// moved soap by 1.1%.
pub const CELL_SIGMA_N: f64 = 0.5;

/// A cell of space and the octant of the outward normal.
type CellKey = ([i64; 3], u8);

/// The fit of one cell: where it was made, and P there (world orientation).
struct CellFit {
    origin: DVec3,
    poly: Cubic,
}

/// Entry-point fits of one (mesh, sigma_n) pair, made on demand and kept.
pub struct EntryFits {
    sigma_n: f64,
    options: FitOptions,
    cloud: PointCloud,
    cells: RwLock<HashMap<CellKey, CellFit>>,
    totals: Mutex<FitTotals>,
    /// Seconds spent sampling the cloud and in the fits so far.
    seconds: Mutex<f64>,
    extent_sigma_n: f64,
}

impl EntryFits {
    /// Samples the point cloud of Eq. 17; no fit runs until [`EntryFits::at`].
    pub fn new(mesh: &TriangleMesh, sigma_n: f64, options: &FitOptions, seed: u64) -> Result<Self> {
        let start = Instant::now();
        let cloud = PointCloud::sample(mesh, sigma_n, seed)?;
        let (lo, hi) = mesh.bounds();
        Ok(EntryFits {
            sigma_n,
            options: *options,
            cloud,
            cells: RwLock::new(HashMap::new()),
            totals: Mutex::new(FitTotals::default()),
            seconds: Mutex::new(start.elapsed().as_secs_f64()),
            extent_sigma_n: f64::from((hi - lo).max_element()) / sigma_n,
        })
    }

    fn key(&self, point: DVec3, normal: DVec3) -> CellKey {
        let cell = (point / (CELL_SIGMA_N * self.sigma_n)).floor();
        let axis = normal.abs().max_position();
        let side = 2 * axis as u8 + u8::from(normal[axis] < 0.0);
        ([cell.x as i64, cell.y as i64, cell.z as i64], side)
    }

    /// The descriptor at each entry (point, outward unit normal; scene units):
    /// P in world orientation, scaled by 1/sigma_n and centred at the point.
    /// Cells no earlier batch reached are fitted first, in parallel.
    pub fn at(&self, entries: &[(DVec3, DVec3)]) -> Result<Vec<Cubic>> {
        let keys: Vec<CellKey> = entries.iter().map(|&(p, n)| self.key(p, n)).collect();
        let missing: Vec<(CellKey, usize)> = {
            let cells = self.cells.read().expect("no fit panics while holding the lock");
            let mut seen = HashSet::new();
            keys.iter()
                .enumerate()
                .filter(|&(_, k)| !cells.contains_key(k) && seen.insert(*k))
                .map(|(i, &k)| (k, i))
                .collect()
        };
        if !missing.is_empty() {
            let start = Instant::now();
            let fits = missing
                .par_iter()
                .map(|&(key, i)| {
                    let (point, normal) = entries[i];
                    let fit = fit_or_plane(&self.cloud, point, normal, self.sigma_n, DMat3::IDENTITY, &self.options)?;
                    Ok((key, point, fit))
                })
                .collect::<Result<Vec<_>>>()?;
            let mut totals = self.totals.lock().expect("no panic while holding the lock");
            let mut cells = self.cells.write().expect("no panic while holding the lock");
            for (key, origin, fit) in fits {
                totals.add(&fit);
                cells.insert(key, CellFit { origin, poly: fit.poly });
            }
            *self.seconds.lock().expect("no panic while holding the lock") += start.elapsed().as_secs_f64();
        }
        let cells = self.cells.read().expect("no panic while holding the lock");
        Ok(entries
            .par_iter()
            .zip(&keys)
            .map(|(&(point, _), key)| {
                let cell = &cells[key];
                let mut poly = cell.poly.translated((point - cell.origin) / self.sigma_n);
                // The entry is on the surface: the walk starts at P = 0.
                poly.0[0] = 0.0;
                poly
            })
            .collect())
    }

    /// The fits made so far: their quality and cost.
    pub fn stats(&self) -> PrecomputeStats {
        let totals = *self.totals.lock().expect("no panic while holding the lock");
        totals.stats(
            &self.cloud,
            *self.seconds.lock().expect("no panic while holding the lock"),
            self.extent_sigma_n,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::procedural::Shape;
    use crate::geometry::SurfaceSampler;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// On a finely cut sphere the re-centred cell fits agree with fits made at
    /// each point itself, and entries of one cell share one fit.
    #[test]
    fn recentred_cell_fits_match_fits_at_the_point() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(48).unwrap();
        let sigma_n = 0.1;
        let fits = EntryFits::new(&mesh, sigma_n, &FitOptions::PAPER, 2).unwrap();
        let sampler = SurfaceSampler::new(&mesh);
        let mut rng = Pcg64Mcg::seed_from_u64(4);
        let entries: Vec<(DVec3, DVec3)> = (0..400)
            .map(|_| {
                let s = sampler.sample(&mesh, [rng.random(), rng.random(), rng.random()]);
                let n = mesh.face_normal(s.face as usize).as_dvec3();
                // Pairs of nearby points, so that cells are shared.
                (s.position.as_dvec3(), n)
            })
            .flat_map(|(p, n)| [(p, n), (p + 0.01 * sigma_n * n.any_orthonormal_vector(), n)])
            .collect();
        let polys = fits.at(&entries).unwrap();
        assert!(fits.stats().fits < entries.len());
        let cloud = PointCloud::sample(&mesh, sigma_n, 2).unwrap();
        for (&(p, n), poly) in entries.iter().zip(&polys).step_by(7) {
            let direct = fit_or_plane(&cloud, p, n, sigma_n, DMat3::IDENTITY, &FitOptions::PAPER)
                .unwrap()
                .poly;
            let angle = poly
                .gradient(DVec3::ZERO)
                .angle_between(direct.gradient(DVec3::ZERO))
                .to_degrees();
            assert!(angle < 0.5, "{angle} degrees");
            for x in [DVec3::X, -DVec3::Y, 0.7 * DVec3::Z] {
                assert!(
                    (poly.eval(x) - direct.eval(x)).abs() < 0.01,
                    "{} vs {}",
                    poly.eval(x),
                    direct.eval(x)
                );
            }
        }
        // A second call fits nothing new.
        let before = fits.stats().fits;
        assert_eq!(fits.at(&entries).unwrap().len(), entries.len());
        assert_eq!(fits.stats().fits, before);
    }
}

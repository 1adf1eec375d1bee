//! Per-vertex descriptors of one (mesh, sigma_n) pair (`sss fit`), the
//! statistics of any set of fits, and the incident frame a descriptor is
//! rotated into before the walk or the model sees it.
//!
//! Fits run once per vertex in world orientation (about 80 bytes per vertex as
//! f32), for renderers that store descriptors with the mesh. The renderer here
//! fits at the entry points instead ([`super::EntryFits`]): a blend of vertex
//! fits is not the descriptor of the point between them where triangles are
//! wider than the kernel.

use std::time::Instant;

use glam::{DMat3, DVec3};
use indicatif::{ParallelProgressIterator, ProgressBar, ProgressStyle};
use rayon::prelude::*;

use super::fit::{fit_or_plane, fit_quality, Fit, FitOptions, FitQuality, PointCloud, MAX_POINTS};
use super::poly::{Cubic, N_COEFFS};
use crate::error::Result;
use crate::geometry::TriangleMesh;

/// Coefficients of one fit per vertex, in the scaled world-aligned frame.
#[derive(Clone, Debug)]
pub struct VertexDescriptors {
    /// Kernel size the fits were made for (scene units).
    pub sigma_n: f64,
    pub coeffs: Vec<[f32; N_COEFFS]>,
    pub stats: PrecomputeStats,
}

/// Aggregate quality and cost of a set of fits.
#[derive(Clone, Copy, Debug, Default)]
pub struct PrecomputeStats {
    /// Fits made: one per vertex ([`VertexDescriptors`]) or per cell reached
    /// ([`super::EntryFits`]).
    pub fits: usize,
    /// Points in the sampled cloud (m of Eq. 17).
    pub cloud_points: usize,
    /// Whether m was capped at [`MAX_POINTS`] ([`PointCloud::is_capped`]).
    pub capped_cloud: bool,
    pub seconds: f64,
    /// Mean over the fits of the [`FitQuality`] of the descriptor kept (the
    /// plane, where one replaced a fit); measured by the per-vertex
    /// precompute only.
    pub quality: Option<FitQuality>,
    /// Vertices whose kernel held fewer than 20 points: planes where the cloud
    /// was capped ([`fit_or_plane`]), else fits the regularisers dominate.
    pub sparse_fits: usize,
    /// Largest LDL^T pivot ratio of the fits solved.
    pub max_pivot_ratio: f64,
    /// The longest side of the mesh's bounding box, in units of sigma_n.
    pub extent_sigma_n: f64,
}

/// Running sums over fits, for [`PrecomputeStats`].
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct FitTotals {
    fits: usize,
    quality: Option<FitQuality>,
    sparse_fits: usize,
    max_pivot_ratio: f64,
}

impl FitTotals {
    pub(crate) fn add(&mut self, fit: &Fit) {
        self.fits += 1;
        self.sparse_fits += usize::from(fit.kernel_points < N_COEFFS);
        self.max_pivot_ratio = self.max_pivot_ratio.max(fit.pivot_ratio);
    }

    fn add_quality(&mut self, quality: &FitQuality) {
        let sum = self.quality.get_or_insert_with(FitQuality::default);
        sum.mean_abs_value += quality.mean_abs_value;
        sum.mean_normal_angle += quality.mean_normal_angle;
    }

    pub(crate) fn stats(&self, cloud: &PointCloud, seconds: f64, extent_sigma_n: f64) -> PrecomputeStats {
        let n = self.fits.max(1) as f64;
        PrecomputeStats {
            fits: self.fits,
            cloud_points: cloud.len(),
            capped_cloud: cloud.is_capped(),
            seconds,
            quality: self.quality.map(|q| FitQuality {
                mean_abs_value: q.mean_abs_value / n,
                mean_normal_angle: q.mean_normal_angle / n,
            }),
            sparse_fits: self.sparse_fits,
            max_pivot_ratio: self.max_pivot_ratio,
            extent_sigma_n,
        }
    }
}

/// Smallest shape, in sigma_n across, that a descriptor describes locally: the
/// training set's shapes have bounding radii of at least sigma_n
/// (`GenParams::ratio_range`), so none is much narrower than this.
const MIN_EXTENT_SIGMA_N: f64 = 1.0;

impl PrecomputeStats {
    /// What a user should hear about the kernel's size against the mesh: sparse
    /// kernels (why, and what their descriptors are) and a kernel wider than the
    /// whole mesh (each descriptor is a fit of all of it).
    pub fn warnings(&self) -> Vec<String> {
        self.sparse_warning().into_iter().chain(self.extent_warning()).collect()
    }

    /// Fits whose kernels held fewer points than coefficients, and why.
    pub fn sparse_warning(&self) -> Option<String> {
        if self.sparse_fits == 0 {
            return None;
        }
        let (cause, result) = if self.capped_cloud {
            (
                format!("the point cloud is capped at {MAX_POINTS} points, too few for a kernel this small against the mesh"),
                "their descriptors are the planes of their normals",
            )
        } else {
            (
                "the mesh is thin there".to_string(),
                "the regularisers decide much of their fits",
            )
        };
        Some(format!(
            "{} of {} fits have fewer than {N_COEFFS} points in their kernel ({cause}): {result}",
            self.sparse_fits, self.fits
        ))
    }

    /// A mesh narrower than any training shape, known before any fit runs.
    pub fn extent_warning(&self) -> Option<String> {
        (self.extent_sigma_n < MIN_EXTENT_SIGMA_N).then(|| {
            format!(
                "the mesh is {:.3e} sigma_n across, less than the {MIN_EXTENT_SIGMA_N} of the smallest \
                 training shapes: every kernel holds all of it, so the descriptors describe no neighbourhood",
                self.extent_sigma_n
            )
        })
    }
}

impl VertexDescriptors {
    /// Fits every vertex of `mesh` in parallel, with a progress bar on a terminal.
    pub fn precompute(mesh: &TriangleMesh, sigma_n: f64, options: &FitOptions, seed: u64) -> Result<Self> {
        let start = Instant::now();
        let cloud = PointCloud::sample(mesh, sigma_n, seed)?;
        let bar = ProgressBar::new(mesh.positions.len() as u64).with_style(
            ProgressStyle::with_template("fit {bar:40} {pos}/{len} vertices {per_sec} eta {eta}")
                .expect("valid template"),
        );
        let fits: Vec<_> = mesh
            .positions
            .par_iter()
            .zip(&mesh.normals)
            .progress_with(bar)
            .map(|(p, n)| {
                let (p, n) = (p.as_dvec3(), n.as_dvec3());
                let fit = fit_or_plane(&cloud, p, n, sigma_n, DMat3::IDENTITY, options)?;
                Ok((
                    fit,
                    fit_quality(&cloud, p, sigma_n, DMat3::IDENTITY, options, &fit.poly),
                ))
            })
            .collect::<Result<Vec<(Fit, FitQuality)>>>()?;
        let mut totals = FitTotals::default();
        for (fit, quality) in &fits {
            totals.add(fit);
            totals.add_quality(quality);
        }
        let (lo, hi) = mesh.bounds();
        let extent_sigma_n = f64::from((hi - lo).max_element()) / sigma_n;
        let stats = totals.stats(&cloud, start.elapsed().as_secs_f64(), extent_sigma_n);
        let coeffs = fits.iter().map(|(f, _)| f.poly.to_f32()).collect();
        Ok(VertexDescriptors { sigma_n, coeffs, stats })
    }

    /// Writes `coeffs` (n x 20), and the `positions` and `normals` (n x 3) of
    /// the vertices of `mesh` they were fitted at, as one .npz, atomically.
    pub fn write_npz(&self, mesh: &TriangleMesh, path: &std::path::Path) -> Result<()> {
        let n = self.coeffs.len();
        let rows = |v: &[glam::Vec3]| v.iter().flat_map(|p| p.to_array()).collect();
        crate::io::write_npz_f32(
            path,
            vec![
                ("coeffs", n, N_COEFFS, self.coeffs.iter().flatten().copied().collect()),
                ("positions", n, 3, rows(&mesh.positions)),
                ("normals", n, 3, rows(&mesh.normals)),
            ],
        )
    }

    /// Writes the coefficients as an n x 20 f32 .npy, atomically.
    pub fn write_npy(&self, path: &std::path::Path) -> Result<()> {
        let data = self.coeffs.iter().flatten().copied().collect();
        crate::io::write_npy_f32(path, self.coeffs.len(), N_COEFFS, data)
    }
}

/// A descriptor `world` (world orientation) in its [`incident_frame`] for the
/// refracted direction `z` (world space): the frame (world from local) and P in it.
pub fn in_incident_frame(world: &Cubic, z: DVec3) -> (DMat3, Cubic) {
    let frame = incident_frame(z, world.gradient(DVec3::ZERO));
    (frame, world.rotated(frame))
}

/// The incident frame of a descriptor, columns (x, y, z) in world space: z the
/// refracted direction (unit), x along the part of the descriptor's normal
/// `n` (grad P(0), world space) across z, y = z x x. In it c3 = 0 and c2 >= 0.
/// The authors build the frame from z alone, which leaves its rotation about
/// z arbitrary: the networks would have to learn that rotation from data.
/// Where n is along z (normal incidence) the frame of z alone is used.
pub fn incident_frame(z: DVec3, n: DVec3) -> DMat3 {
    let across = n - z * n.dot(z);
    if across.length_squared() <= 1e-18 * n.length_squared() {
        return frame_from_z(z);
    }
    let x = across.normalize();
    DMat3::from_cols(x, z.cross(x), z)
}

/// An orthonormal frame with the given unit z-axis (Duff et al. 2017), columns (s, t, z).
pub fn frame_from_z(z: DVec3) -> DMat3 {
    let sign = 1f64.copysign(z.z);
    let a = -1.0 / (sign + z.z);
    let b = z.x * z.y * a;
    let s = DVec3::new(1.0 + sign * z.x * z.x * a, sign * b, -sign * z.x);
    let t = DVec3::new(b, sign + z.y * z.y * a, -z.y);
    DMat3::from_cols(s, t, z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::procedural::Shape;

    #[test]
    fn frame_is_orthonormal_with_the_given_z() {
        for z in [DVec3::Z, -DVec3::Z, DVec3::X, DVec3::new(0.3, -0.4, 0.5).normalize()] {
            let f = frame_from_z(z);
            assert!((f.transpose() * f - DMat3::IDENTITY)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-12));
            assert!((f.z_axis - z).length() < 1e-12);
            assert!(f.determinant() > 0.0);
        }
    }

    /// The incident frame is orthonormal and right-handed with the given z, and
    /// in it the descriptor's normal has no y part and a non-negative x part
    /// (c3 = 0, c2 >= 0); along z it falls back to the frame of z alone.
    #[test]
    fn incident_frame_fixes_the_azimuth_by_the_normal() {
        let n = DVec3::new(0.2, -0.7, 0.6);
        for z in [-DVec3::Z, DVec3::new(0.3, -0.4, -0.5).normalize(), DVec3::X] {
            let f = incident_frame(z, n);
            assert!((f.transpose() * f - DMat3::IDENTITY)
                .abs()
                .to_cols_array()
                .iter()
                .all(|&e| e < 1e-12));
            assert!((f.z_axis - z).length() < 1e-12 && f.determinant() > 0.0);
            let local = f.transpose() * n;
            assert!(local.y.abs() < 1e-12 && local.x > 0.0, "{local}");
            let mut c: [f64; N_COEFFS] = std::array::from_fn(|k| 0.1 * (k as f64).sin());
            (c[0], c[1], c[2], c[3]) = (0.0, n.x, n.y, n.z);
            let local = Cubic(c).rotated(f);
            assert!(local.0[2].abs() < 1e-12 && local.0[1] > 0.0, "{:?}", local.0);
        }
        let z = DVec3::new(0.0, 0.6, -0.8);
        assert_eq!(incident_frame(z, 3.0 * z), frame_from_z(z));
    }

    /// On a sphere, the fit in a frame whose z is the inward normal (normal
    /// incidence) has grad P(0) = -z: the rotation carries the descriptor along.
    #[test]
    fn entry_fit_in_the_incident_frame() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(24).unwrap();
        let fits = super::super::EntryFits::new(&mesh, 0.2, &FitOptions::PAPER, 3).unwrap();
        for face in [0u32, 17, 300] {
            let [a, b, c] = mesh.triangle(face as usize);
            let x = ((a + b + c) / 3.0).as_dvec3();
            let n = mesh.face_normal(face as usize).as_dvec3();
            let world = fits.at(&[(x, n)]).unwrap()[0];
            let (frame, local) = in_incident_frame(&world, -x.normalize());
            assert!((frame.z_axis + x.normalize()).length() < 1e-12);
            let g = local.gradient(DVec3::ZERO);
            assert!((g.normalize() - -DVec3::Z).length() < 0.02, "{g}");
            assert_eq!(local.0[0], 0.0);
        }
    }
}

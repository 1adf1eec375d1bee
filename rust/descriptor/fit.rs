//! Moving-least-squares fit of the local cubic (Eqs. 17, 18).
//!
//! Around a shading point x, in scaled local coordinates b' = F (b - x) / sigma_n
//! (F a rotation into the fitting frame), minimise
//!
//!   sum_i w(|b_i'|) [P(b_i')^2 + |grad P(b_i') - n_i'|^2] + mu |c_nonlinear|^2
//!
//! with w(r) = exp(-r^2 / 2) cut to zero beyond r = 3, plus 32 mesh-wide points
//! at weight 0.01 as a regulariser, subject to the hard constraint c_1 = 0
//! (P(0) = 0). The 19 remaining unknowns solve a 19x19 SPD system by LDL^T in f64.

use glam::{DMat3, DVec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::poly::{monomial_gradients, monomials, Cubic, EXPONENTS, N_COEFFS};
use crate::error::{Error, Result};
use crate::geometry::{SurfaceSampler, TriangleMesh};

/// Unknowns of the fit: every coefficient but c_1, which is fixed at 0.
const N: usize = N_COEFFS - 1;

/// Parameters of the fit, with the authors' values in [`FitOptions::PAPER`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitOptions {
    /// Ridge mu on the quadratic and cubic coefficients (the authors leave the
    /// linear terms unregularised). Paper: 1e-4.
    pub ridge: f64,
    /// Weight of each mesh-wide regularising constraint. Paper: 0.01.
    pub global_weight: f64,
    /// Kernel cut-off radius in units of sigma_n. Paper: 3.
    pub cutoff: f64,
}

impl FitOptions {
    pub const PAPER: FitOptions = FitOptions {
        ridge: 1e-4,
        global_weight: 0.01,
        cutoff: 3.0,
    };
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions::PAPER
    }
}

/// Number of mesh-wide regularising points (paper: 32).
pub const N_GLOBAL: usize = 32;

/// Upper bound on the point count m of Eq. 17. A kernel tiny against the mesh
/// asks for more points than memory holds; beyond this, kernels are under-sampled
/// (reported per fit as `kernel_points`) rather than the machine exhausted.
pub const MAX_POINTS: usize = 1 << 22;

/// Most kernel points a fit reads. Eq. 17's density puts about 56 points in
/// the kernel of a flat surface, but its floor of 1024 points puts a whole
/// small mesh inside one kernel, and every fit then reads a thousand. Past
/// this many, a fit reads an even stride of them with weights scaled up to
/// match: the same least squares from a sparser cloud.
pub const MAX_KERNEL_POINTS: usize = 512;

/// Oriented points b_i, n_i sampled uniformly by area on the boundary, a k-d tree
/// over them, and the mesh-wide regularising points.
pub struct PointCloud {
    points: Vec<[f64; 3]>,
    normals: Vec<DVec3>,
    tree: ImmutableKdTree<f64, 3>,
    global: Vec<(DVec3, DVec3)>,
    /// Eq. 17 asked for more than [`MAX_POINTS`]: kernels are under-sampled.
    capped: bool,
}

/// Phong tessellation's shape factor (Boubekeur and Alexa 2008).
const PHONG_ALPHA: f64 = 0.75;

/// Cosine of the largest angle between a vertex normal and a face's normal
/// that the smooth surface follows (Blender's auto-smooth default, 30
/// degrees): past it the vertex sits on a crease of the shape, a cube's
/// corner, not on a coarse cut of a smooth surface.
const SMOOTH_COS: f64 = 0.866;

/// The point of `face` at `barycentric` on the smooth surface that the vertex
/// normals describe: Phong tessellation, the flat point moved towards the
/// tangent planes of the face's vertices. A cubic fitted to the flat facets
/// of a coarse mesh sees a crease at every edge and vertex, which it can
/// only hold by bending too much: at 6 sigma_n per edge of a sphere the walk
/// inside it reflected 9% more than the walk inside the mesh, 2% less with
/// this surface. Vertices on creases ([`SMOOTH_COS`]) keep the face's plane.
pub fn smooth_point(mesh: &TriangleMesh, face: u32, barycentric: [f32; 2]) -> DVec3 {
    let [b1, b2] = barycentric.map(f64::from);
    let tri = mesh.indices[face as usize];
    let weights = [1.0 - b1 - b2, b1, b2];
    let face_normal = mesh.face_normal(face as usize).as_dvec3();
    let p: DVec3 = tri
        .iter()
        .zip(weights)
        .map(|(&v, b)| b * mesh.positions[v as usize].as_dvec3())
        .sum();
    let star: DVec3 = tri
        .iter()
        .zip(weights)
        .map(|(&v, b)| {
            let (q, n) = (
                mesh.positions[v as usize].as_dvec3(),
                mesh.normals[v as usize].as_dvec3(),
            );
            let n = if n.dot(face_normal) >= SMOOTH_COS {
                n
            } else {
                face_normal
            };
            b * (p - (p - q).dot(n) * n)
        })
        .sum();
    (1.0 - PHONG_ALPHA) * p + PHONG_ALPHA * star
}

/// m = max(1024, 2 A / sigma_n^2) (Eq. 17), capped at [`MAX_POINTS`].
pub fn point_count(area: f64, sigma_n: f64) -> usize {
    let m = (2.0 * area / (sigma_n * sigma_n)).ceil();
    if m.is_finite() {
        (m as usize).clamp(1024, MAX_POINTS)
    } else {
        MAX_POINTS
    }
}

impl PointCloud {
    /// Samples the point set of Eq. 17 for kernel size `sigma_n` (scene units).
    pub fn sample(mesh: &TriangleMesh, sigma_n: f64, seed: u64) -> Result<Self> {
        if !(sigma_n.is_finite() && sigma_n > 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma_n",
                value: sigma_n,
                expected: "a finite value > 0",
            });
        }
        let sampler = SurfaceSampler::new(mesh);
        let m = point_count(sampler.area(), sigma_n);
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let draw = |rng: &mut Pcg64Mcg| {
            let s = sampler.sample(mesh, [rng.random(), rng.random(), rng.random()]);
            (smooth_point(mesh, s.face, s.barycentric), s.normal.as_dvec3())
        };
        let global = (0..N_GLOBAL).map(|_| draw(&mut rng)).collect();
        let (points, normals) = (0..m).map(|_| draw(&mut rng)).unzip();
        Ok(PointCloud {
            capped: m == MAX_POINTS,
            ..PointCloud::from_points(points, normals, global)
        })
    }

    /// A cloud from explicit oriented points; `normals` must be unit length.
    pub fn from_points(points: Vec<DVec3>, normals: Vec<DVec3>, global: Vec<(DVec3, DVec3)>) -> Self {
        assert_eq!(points.len(), normals.len());
        let points: Vec<[f64; 3]> = points.iter().map(|p| p.to_array()).collect();
        let tree = ImmutableKdTree::new_from_slice(&points).expect("k-d tree over finite points");
        PointCloud {
            points,
            normals,
            tree,
            global,
            capped: false,
        }
    }

    /// The same cloud under a rigid motion p -> rotation * p + translation.
    pub fn transformed(&self, rotation: DMat3, translation: DVec3) -> Self {
        let map = |p: DVec3| rotation * p + translation;
        PointCloud::from_points(
            self.points.iter().map(|&p| map(DVec3::from(p))).collect(),
            self.normals.iter().map(|&n| rotation * n).collect(),
            self.global.iter().map(|&(p, n)| (map(p), rotation * n)).collect(),
        )
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Whether the cloud holds fewer points than Eq. 17 asks for.
    pub fn is_capped(&self) -> bool {
        self.capped
    }
}

/// A fitted descriptor and what it took.
#[derive(Clone, Copy, Debug)]
pub struct Fit {
    /// P in the scaled fitting frame, c_1 = 0.
    pub poly: Cubic,
    /// Sampled points inside the kernel cut-off. Below 20 the local data alone
    /// cannot determine a cubic and the regularisers decide the rest.
    pub kernel_points: usize,
    /// max/min pivot of the LDL^T factorisation: a cheap lower bound on the
    /// condition number of the normal equations.
    pub pivot_ratio: f64,
}

/// How closely a fit follows the sampled points of its kernel. A second pass
/// over the kernel, so only the per-vertex precompute reports it: it cost a
/// fifth of every entry fit in a render that never read it.
#[derive(Clone, Copy, Debug, Default)]
pub struct FitQuality {
    /// Kernel-weighted mean |P(b_i')| over the kernel's points (0 for a perfect fit), in sigma_n.
    pub mean_abs_value: f64,
    /// Kernel-weighted mean angle between grad P(b_i') and n_i, in degrees.
    pub mean_normal_angle: f64,
}

/// The points a fit reads: every point of the cloud within `cutoff` sigma_n
/// of x, or an even stride of them past [`MAX_KERNEL_POINTS`].
struct Kernel {
    read: Vec<usize>,
    /// Points inside the cut-off, read or not.
    total: usize,
}

impl Kernel {
    fn around(cloud: &PointCloud, x: DVec3, sigma_n: f64, options: &FitOptions) -> Self {
        let radius = options.cutoff * sigma_n;
        let inside = cloud
            .tree
            .query(&x.to_array())
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .execute();
        let stride = inside.len().div_ceil(MAX_KERNEL_POINTS).max(1);
        Kernel {
            read: inside.iter().step_by(stride).map(|n| n.item as usize).collect(),
            total: inside.len(),
        }
    }
}

/// Fits P around `x` (scene units) with kernel size `sigma_n`; `local_from_world`
/// rotates scene directions into the fitting frame (identity: world orientation).
pub fn fit(cloud: &PointCloud, x: DVec3, sigma_n: f64, local_from_world: DMat3, options: &FitOptions) -> Result<Fit> {
    if !x.is_finite() {
        return Err(Error::Other(format!("fit centre {x} is not finite")));
    }
    let inv_sigma = 1.0 / sigma_n;
    let scaled = |b: DVec3| local_from_world * ((b - x) * inv_sigma);
    let kernel = Kernel::around(cloud, x, sigma_n, options);
    if kernel.total == 0 {
        return Ok(planar_fit(cloud, x, local_from_world));
    }
    let scale = kernel.total as f64 / kernel.read.len() as f64;

    let kernel_rows = kernel.read.iter().map(|&i| {
        let b = scaled(DVec3::from(cloud.points[i]));
        (
            b,
            local_from_world * cloud.normals[i],
            scale * (-0.5 * b.length_squared()).exp(),
        )
    });
    let global_rows = cloud.global.iter().map(|&(p, n)| {
        let b = scaled(p);
        (b, local_from_world * n, options.global_weight * leverage(b))
    });
    let rows: Vec<_> = kernel_rows.chain(global_rows).collect();
    let normal = NormalEquations::sum(&rows);
    let (mut a, rhs) = normal.lower_triangle();
    // mu |c|^2 on the quadratic and cubic terms: unknown j is coefficient j + 1.
    for (j, row) in a.iter_mut().enumerate().skip(3) {
        row[j] += options.ridge;
    }
    let (solution, pivot_ratio) = solve_ldlt(a, rhs)
        .ok_or_else(|| Error::Other(format!("descriptor fit at {x}: normal equations are singular")))?;
    let mut c = [0.0; N_COEFFS];
    c[1..].copy_from_slice(&solution);
    Ok(Fit {
        poly: Cubic(c),
        kernel_points: kernel.total,
        pivot_ratio,
    })
}

/// The kernel-weighted misfit of `poly` (a fit at x, as [`fit`] returns it) to
/// the cloud's points and normals; zero for a kernel with no points.
pub fn fit_quality(
    cloud: &PointCloud,
    x: DVec3,
    sigma_n: f64,
    local_from_world: DMat3,
    options: &FitOptions,
    poly: &Cubic,
) -> FitQuality {
    let (mut weight, mut value, mut angle) = (0.0, 0.0, 0.0);
    for &i in &Kernel::around(cloud, x, sigma_n, options).read {
        let b = local_from_world * ((DVec3::from(cloud.points[i]) - x) * (1.0 / sigma_n));
        let w = (-0.5 * b.length_squared()).exp();
        weight += w;
        value += w * poly.eval(b).abs();
        angle += w * poly
            .gradient(b)
            .angle_between(local_from_world * cloud.normals[i])
            .to_degrees();
    }
    let mean = |s: f64| if weight > 0.0 { s / weight } else { 0.0 };
    FitQuality {
        mean_abs_value: mean(value),
        mean_normal_angle: mean(angle),
    }
}

/// [`fit`], except where a capped cloud leaves the kernel fewer points than
/// coefficients: there the sampling, not the shape, is what is missing, and the
/// plane of the surface's unit `normal` at x (scene directions) is the fit's
/// limit on a smooth surface. The regularisers alone gave gradients 0.1 to 1.4
/// long on a unit sphere at sigma_t 1e3. A sparse kernel of an uncapped cloud
/// (a thin part) keeps its fit, as the training set's do: they are never capped.
pub fn fit_or_plane(
    cloud: &PointCloud,
    x: DVec3,
    normal: DVec3,
    sigma_n: f64,
    local_from_world: DMat3,
    options: &FitOptions,
) -> Result<Fit> {
    let fit = fit(cloud, x, sigma_n, local_from_world, options)?;
    Ok(if cloud.is_capped() && fit.kernel_points < N_COEFFS {
        Fit {
            poly: Cubic::plane(local_from_world * normal),
            ..fit
        }
    } else {
        fit
    })
}

/// The fit when no sampled point lies within the kernel (a medium so dense
/// that the capped cloud cannot resolve sigma_n): the plane through x with the
/// nearest point's normal, the limit of the fit as the kernel shrinks on a
/// smooth surface. Solving the empty system instead gives the regularisers'
/// answer, a polynomial with no gradient at x, which no frame can be built on.
fn planar_fit(cloud: &PointCloud, x: DVec3, local_from_world: DMat3) -> Fit {
    let nearest = cloud
        .tree
        .query(&x.to_array())
        .nearest_one::<SquaredEuclidean<f64>>()
        .execute();
    Fit {
        poly: Cubic::plane(local_from_world * cloud.normals[nearest.item as usize]),
        kernel_points: 0,
        pivot_ratio: 1.0,
    }
}

/// Down-weights a mesh-wide constraint at b' by its leverage: cubic monomials
/// grow like |b'|^3, so a literal weight lets a few far points outweigh the whole
/// kernel (a flat face 10 sigma_n from any edge fits with a 2 degree normal error).
/// With 1 / (1 + |b'|^2)^3 each point contributes O(weight) at any distance and
/// the constraints stay the weak regulariser the paper describes.
#[inline]
fn leverage(b: DVec3) -> f64 {
    (1.0 + b.length_squared()).powi(-3)
}

/// A = sum w (v v^T + sum_k g_k g_k^T), rhs = sum w sum_k g_k n_k over the 19
/// unknowns, v the value row and g_k the gradient rows of one constraint point.
///
/// The products run over whole vectors of four: the value products in a
/// 19 x 20 block (the last column padding), each gradient row on its own 10
/// nonzero entries ([`GRADIENT_SUPPORT`]) in a 10 x 12 block, both up to the
/// diagonal's vector, scattered into A once per fit. With AVX2 and FMA, that
/// is a third of the scalar time per point that skipping zeros bought.
struct NormalEquations {
    value: [[f64; VALUE_WIDTH]; N],
    gradient: [[[f64; SUPPORT_WIDTH]; SUPPORT]; 3],
    rhs: [[f64; SUPPORT]; 3],
}

/// Nonzero entries of one gradient row: the monomials holding its variable.
const SUPPORT: usize = 10;
/// Vector width, and the rows padded to whole vectors.
const LANES: usize = 4;
const VALUE_WIDTH: usize = 20;
const SUPPORT_WIDTH: usize = 12;

impl Default for NormalEquations {
    fn default() -> Self {
        NormalEquations {
            value: [[0.0; VALUE_WIDTH]; N],
            gradient: [[[0.0; SUPPORT_WIDTH]; SUPPORT]; 3],
            rhs: [[0.0; SUPPORT]; 3],
        }
    }
}

/// row[..] += w * x[..], over the vectors up to and including the one that
/// holds `diagonal`. FMA: whether `mul_add` is an instruction here (without
/// it, it is a slow library call).
#[inline(always)]
fn add_scaled_to_diagonal<const FMA: bool>(row: &mut [f64], x: &[f64], w: f64, diagonal: usize) {
    let vectors = diagonal / LANES + 1;
    for (a, x) in row.chunks_exact_mut(LANES).zip(x.chunks_exact(LANES)).take(vectors) {
        for (a, &x) in a.iter_mut().zip(x) {
            *a = if FMA { w.mul_add(x, *a) } else { *a + w * x };
        }
    }
}

/// Per axis, the unknowns (coefficient index - 1) whose derivative along it
/// can be nonzero, in ascending order: the 10 monomials holding that variable.
const GRADIENT_SUPPORT: [[usize; SUPPORT]; 3] = {
    let mut table = [[0; SUPPORT]; 3];
    let mut axis = 0;
    while axis < 3 {
        let (mut k, mut n) = (1, 0);
        while k < N_COEFFS {
            if EXPONENTS[k][axis] > 0 {
                table[axis][n] = k - 1;
                n += 1;
            }
            k += 1;
        }
        axis += 1;
    }
    table
};

impl NormalEquations {
    /// The normal equations of constraint points (b', n', weight).
    fn sum(rows: &[(DVec3, DVec3, f64)]) -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            return unsafe { Self::sum_avx2(rows) };
        }
        Self::sum_generic::<false>(rows)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sum_avx2(rows: &[(DVec3, DVec3, f64)]) -> Self {
        Self::sum_generic::<true>(rows)
    }

    #[inline(always)]
    fn sum_generic<const FMA: bool>(rows: &[(DVec3, DVec3, f64)]) -> Self {
        let mut normal = NormalEquations::default();
        for &(b, n, w) in rows {
            normal.add::<FMA>(b, n, w);
        }
        normal
    }

    #[inline(always)]
    fn add<const FMA: bool>(&mut self, b: DVec3, n: DVec3, w: f64) {
        let m = monomials(b);
        // Drop c_1: rows start at coefficient index 1. The value row's target is 0.
        let mut value = [0.0; VALUE_WIDTH];
        value[..N].copy_from_slice(&m[1..]);
        for (i, row) in self.value.iter_mut().enumerate() {
            add_scaled_to_diagonal::<FMA>(row, &value, w * value[i], i);
        }
        let gradients = monomial_gradients(b);
        for axis in 0..3 {
            let mut g = [0.0; SUPPORT_WIDTH];
            for (g, &i) in g.iter_mut().zip(&GRADIENT_SUPPORT[axis]) {
                *g = gradients[axis][i + 1];
            }
            let target = n[axis];
            for (s, row) in self.gradient[axis].iter_mut().enumerate() {
                let wg = w * g[s];
                self.rhs[axis][s] += wg * target;
                add_scaled_to_diagonal::<FMA>(row, &g, wg, s);
            }
        }
    }

    /// The lower triangle of A (all that the solve reads) and rhs.
    fn lower_triangle(&self) -> ([[f64; N]; N], [f64; N]) {
        let mut a = [[0.0; N]; N];
        for (i, row) in a.iter_mut().enumerate() {
            row[..=i].copy_from_slice(&self.value[i][..=i]);
        }
        let mut rhs = [0.0; N];
        for (axis, support) in GRADIENT_SUPPORT.iter().enumerate() {
            for (s, &i) in support.iter().enumerate() {
                rhs[i] += self.rhs[axis][s];
                for (t, &j) in support[..=s].iter().enumerate() {
                    a[i][j] += self.gradient[axis][s][t];
                }
            }
        }
        (a, rhs)
    }
}

/// Solves the SPD system A x = b by A = L D L^T; also returns max/min of D.
/// None when a pivot is not positive and finite.
// Index loops mirror the textbook recurrences L_ij = (A_ij - sum_k L_ik L_jk D_k) / D_j.
#[allow(clippy::needless_range_loop)]
fn solve_ldlt(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<([f64; N], f64)> {
    // In place: strict lower triangle of `a` becomes L, its diagonal D.
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k] * a[k][k];
        }
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        a[j][j] = d;
        for i in j + 1..N {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k] * a[k][k];
            }
            a[i][j] = s / d;
        }
    }
    for i in 0..N {
        for k in 0..i {
            b[i] -= a[i][k] * b[k];
        }
    }
    for i in 0..N {
        b[i] /= a[i][i];
    }
    for i in (0..N).rev() {
        for k in i + 1..N {
            b[i] -= a[k][i] * b[k];
        }
    }
    let pivots = (0..N).map(|i| a[i][i]);
    let (lo, hi) = pivots.fold((f64::INFINITY, 0.0f64), |(lo, hi), d| (lo.min(d), hi.max(d)));
    b.iter().all(|v| v.is_finite()).then_some((b, hi / lo))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The blocked products, with FMA where the CPU has it and without, give
    /// the dense lower-triangle accumulation of every row, to rounding.
    #[test]
    fn blocked_normal_equations_match_the_dense_ones() {
        let mut a = [[0.0; N]; N];
        let mut rhs = [0.0; N];
        let mut rng = Pcg64Mcg::seed_from_u64(8);
        let mut rows = Vec::new();
        for k in 0..500 {
            // Some points on the axes and at the origin, where monomials vanish exactly.
            let mut b = DVec3::new(rng.random(), rng.random(), rng.random()) * 6.0 - 3.0;
            if k % 7 == 0 {
                b.y = 0.0;
            }
            if k % 11 == 0 {
                b = DVec3::ZERO;
            }
            let n = DVec3::new(rng.random(), rng.random(), rng.random()).normalize();
            let w = rng.random::<f64>();
            rows.push((b, n, w));
            let m = monomials(b);
            let [gx, gy, gz] = monomial_gradients(b);
            for (row, target) in [&m[1..], &gx[1..], &gy[1..], &gz[1..]].iter().zip([0.0, n.x, n.y, n.z]) {
                for i in 0..N {
                    rhs[i] += w * row[i] * target;
                    for j in 0..=i {
                        a[i][j] += w * row[i] * row[j];
                    }
                }
            }
        }
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * (1.0 + y.abs());
        for blocked in [
            NormalEquations::sum(&rows),
            NormalEquations::sum_generic::<false>(&rows),
        ] {
            let (blocked_a, blocked_rhs) = blocked.lower_triangle();
            for i in 0..N {
                assert!(
                    close(blocked_rhs[i], rhs[i]),
                    "rhs {i}: {} vs {}",
                    blocked_rhs[i],
                    rhs[i]
                );
                for j in 0..=i {
                    assert!(
                        close(blocked_a[i][j], a[i][j]),
                        "a[{i}][{j}]: {} vs {}",
                        blocked_a[i][j],
                        a[i][j]
                    );
                }
            }
        }
    }

    #[test]
    fn ldlt_solves_a_random_spd_system() {
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let m: [[f64; N]; N] = std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let mut a = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                a[i][j] = (0..N).map(|k| m[i][k] * m[j][k]).sum::<f64>() + if i == j { 0.1 } else { 0.0 };
            }
        }
        let x: [f64; N] = std::array::from_fn(|i| i as f64 - 9.0);
        let b: [f64; N] = std::array::from_fn(|i| (0..N).map(|j| a[i][j] * x[j]).sum());
        let (solved, ratio) = solve_ldlt(a, b).unwrap();
        for (s, e) in solved.iter().zip(&x) {
            assert!((s - e).abs() < 1e-8, "{s} vs {e}");
        }
        assert!(ratio >= 1.0);
        let mut singular = a;
        singular[3] = [0.0; N];
        assert!(solve_ldlt(singular, b).is_none());
    }

    #[test]
    fn point_count_rule() {
        assert_eq!(point_count(1.0, 1.0), 1024);
        assert_eq!(point_count(10_000.0, 1.0), 20_000);
        assert_eq!(point_count(1.0, 1e-9), MAX_POINTS);
    }
}

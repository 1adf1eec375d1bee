//! The volumetric random walk (`sss::volpath`) and the tracing experiment
//! (`sss::trace`) against answers known in closed form, against each other
//! (polynomial vs mesh boundary), and under the geometry that breaks walks:
//! grazing incidence, total internal reflection, rays starting on or tangent
//! to the surface.
//!
//! Statistical tests run on fixed seeds, so they are deterministic; to check a
//! tolerance is not tuned to a lucky seed, set `VOLPATH_SEED=k` (any u64) and
//! every seed in this file moves by k.

use glam::{Affine3A, DVec3, Vec3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use sss::descriptor::Cubic;
use sss::eval::trace::{run, BoundaryKind, ExitRecord, Incidence, TraceConfig, TraceShape, TraceStats};
use sss::geometry::procedural::Shape;
use sss::geometry::{Bvh, TriangleMesh};
use sss::medium::Medium;
use sss::volpath::{trace_path, Boundary, Flight, PathOutcome, PolyBoundary, WalkMedium};

// ---------------------------------------------------------------------------
// Helpers: experiments
// ---------------------------------------------------------------------------

/// A seed, shifted by `VOLPATH_SEED` when set.
fn seed(base: u64) -> u64 {
    let shift: u64 = std::env::var("VOLPATH_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    base.wrapping_add(shift.wrapping_mul(1_000_003))
}

#[derive(Clone, Copy, Debug)]
enum Geo {
    Slab { thickness: f64 },
    Sphere { radius: f64 },
}

/// One experiment, run with either boundary.
#[derive(Clone, Copy, Debug)]
struct Case {
    geo: Geo,
    sigma_t: f64,
    albedo: f64,
    g: f64,
    eta: f64,
    theta: f64,
    uniform: bool,
    paths: usize,
    resolution: u32,
}

impl Case {
    fn sphere(radius: f64, sigma_t: f64, albedo: f64, g: f64, eta: f64) -> Case {
        Case {
            geo: Geo::Sphere { radius },
            sigma_t,
            albedo,
            g,
            eta,
            theta: 0.0,
            uniform: false,
            paths: 10_000,
            resolution: SPHERE_RESOLUTION,
        }
    }

    fn slab(thickness: f64, sigma_t: f64, albedo: f64, g: f64, eta: f64) -> Case {
        Case {
            geo: Geo::Slab { thickness },
            resolution: 8,
            ..Case::sphere(1.0, sigma_t, albedo, g, eta)
        }
    }

    fn config(&self, boundary: BoundaryKind, seed: u64) -> TraceConfig {
        TraceConfig {
            shape: match self.geo {
                Geo::Slab { thickness } => TraceShape::Slab { thickness },
                Geo::Sphere { radius } => TraceShape::Sphere { radius },
            },
            boundary,
            medium: Medium::new(self.sigma_t, self.albedo, self.g).expect("valid medium"),
            eta: self.eta,
            incidence: Incidence {
                theta: self.theta,
                uniform: self.uniform,
            },
            paths: self.paths,
            seed,
            resolution: self.resolution,
        }
    }

    fn run(&self, boundary: BoundaryKind, seed: u64) -> TraceStats {
        let stats = run(&self.config(boundary, seed)).unwrap_or_else(|e| panic!("{self:?} {boundary:?}: {e}"));
        assert_accounted(&stats, self.paths, &format!("{self:?} {boundary:?}"));
        stats
    }
}

/// Tessellation of the mesh sphere: an equal-angle cube sphere with 8 * 64 = 512
/// segments per great circle (~200k triangles). Its surface lies within
/// `sphere_sagitta_bound` (1.0e-4 R) of the true sphere and its face normals
/// within ~3e-3 rad of the radial one, which moves exit distances by ~1e-4 R:
/// far below what KS resolves at the sample sizes here (at n ~ 4e4 exits per
/// side, p = 1e-3 needs D ~ 0.014, i.e. a shift of the distances by ~1e-2 R).
const SPHERE_RESOLUTION: u32 = 64;

/// Every path lands in exactly one outcome, and every exit is recorded.
fn assert_accounted(s: &TraceStats, requested: usize, label: &str) {
    assert_eq!(
        s.reflected + s.transmitted + s.absorbed + s.unscattered + s.capped + s.leaked,
        s.paths,
        "{label}: outcome counts do not add up to the paths: {s:?}"
    );
    assert_eq!(
        s.paths + s.rejected_entries,
        requested,
        "{label}: traced + rejected paths != requested"
    );
    assert_eq!(s.exits.len(), s.reflected + s.transmitted, "{label}: exit records");
}

/// The world-space mesh `sss::trace` builds for a sphere of `radius` (centre
/// (0, 0, -radius)), rebuilt here so exits can be checked against its faces.
fn sphere_mesh(radius: f64, resolution: u32) -> TriangleMesh {
    Shape::Sphere { radius: radius as f32 }
        .mesh(resolution)
        .expect("sphere mesh")
        .transformed(Affine3A::from_translation(Vec3::new(0.0, 0.0, -radius as f32)))
}

/// Depth below the sphere any point of its inscribed mesh can have, for the
/// equal-angle cube sphere. A cube face spans 90 degrees in 2 * resolution
/// steps of pi / (4 resolution); alpha = twice that bounds every triangle edge
/// (quad diagonals are sqrt 2 steps, and the equal-angle cells barely distort).
/// A triangle with vertices on the sphere and edges (chords) <= R alpha lies in
/// the plane of its circumcircle, where the power Rc^2 - s^2 of its points is
/// at most (R alpha)^2 / 3, so the depth R - sqrt(R^2 - power) is at most
/// R - sqrt(R^2 - (R alpha)^2 / 3) ~ R alpha^2 / 6 (1.0e-4 R at resolution 64;
/// the face-centre triangles reach (pi / 4 resolution)^2 / 4 R = 3.8e-5 R).
fn sphere_sagitta_bound(radius: f64, resolution: u32) -> f64 {
    let alpha = std::f64::consts::PI / (2.0 * f64::from(resolution));
    radius - (radius * radius - (radius * alpha).powi(2) / 3.0).sqrt()
}

fn sphere_poly(radius: f64) -> Cubic {
    // (|p - c|^2 - R^2) / 2R with c = (0, 0, -R): z + (x^2 + y^2 + z^2) / 2R.
    let mut c = [0.0; 20];
    c[3] = 1.0;
    for k in [4, 7, 9] {
        c[k] = 0.5 / radius;
    }
    Cubic(c)
}

fn slab_poly(thickness: f64) -> Cubic {
    // z (z + T) / T = z + z^2 / T.
    let mut c = [0.0; 20];
    c[3] = 1.0;
    c[9] = 1.0 / thickness;
    Cubic(c)
}

/// |p1 - p2| <= 3 sqrt(se1^2 + se2^2) for the fraction `what` of two runs.
fn assert_fractions_agree(a: &TraceStats, b: &TraceStats, what: &str, label: &str) {
    let count = |s: &TraceStats| match what {
        "reflected" => s.reflected,
        "transmitted" => s.transmitted,
        "absorbed" => s.absorbed,
        "unscattered" => s.unscattered,
        _ => unreachable!(),
    };
    let (p1, s1) = a.fraction(count(a));
    let (p2, s2) = b.fraction(count(b));
    let se = (s1 * s1 + s2 * s2).sqrt();
    assert!(
        (p1 - p2).abs() <= 3.0 * se,
        "{label}: {what} poly {p1:.5} +- {s1:.5} vs mesh {p2:.5} +- {s2:.5} \
         ({:.2} combined standard errors)",
        (p1 - p2).abs() / se
    );
}

fn exit_distances(s: &TraceStats, keep: impl Fn(&ExitRecord) -> bool) -> Vec<f64> {
    s.exits
        .iter()
        .filter(|e| keep(e))
        .map(|e| (e.position - e.entry).length())
        .collect()
}

// ---------------------------------------------------------------------------
// Helpers: two-sample Kolmogorov-Smirnov test
// ---------------------------------------------------------------------------

/// sup |F1 - F2| of the two empirical CDFs (ties handled by stepping both
/// samples past each distinct value before comparing).
fn ks_statistic(a: &[f64], b: &[f64]) -> f64 {
    assert!(!a.is_empty() && !b.is_empty(), "KS needs two non-empty samples");
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / n1 - j as f64 / n2).abs());
    }
    d
}

/// Q_KS(lambda) = 2 sum_{j >= 1} (-1)^(j-1) exp(-2 j^2 lambda^2), the
/// Kolmogorov distribution's tail (Numerical Recipes' probks).
fn kolmogorov_q(lambda: f64) -> f64 {
    let a2 = -2.0 * lambda * lambda;
    let (mut fac, mut sum, mut previous) = (2.0, 0.0, 0.0f64);
    for j in 1..=100 {
        let jf = f64::from(j);
        let term = fac * (a2 * jf * jf).exp();
        sum += term;
        if term.abs() <= 1e-3 * previous || term.abs() <= 1e-8 * sum {
            return sum.clamp(0.0, 1.0);
        }
        fac = -fac;
        previous = term.abs();
    }
    // Not converged: lambda is so small that the series alternates near 1.
    1.0
}

/// Asymptotic p-value of the two-sample KS statistic `d` (Stephens' correction,
/// effective n = n1 n2 / (n1 + n2)).
fn ks_p_value(d: f64, n1: usize, n2: usize) -> f64 {
    let ne = (n1 as f64 * n2 as f64) / (n1 + n2) as f64;
    let en = ne.sqrt();
    kolmogorov_q((en + 0.12 + 0.11 / en) * d)
}

fn ks_two_sample(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d = ks_statistic(a, b);
    (d, ks_p_value(d, a.len(), b.len()))
}

fn uniform_sample(n: usize, shift: f64, rng: &mut Pcg64Mcg) -> Vec<f64> {
    use rand::Rng;
    (0..n).map(|_| rng.random::<f64>() + shift).collect()
}

#[test]
fn ks_helper_known_values_and_power() {
    // Tabulated Kolmogorov tail: Q(1.3581) = 0.05, Q(1.6276) = 0.01,
    // Q(1.9495) = 0.001 (to the 4 digits given); Q(0) = 1, Q(4) ~ 2.5e-14.
    for (lambda, q) in [(1.3581, 0.05), (1.6276, 0.01), (1.9495, 0.001)] {
        let got = kolmogorov_q(lambda);
        assert!((got - q).abs() < 2e-3 * q, "Q({lambda}) = {got}, want {q}");
    }
    assert_eq!(kolmogorov_q(0.0), 1.0);
    assert!(kolmogorov_q(4.0) < 1e-13);
    // Statistic of a tiny hand-worked case: {1, 2, 3} vs {2.5, 4}: after 2 the
    // CDFs are 2/3 vs 0.
    assert!((ks_statistic(&[1.0, 2.0, 3.0], &[2.5, 4.0]) - 2.0 / 3.0).abs() < 1e-15);
    // Ties: identical samples have D = 0.
    assert_eq!(ks_statistic(&[1.0, 1.0, 2.0], &[2.0, 1.0, 1.0]), 0.0);

    // Same distribution: p is uniform on (0, 1), so across 20 seeds at most a
    // few fall below 0.05 and none below 1e-3 (chance ~2%).
    let mut rng = Pcg64Mcg::seed_from_u64(seed(7));
    let mut small = 0;
    for _ in 0..20 {
        let a = uniform_sample(2000, 0.0, &mut rng);
        let b = uniform_sample(3000, 0.0, &mut rng);
        let (d, p) = ks_two_sample(&a, &b);
        assert!(p > 1e-3, "same distribution: D = {d}, p = {p}");
        small += usize::from(p < 0.05);
    }
    assert!(small <= 5, "{small} of 20 same-distribution p-values < 0.05");

    // Shifted by 0.1 (D -> 0.1, lambda ~ 3.5): p ~ 1e-10.
    let a = uniform_sample(2000, 0.0, &mut rng);
    let b = uniform_sample(3000, 0.1, &mut rng);
    let (d, p) = ks_two_sample(&a, &b);
    assert!(p < 1e-6, "shifted: D = {d}, p = {p}");
    // A 3% shift of a 1e4 sample is found too (lambda ~ 2.1, p ~ 3e-4 or less).
    let a = uniform_sample(10_000, 0.0, &mut rng);
    let b = uniform_sample(10_000, 0.03, &mut rng);
    let (d, p) = ks_two_sample(&a, &b);
    assert!(p < 1e-2, "3% shift: D = {d}, p = {p}");
}

// ---------------------------------------------------------------------------
// 1. Energy conservation
// ---------------------------------------------------------------------------

/// albedo = 1 in a closed sphere: nothing is absorbed, so every path that
/// entered leaves (scattered: reflected; unscattered: dropped), and with a
/// well-formed walk none is capped or leaked. These are exact: the absorbed
/// fraction is compared to 0 within 3 standard errors (which for a count of 0
/// is 0), and the other counts exactly.
#[test]
fn energy_is_conserved_without_absorption() {
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for eta in [1.0, 1.5] {
            let case = Case {
                paths: 20_000,
                ..Case::sphere(1.0, 5.0, 1.0, 0.3, eta)
            };
            let s = case.run(boundary, seed(11));
            let label = format!("albedo 1, eta {eta}, {boundary:?}");
            let (p, se) = s.fraction(s.absorbed);
            assert!(p <= 3.0 * se, "{label}: absorbed {p} +- {se}");
            assert_eq!(s.absorbed, 0, "{label}");
            assert_eq!(s.capped, 0, "{label}: capped");
            assert_eq!(s.leaked, 0, "{label}: leaked");
            assert_eq!(s.transmitted, 0, "{label}: a sphere only reflects");
            assert_eq!(s.reflected + s.unscattered, s.paths, "{label}: {s:?}");
            // Sanity: ~exp(-10) of the paths cross the sphere unscattered
            // (plus Fresnel re-entries), so almost all are recorded exits.
            assert!(s.reflected as f64 > 0.99 * s.paths as f64, "{label}");
        }
    }
}

/// albedo = 0: every path dies at its first vertex (or leaves unscattered),
/// so nothing is ever recorded.
#[test]
fn nothing_exits_a_black_medium() {
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for eta in [1.0, 1.5] {
            for case in [
                Case::sphere(1.0, 5.0, 0.0, 0.3, eta),
                Case::slab(1.0, 2.0, 0.0, 0.0, eta),
            ] {
                let s = case.run(boundary, seed(12));
                let label = format!("{case:?} {boundary:?}");
                assert!(s.exits.is_empty(), "{label}: {} exits", s.exits.len());
                assert_eq!(s.reflected + s.transmitted, 0, "{label}");
                assert_eq!(s.absorbed + s.unscattered, s.paths, "{label}: {s:?}");
            }
        }
    }
}

// ---------------------------------------------------------------------------
// 2. Single scattering
// ---------------------------------------------------------------------------

/// A slab of optical depth tau at normal incidence, index matched: a path
/// scatters at least once with probability 1 - exp(-tau). With albedo 0 that is
/// the absorbed fraction, and 1 - unscattered. Tolerance: 3 standard errors of
/// the binomial fraction (the mesh start offset, ~5e-4 of the thickness,
/// biases it by ~tau * 5e-4, under 0.1 standard error here).
#[test]
fn single_scattering_probability_in_a_thin_slab() {
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for tau in [0.05, 0.2] {
            let case = Case {
                paths: 200_000,
                ..Case::slab(1.0, tau, 0.0, 0.0, 1.0)
            };
            let s = case.run(boundary, seed(21));
            let label = format!("tau {tau}, {boundary:?}");
            let (unscattered, se) = s.fraction(s.unscattered);
            let expected = 1.0 - (-tau).exp();
            let scattered = 1.0 - unscattered;
            assert!(
                (scattered - expected).abs() <= 3.0 * se,
                "{label}: scattered {scattered:.5} +- {se:.5}, want {expected:.5}"
            );
            assert_eq!(s.absorbed + s.unscattered, s.paths, "{label}");
            assert_eq!(s.leaked + s.capped, 0, "{label}");
        }
    }
}

// ---------------------------------------------------------------------------
// 3. Polynomial vs mesh boundary
// ---------------------------------------------------------------------------

/// Two independent runs (different seeds: with the same seed the walks would
/// consume identical random streams and agree far better than chance), one per
/// boundary. Fractions within 3 combined standard errors; exit-distance
/// distributions by two-sample KS at p > 1e-3.
fn compare_boundaries(case: &Case, base_seed: u64) {
    let poly = case.run(BoundaryKind::Poly, seed(base_seed));
    let mesh = case.run(BoundaryKind::Mesh, seed(base_seed + 500));
    let label = format!("{case:?}");
    for s in [&poly, &mesh] {
        assert_eq!(s.leaked, 0, "{label}: leaked");
    }
    for what in ["reflected", "transmitted"] {
        assert_fractions_agree(&poly, &mesh, what, &label);
    }
    // Exit groups: the slab's two faces separately (by the side of z = -T / 2
    // an exit lies on), the whole sphere at once.
    let (groups, half_depth): (&[&str], f64) = match case.geo {
        Geo::Slab { thickness } => (&["reflected", "transmitted"], -0.5 * thickness),
        Geo::Sphere { .. } => (&["all"], f64::NEG_INFINITY),
    };
    for &name in groups {
        let keep = |e: &ExitRecord| match name {
            "reflected" => e.position.z > half_depth,
            "transmitted" => e.position.z <= half_depth,
            _ => true,
        };
        let a = exit_distances(&poly, keep);
        let b = exit_distances(&mesh, keep);
        if a.len() < 100 || b.len() < 100 {
            continue;
        }
        let (d, p) = ks_two_sample(&a, &b);
        eprintln!(
            "{label}: {name} exits {} vs {}: KS D = {d:.4}, p = {p:.3}",
            a.len(),
            b.len()
        );
        assert!(
            p > 1e-3,
            "{label}: {name} exit distances differ: n = {} / {}, D = {d}, p = {p}",
            a.len(),
            b.len()
        );
    }
}

#[test]
fn poly_and_mesh_agree_on_a_sphere() {
    let cases = [
        Case {
            paths: 60_000,
            ..Case::sphere(1.0, 5.0, 0.9, 0.0, 1.0)
        },
        Case {
            paths: 40_000,
            ..Case::sphere(1.0, 10.0, 0.999, 0.9, 1.5)
        },
        Case {
            paths: 60_000,
            theta: 0.7,
            ..Case::sphere(1.0, 5.0, 0.99, 0.5, 1.5)
        },
        Case {
            paths: 30_000,
            uniform: true,
            ..Case::sphere(1.0, 5.0, 0.95, 0.3, 1.5)
        },
    ];
    for (k, case) in cases.iter().enumerate() {
        compare_boundaries(case, 31 + k as u64);
    }
}

/// A mean free path of 1e-4 R: the mesh walk's offset from the surface is a
/// share of the mean free path, not of the mesh, where f32 allows (with 1e-5 of
/// the mesh it reflected 9% less here). Past what f32 resolves, it refuses.
#[test]
fn poly_and_mesh_agree_on_a_dense_sphere() {
    let case = Case {
        paths: 20_000,
        resolution: 16,
        ..Case::sphere(1.0, 9e3, 0.9, 0.0, 1.0)
    };
    let poly = case.run(BoundaryKind::Poly, seed(61));
    let mesh = case.run(BoundaryKind::Mesh, seed(62));
    assert_eq!(mesh.leaked, 0);
    assert_fractions_agree(&poly, &mesh, "reflected", &format!("{case:?}"));
    let too_dense = Case { sigma_t: 2e4, ..case };
    let err = run(&too_dense.config(BoundaryKind::Mesh, 1)).unwrap_err().to_string();
    assert!(err.contains("f32 geometry resolves"), "{err}");
}

/// The exact shapes' walk runs in units of sigma_n from the entry, so its
/// answer cannot depend on how many mean free paths the shape spans once
/// that is far beyond the walk's reach (a half-space): sigma_t R from 1e4 to
/// 1e12 gives the same reflected fraction within 3 combined standard errors.
/// A start offset of 1e-9 world units made it 0.23 instead of 0.41 at 1e9.
#[test]
fn the_exact_walk_does_not_drift_with_density() {
    for (k, base) in [
        Case::sphere(1.0, 1e4, 0.9, 0.0, 1.0),
        // Entries all over the lit half, each moved onto the sphere from its tessellation.
        Case {
            uniform: true,
            ..Case::sphere(1.0, 1e4, 0.9, 0.0, 1.5)
        },
        Case::slab(1.0, 1e4, 0.9, 0.5, 1.5),
    ]
    .into_iter()
    .enumerate()
    {
        let reference = Case { paths: 20_000, ..base }.run(BoundaryKind::Poly, seed(71 + 2 * k as u64));
        let (p0, s0) = reference.fraction(reference.reflected);
        for sigma_t in [1e9, 1e12] {
            let dense = Case {
                sigma_t,
                paths: 20_000,
                ..base
            }
            .run(BoundaryKind::Poly, seed(72 + 2 * k as u64));
            assert_eq!(dense.leaked, 0);
            let (p, s) = dense.fraction(dense.reflected);
            let se = (s0 * s0 + s * s).sqrt();
            assert!(
                (p - p0).abs() <= 3.0 * se,
                "{base:?} at sigma_t {sigma_t}: reflected {p:.4} against {p0:.4} at 1e4 ({:.1} standard errors)",
                (p - p0).abs() / se
            );
        }
    }
}

#[test]
fn poly_and_mesh_agree_on_a_slab() {
    let cases = [
        Case {
            paths: 60_000,
            ..Case::slab(1.0, 4.0, 0.9, 0.0, 1.0)
        },
        Case {
            paths: 40_000,
            ..Case::slab(1.0, 10.0, 0.999, 0.9, 1.5)
        },
        Case {
            paths: 60_000,
            theta: 0.7,
            ..Case::slab(0.5, 6.0, 0.99, 0.5, 1.5)
        },
    ];
    for (k, case) in cases.iter().enumerate() {
        compare_boundaries(case, 41 + k as u64);
    }
}

// ---------------------------------------------------------------------------
// 4. Grazing incidence and strong total internal reflection
// ---------------------------------------------------------------------------

/// 85 degrees incidence, eta = 1.5: the refracted ray runs at 41.6 degrees,
/// just inside the 41.8 degree critical angle, so most boundary hits reflect.
/// No NaN, no leak, every path accounted for, and capped paths rare: with
/// sigma_t R = 5 and albedo 0.99 a path makes ~10^2 vertices, so reaching
/// 10^4 (or 10^4 internal reflections) should essentially never happen; the
/// bound is 1e-3 of the paths.
#[test]
fn grazing_incidence_with_total_internal_reflection() {
    let theta = 85f64.to_radians();
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for uniform in [false, true] {
            for base in [
                Case::sphere(1.0, 5.0, 0.99, 0.5, 1.5),
                Case::slab(1.0, 5.0, 0.99, 0.5, 1.5),
            ] {
                let case = Case {
                    theta,
                    uniform,
                    paths: 8_000,
                    ..base
                };
                let s = case.run(boundary, seed(51));
                let label = format!("{case:?} {boundary:?}");
                for e in &s.exits {
                    assert!(
                        e.position.is_finite() && e.direction.is_finite() && e.entry.is_finite(),
                        "{label}: non-finite exit {e:?}"
                    );
                    assert!(
                        (e.direction.length() - 1.0).abs() < 1e-9,
                        "{label}: exit direction not unit: {e:?}"
                    );
                }
                assert_eq!(s.leaked, 0, "{label}: leaked {s:?}");
                assert!(
                    (s.capped as f64) < 1e-3 * s.paths as f64,
                    "{label}: capped {} of {}",
                    s.capped,
                    s.paths
                );
                assert!(s.paths > 0, "{label}: every entry rejected");
            }
        }
    }
}

// ---------------------------------------------------------------------------
// 5. Exits lie on the surface and leave outward
// ---------------------------------------------------------------------------

#[test]
fn mesh_sphere_exits_are_on_the_surface_and_outward() {
    let radius = 1.0;
    let centre = DVec3::new(0.0, 0.0, -radius);
    let mesh = sphere_mesh(radius, SPHERE_RESOLUTION);
    let bvh = Bvh::new(&mesh);
    // Inscribed mesh: |p - c| in [R - sagitta, R], plus f32 vertex and
    // ray-parameter error (~1e-7 at coordinates <= 2), covered by 1e-6.
    let depth = sphere_sagitta_bound(radius, SPHERE_RESOLUTION);
    assert!(depth < 1e-3 * radius, "tessellation too coarse for 1e-3 R");
    for (eta, theta, uniform) in [(1.0, 0.0, false), (1.5, 0.7, false), (1.5, 0.3, true)] {
        let case = Case {
            theta,
            uniform,
            paths: 10_000,
            ..Case::sphere(radius, 5.0, 0.95, 0.3, eta)
        };
        let s = case.run(BoundaryKind::Mesh, seed(61));
        let label = format!("{case:?}");
        assert!(s.exits.len() > 1000, "{label}: few exits");
        let mut deepest = 0.0f64;
        for e in &s.exits {
            let r = (e.position - centre).length();
            deepest = deepest.max(radius - r);
            assert!(
                r <= radius + 1e-6 && r >= radius - depth - 1e-6,
                "{label}: exit at |p - c| = {r}, allowed [{}, {}]",
                radius - depth - 1e-6,
                radius + 1e-6
            );
            // The face the exit lies on: the one the ray from the centre
            // through the exit point meets there.
            let radial = (e.position - centre) / r;
            let hit = bvh
                .closest_hit(centre.as_vec3(), radial.as_vec3(), 0.0, f32::INFINITY)
                .expect("a ray from the centre meets the sphere");
            assert!(
                (hit.point.as_dvec3() - e.position).length() < 1e-5,
                "{label}: no face at the exit point {e:?}"
            );
            let normal = mesh.face_normal(hit.face as usize).as_dvec3();
            assert!(
                e.direction.dot(normal) > 0.0,
                "{label}: exit direction {} . face normal {normal} <= 0",
                e.direction
            );
        }
        eprintln!("{label}: deepest exit {deepest:.2e} below R (bound {depth:.2e})");
    }
}

#[test]
fn poly_exits_are_on_the_surface_and_outward() {
    // Slab: exactly on z = 0 or z = -T (root tolerance 1e-12), leaving upward
    // or downward; exits of the mesh slab to 1e-5 (f32 rays at coordinates
    // up to 50 T), except through the sides.
    let thickness = 0.7;
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for (eta, theta) in [(1.0, 0.0), (1.5, 0.7)] {
            let case = Case {
                theta,
                paths: 10_000,
                ..Case::slab(thickness, 4.0, 0.95, 0.3, eta)
            };
            let s = case.run(boundary, seed(62));
            let label = format!("{case:?} {boundary:?}");
            let tolerance = match boundary {
                BoundaryKind::Poly => 1e-6,
                BoundaryKind::Mesh => 1e-5,
            };
            assert!(s.reflected > 100 && s.transmitted > 100, "{label}: {s:?}");
            let mut sides = 0;
            for e in &s.exits {
                let z = e.position.z;
                if z.abs() <= tolerance {
                    assert!(e.direction.z > 0.0, "{label}: top exit going down {e:?}");
                } else if (z + thickness).abs() <= tolerance {
                    assert!(e.direction.z < 0.0, "{label}: bottom exit going up {e:?}");
                } else {
                    assert_eq!(boundary, BoundaryKind::Mesh, "{label}: exit off the slab {e:?}");
                    sides += 1;
                }
            }
            assert_eq!(sides, s.side_exits, "{label}: side exits");
        }
    }
    // Sphere, exact quadric: |p - c| = R to 1e-9 and d . (p - c) > 0.
    let radius = 1.3;
    let centre = DVec3::new(0.0, 0.0, -radius);
    for (eta, theta, uniform) in [(1.0, 0.0, false), (1.5, 0.7, false), (1.5, 0.3, true)] {
        let case = Case {
            theta,
            uniform,
            paths: 10_000,
            ..Case::sphere(radius, 5.0, 0.95, 0.3, eta)
        };
        let s = case.run(BoundaryKind::Poly, seed(63));
        let label = format!("{case:?}");
        assert!(s.exits.len() > 1000, "{label}: few exits");
        for e in &s.exits {
            let r = (e.position - centre).length();
            assert!((r - radius).abs() < 1e-9 * radius, "{label}: |p - c| = {r}");
            assert!(
                e.direction.dot(e.position - centre) > 0.0,
                "{label}: exit going inward {e:?}"
            );
        }
    }
}

// ---------------------------------------------------------------------------
// 6. Determinism
// ---------------------------------------------------------------------------

fn assert_same_stats(a: &TraceStats, b: &TraceStats, label: &str) {
    let counts = |s: &TraceStats| {
        [
            s.paths,
            s.reflected,
            s.transmitted,
            s.absorbed,
            s.unscattered,
            s.capped,
            s.leaked,
            s.side_exits,
            s.rejected_entries,
        ]
    };
    assert_eq!(counts(a), counts(b), "{label}: counts");
    assert_eq!(a.bounces, b.bounces, "{label}: bounces");
    assert_eq!(a.exits.len(), b.exits.len(), "{label}: exits");
    for (x, y) in a.exits.iter().zip(&b.exits) {
        assert!(
            x.entry == y.entry && x.position == y.position && x.direction == y.direction && x.bounces == y.bounces,
            "{label}: exits differ: {x:?} vs {y:?}"
        );
    }
}

#[test]
fn runs_are_deterministic_and_independent_of_threads() {
    // 5000 paths: four full chunks of 1024 and a partial one.
    for boundary in [BoundaryKind::Poly, BoundaryKind::Mesh] {
        for case in [
            Case {
                paths: 5_000,
                uniform: true,
                ..Case::sphere(1.0, 5.0, 0.95, 0.5, 1.5)
            },
            Case {
                paths: 5_000,
                theta: 0.5,
                ..Case::slab(1.0, 5.0, 0.95, 0.5, 1.5)
            },
        ] {
            let label = format!("{case:?} {boundary:?}");
            let config = case.config(boundary, seed(71));
            let first = run(&config).expect("run");
            let second = run(&config).expect("run");
            assert_same_stats(&first, &second, &label);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("1-thread pool");
            let single = pool.install(|| run(&config)).expect("run");
            assert_same_stats(&first, &single, &format!("{label}, 1 thread"));
            // A different seed gives a different sample.
            let other = run(&case.config(boundary, seed(72))).expect("run");
            assert!(
                other.exits.len() != first.exits.len()
                    || other
                        .exits
                        .iter()
                        .zip(&first.exits)
                        .any(|(x, y)| x.position != y.position),
                "{label}: the seed changes nothing"
            );
        }
    }
}

// ---------------------------------------------------------------------------
// 7. PolyBoundary: rays on and tangent to the surface
// ---------------------------------------------------------------------------

/// A path started exactly on P = 0 (the entry point of the polynomial
/// tracer: the descriptor has c_1 = 0, so P(0) = 0) going inside is inside
/// the medium for any t > 0, and must not be reported as leaked.
#[test]
fn poly_walk_from_exactly_on_the_surface_does_not_leak() {
    let medium = WalkMedium::new(5.0, 0.9, 0.3, 1.5).expect("medium");
    let mut rng = Pcg64Mcg::seed_from_u64(seed(81));
    for (name, poly) in [("slab", slab_poly(1.0)), ("sphere", sphere_poly(1.0))] {
        let boundary = PolyBoundary { poly };
        assert_eq!(poly.eval(DVec3::ZERO), 0.0, "{name}: start on P = 0");
        for direction in [
            -DVec3::Z,
            DVec3::new(0.6, 0.0, -0.8),
            DVec3::new(-0.3, 0.2, -1.0).normalize(),
        ] {
            let mut leaked = 0;
            for _ in 0..200 {
                let outcome = trace_path(&boundary, &medium, DVec3::ZERO, direction, &mut rng);
                leaked += usize::from(outcome == PathOutcome::Leaked);
            }
            assert_eq!(
                leaked, 0,
                "{name}: {leaked} of 200 paths from P = 0 along {direction} leaked"
            );
        }
    }
}

/// Rays inside the sphere quadric tangent or nearly tangent to the surface:
/// the crossing is the far end of the chord, never the start (t ~ 0).
#[test]
fn tangent_rays_in_a_sphere_polynomial_do_not_self_intersect() {
    let radius = 1.0;
    let centre = DVec3::new(0.0, 0.0, -radius);
    let boundary = PolyBoundary {
        poly: sphere_poly(radius),
    };
    // Exactly tangent direction from just below the top: chord half-length
    // sqrt(2 R delta - delta^2). Tolerance: the root to 1e-12 (bisection) plus
    // the f64 error of P near the surface (~1e-16 / |grad P| . d) in t.
    for delta in [1e-12, 1e-9, 1e-6, 1e-3] {
        let origin = DVec3::new(0.0, 0.0, -delta);
        assert!(boundary.poly.eval(origin) < 0.0, "start inside");
        let chord = (2.0 * radius * delta - delta * delta).sqrt();
        match boundary.exit(origin, DVec3::X, 10.0) {
            Flight::Crossing(hit) => assert!(
                (hit.t - chord).abs() < 1e-6 * chord + 1e-10,
                "delta {delta}: crossing at t = {}, chord {chord}",
                hit.t
            ),
            other => panic!("delta {delta}: {other:?}, want a crossing at {chord}"),
        }
    }

    // Whispering gallery: a ray at cosine c to the normal reflects forever,
    // each chord 2 R c long, restarting from `hit.inside`. Tolerance per chord:
    // 1e-8 R absolute (the restart point sits ~1e-9 before the hit).
    for cos in [0.3f64, 1e-2, 1e-3, 1e-4, 1e-5] {
        // Enter at the top point heading along +x, tilted down by asin(cos).
        let sin = (1.0 - cos * cos).sqrt();
        let mut d = DVec3::new(sin, 0.0, -cos);
        let mut origin = DVec3::new(0.0, 0.0, -1e-9);
        // First chord from (almost) the top point: 2 R cos minus what the
        // tiny start depth removes; skip its check.
        let mut previous_cos: Option<f64> = None;
        for k in 0..2000 {
            let hit = match boundary.exit(origin, d, 100.0) {
                Flight::Crossing(hit) => hit,
                other => panic!("cos {cos}, reflection {k}: {other:?}"),
            };
            let r = (hit.point - centre).length();
            assert!((r - radius).abs() < 1e-9, "cos {cos}, reflection {k}: |p - c| = {r}");
            let c = d.dot(hit.normal);
            assert!(c > 0.0, "cos {cos}, reflection {k}: crossing from outside");
            if let Some(pc) = previous_cos {
                let chord = 2.0 * radius * pc;
                assert!(
                    (hit.t - chord).abs() < 1e-8 * radius,
                    "cos {cos}, reflection {k}: chord {} != 2 R cos = {chord}",
                    hit.t
                );
            }
            assert!(
                boundary.poly.eval(hit.inside) < 0.0,
                "cos {cos}, reflection {k}: restart point outside"
            );
            d = d - 2.0 * d.dot(hit.normal) * hit.normal;
            origin = hit.inside;
            previous_cos = Some(c);
        }
        let drift = previous_cos.unwrap() - cos;
        eprintln!("cos {cos}: after 2000 reflections cos drifted by {drift:.2e}");
    }
}

// ---------------------------------------------------------------------------
// 8. Cost of a run
// ---------------------------------------------------------------------------

/// Seconds taken by `f`, run on a 1-thread pool so that timings do not depend
/// on how many cores the other tests leave free.
fn single_threaded_seconds<T>(f: impl FnOnce() -> T + Send) -> f64
where
    T: Send,
{
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("1-thread pool");
    let start = std::time::Instant::now();
    std::hint::black_box(pool.install(f));
    start.elapsed().as_secs_f64()
}

/// What a run costs beyond its one-off set-up (mesh, BVH, sampler) is the
/// walks: per path it must stay within a small factor of `trace_path` itself
/// on the same boundary, whatever the mesh size. A 200k-triangle sphere makes
/// any per-path O(triangles) work (~1 ms) dwarf the walk (~5 us).
///
/// Tolerance (timing, so wide; each time the best of two runs): the N-path run
/// may take at most 1.5 times the 1-path run (set-up noise) plus 20 times the
/// direct walks plus 0.3 s. With ~1.7 ms of per-path overhead (4 ms on a
/// loaded 2-core machine) the 1000-path mesh run exceeds that by over 1 s.
#[test]
fn run_cost_per_path_does_not_grow_with_the_mesh() {
    use sss::volpath::MeshBoundary;
    let mesh = sphere_mesh(1.0, SPHERE_RESOLUTION);
    let bvh = Bvh::new(&mesh);
    let mesh_boundary = MeshBoundary::new(&mesh, &bvh, 5.0);
    let poly_boundary = PolyBoundary { poly: sphere_poly(1.0) };
    let walk = WalkMedium::new(5.0, 0.9, 0.3, 1.0).expect("medium");
    let mut failures = Vec::new();
    for (boundary, uniform, paths) in [(BoundaryKind::Mesh, false, 1000), (BoundaryKind::Poly, true, 500)] {
        let case = Case {
            uniform,
            paths,
            ..Case::sphere(1.0, 5.0, 0.9, 0.3, 1.0)
        };
        let label = format!("{boundary:?}, uniform {uniform}");
        let best_of_two = |case: Case| {
            let once = || single_threaded_seconds(|| run(&case.config(boundary, 91)).expect("run"));
            once().min(once())
        };
        let setup = best_of_two(Case { paths: 1, ..case });
        let full = best_of_two(case);
        let mut rng = Pcg64Mcg::seed_from_u64(93);
        let direct = single_threaded_seconds(|| {
            (0..paths)
                .map(|_| match boundary {
                    BoundaryKind::Mesh => trace_path(
                        &mesh_boundary,
                        &walk,
                        mesh_boundary.entry_point(DVec3::ZERO, DVec3::Z),
                        -DVec3::Z,
                        &mut rng,
                    ),
                    BoundaryKind::Poly => {
                        trace_path(&poly_boundary, &walk, DVec3::new(0.0, 0.0, -1e-9), -DVec3::Z, &mut rng)
                    }
                })
                .filter(|o| matches!(o, PathOutcome::Exit { .. }))
                .count()
        });
        eprintln!(
            "{label}: run of 1 path {setup:.3} s, of {paths} paths {full:.3} s; \
             {paths} walks alone {direct:.4} s"
        );
        if full >= 1.5 * setup + 20.0 * direct + 0.3 {
            failures.push(format!(
                "{label}: {paths} paths cost {:.3} s beyond the set-up, {:.2} ms per path, \
                 against {:.1} us per walk",
                full - setup,
                1e3 * (full - setup) / paths as f64,
                1e6 * direct / paths as f64
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A clearance grid changes which flights ask the BVH, never the walk: the
/// same outcomes, bit for bit, for paths in a dense torus with and without it.
#[test]
fn the_clearance_leaves_every_path_as_it_was() {
    use sss::geometry::Clearance;
    use sss::volpath::MeshBoundary;
    let mesh = Shape::Torus {
        major: 1.0,
        minor: 0.35,
    }
    .mesh(4)
    .unwrap();
    let bvh = Bvh::new(&mesh);
    let clearance = Clearance::new(&mesh);
    let medium = WalkMedium::new(100.0, 0.999, 0.5, 1.33).unwrap();
    let plain = MeshBoundary::new(&mesh, &bvh, medium.sigma_t);
    let cleared = MeshBoundary::new(&mesh, &bvh, medium.sigma_t).with_clearance(&clearance);
    // Entries on the outer equator, heading in.
    let start = plain.entry_point(DVec3::new(1.35, 0.0, 0.0), DVec3::X);
    let direction = sss::volpath::walk::enter(DVec3::new(-1.0, 0.3, 0.1).normalize(), DVec3::X, 1.33).unwrap();
    let (mut a, mut b) = (Pcg64Mcg::seed_from_u64(seed(41)), Pcg64Mcg::seed_from_u64(seed(41)));
    let mut exits = 0;
    for _ in 0..2000 {
        let x = trace_path(&plain, &medium, start, direction, &mut a);
        let y = trace_path(&cleared, &medium, start, direction, &mut b);
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
        exits += usize::from(matches!(x, PathOutcome::Exit { .. }));
    }
    assert!(exits > 1000, "{exits} exits");
}

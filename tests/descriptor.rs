//! The descriptor fit against shapes whose answer is known.

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use sss::descriptor::fit::{fit, FitOptions, PointCloud};
use sss::descriptor::{Cubic, N_COEFFS};

fn uniform_sphere_direction(rng: &mut Pcg64Mcg) -> DVec3 {
    let z: f64 = rng.random_range(-1.0..1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).sqrt();
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Oriented points on a sphere of radius `radius` at the density of Eq. 17.
fn sphere_cloud(radius: f64, sigma_n: f64, seed: u64) -> PointCloud {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let area = 4.0 * std::f64::consts::PI * radius * radius;
    let m = sss::descriptor::fit::point_count(area, sigma_n);
    let dirs: Vec<DVec3> = (0..m + 32).map(|_| uniform_sphere_direction(&mut rng)).collect();
    let global = dirs[m..].iter().map(|&d| (d * radius, d)).collect();
    PointCloud::from_points(
        dirs[..m].iter().map(|&d| d * radius).collect(),
        dirs[..m].to_vec(),
        global,
    )
}

/// Distance (in sigma_n) from q to the zero set of P along direction d, by Newton.
fn distance_to_zero_set(p: &Cubic, q: DVec3, d: DVec3) -> f64 {
    let mut t = 0.0;
    for _ in 0..50 {
        let x = q + d * t;
        let step = p.eval(x) / p.gradient(x).dot(d);
        t -= step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    t.abs()
}

#[test]
fn sphere_zero_set_and_normal() {
    for ratio in [2.0, 5.0, 10.0, 25.0, 50.0] {
        let sigma_n = 0.1;
        let radius = ratio * sigma_n;
        let cloud = sphere_cloud(radius, sigma_n, ratio as u64);
        let mut rng = Pcg64Mcg::seed_from_u64(99);
        for _ in 0..5 {
            let n = uniform_sphere_direction(&mut rng);
            let x = n * radius;
            let f = fit(&cloud, x, sigma_n, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
            let angle = f.poly.gradient(DVec3::ZERO).angle_between(n).to_degrees();
            assert!(angle < 1.0, "R/sigma_n = {ratio}: normal off by {angle} degrees");
            let mut worst: f64 = 0.0;
            for _ in 0..200 {
                // A point on the sphere within 1 sigma_n of x.
                let q = loop {
                    let q = uniform_sphere_direction(&mut rng) * radius;
                    if (q - x).length() <= sigma_n {
                        break q;
                    }
                };
                let local = (q - x) / sigma_n;
                worst = worst.max(distance_to_zero_set(&f.poly, local, q.normalize()));
            }
            assert!(
                worst < 5e-3,
                "R/sigma_n = {ratio}: zero set {worst} sigma_n from the sphere"
            );
        }
    }
}

/// The model's surface steps are damped Newton steps: on the unit sphere
/// P = |x|^2 - 1 they pull points in from outside and out from inside, never
/// further than max_step per step, and stay put on the surface.
#[test]
fn toward_zero_pulls_points_onto_the_unit_sphere() {
    let mut c = [0.0; N_COEFFS];
    c[0] = -1.0;
    for k in [4, 7, 9] {
        c[k] = 1.0; // x^2, y^2, z^2
    }
    let sphere = Cubic(c);
    let mut rng = Pcg64Mcg::seed_from_u64(11);
    for _ in 0..200 {
        let d = uniform_sphere_direction(&mut rng);
        let r: f64 = rng.random_range(0.3..4.0);
        let p = d * r;
        let q = sphere.toward_zero(p, 6, 1e-3, 1.0);
        assert!((q.length() - 1.0).abs() < 1e-3, "r {r}: ended at radius {}", q.length());
        assert!(q.normalize().dot(d) > 1.0 - 1e-9, "left the radial line");
        let one = sphere.toward_zero(p, 1, 1e-3, 0.5);
        assert!((one - p).length() <= 0.5 + 1e-12, "step longer than max_step");
        assert!(
            (one.length() - 1.0).abs() < (r - 1.0).abs() + 1e-12,
            "step away from the surface"
        );
    }
    let on = DVec3::new(0.0, 0.6, 0.8);
    assert!((sphere.toward_zero(on, 3, 0.1, 1.0) - on).length() < 1e-12);
    assert_eq!(
        sphere.toward_zero(DVec3::new(3.0, 1.0, 2.0), 0, 0.1, 1.0),
        DVec3::new(3.0, 1.0, 2.0)
    );
}

/// A flat square: P is linear (nonlinear coefficients below 1e-6) with grad P = n.
#[test]
fn plane_is_linear() {
    let s = 50.0f32;
    let positions = vec![
        glam::Vec3::new(-s, -s, 0.0),
        glam::Vec3::new(s, -s, 0.0),
        glam::Vec3::new(s, s, 0.0),
        glam::Vec3::new(-s, s, 0.0),
    ];
    let mesh = sss::geometry::TriangleMesh::new("plane", positions, vec![[0, 1, 2], [0, 2, 3]], None).unwrap();
    let sigma_n = 1.0;
    let cloud = PointCloud::sample(&mesh, sigma_n, 3).unwrap();
    for x in [DVec3::ZERO, DVec3::new(10.0, -7.0, 0.0)] {
        let f = fit(&cloud, x, sigma_n, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
        let nonlinear = f.poly.0[4..].iter().fold(0.0f64, |m, c| m.max(c.abs()));
        assert!(nonlinear < 1e-6, "nonlinear coefficient {nonlinear}");
        assert!((DVec3::new(f.poly.0[1], f.poly.0[2], f.poly.0[3]) - DVec3::Z).length() < 1e-6);
    }
}

/// Oriented points on the faces of an axis-aligned box of half extents `h`.
fn box_cloud(h: DVec3, sigma_n: f64, seed: u64) -> PointCloud {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let faces = [h.y * h.z, h.x * h.z, h.x * h.y];
    let area = 8.0 * (faces[0] + faces[1] + faces[2]);
    let mut draw = || {
        let mut u = rng.random::<f64>() * area / 4.0;
        let mut f = 0;
        while f < 5 && u > faces[f / 2] {
            u -= faces[f / 2];
            f += 1;
        }
        let axis = f / 2;
        let sign = if f % 2 == 0 { 1.0 } else { -1.0 };
        let mut p = DVec3::ZERO;
        let mut n = DVec3::ZERO;
        p[axis] = sign * h[axis];
        n[axis] = sign;
        for k in [1, 2] {
            let a = (axis + k) % 3;
            p[a] = rng.random_range(-1.0..1.0) * h[a];
        }
        (p, n)
    };
    let global = (0..32).map(|_| draw()).collect();
    let m = sss::descriptor::fit::point_count(area, sigma_n);
    let (points, normals) = (0..m).map(|_| draw()).unzip();
    PointCloud::from_points(points, normals, global)
}

/// A slab one sigma_n thick: the fit sees both faces, so P changes sign twice
/// along the normal (outside above, inside, outside below).
#[test]
fn thin_slab_shows_both_faces() {
    let cloud = box_cloud(DVec3::new(20.0, 20.0, 0.5), 1.0, 5);
    let f = fit(
        &cloud,
        DVec3::new(0.3, -0.2, 0.5),
        1.0,
        DMat3::IDENTITY,
        &FitOptions::PAPER,
    )
    .unwrap();
    // Half-step offsets keep the samples off the exact root at z = 0.
    let samples: Vec<f64> = (-20..20)
        .map(|i| f.poly.eval(DVec3::new(0.0, 0.0, (i as f64 + 0.5) * 0.1)))
        .collect();
    let changes = samples.windows(2).filter(|w| w[0].signum() != w[1].signum()).count();
    assert_eq!(changes, 2, "{samples:?}");
    // The second root is the bottom face, one sigma_n below.
    let bottom = distance_to_zero_set(&f.poly, DVec3::new(0.0, 0.0, -0.9), DVec3::Z);
    assert!((bottom - 0.1).abs() < 0.02, "bottom face at {bottom}");
}

fn random_rotation(rng: &mut Pcg64Mcg) -> DMat3 {
    DMat3::from_axis_angle(
        uniform_sphere_direction(rng),
        rng.random_range(0.0..std::f64::consts::TAU),
    )
}

/// Fitting a rigidly moved copy of the same point set, then rotating the
/// coefficients back, reproduces the original fit to 1e-4.
#[test]
fn fit_is_invariant_under_rigid_motion() {
    let mut rng = Pcg64Mcg::seed_from_u64(11);
    let cloud = box_cloud(DVec3::new(2.0, 1.5, 1.0), 0.5, 13);
    for _ in 0..10 {
        let rotation = random_rotation(&mut rng);
        let translation = DVec3::new(rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0), 7.0);
        let moved = cloud.transformed(rotation, translation);
        let x = DVec3::new(rng.random_range(-1.9..1.9), 1.5, rng.random_range(-0.9..0.9));
        let original = fit(&cloud, x, 0.5, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
        let x_moved = rotation * x + translation;
        let world = fit(&moved, x_moved, 0.5, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
        let back = world.poly.rotated(rotation);
        // Fitting the moved cloud directly in the original frame is the same.
        let framed = fit(&moved, x_moved, 0.5, rotation.transpose(), &FitOptions::PAPER).unwrap();
        for k in 0..20 {
            assert!(
                (back.0[k] - original.poly.0[k]).abs() < 1e-4,
                "c{k}: {} vs {}",
                back.0[k],
                original.poly.0[k]
            );
            assert!((framed.poly.0[k] - original.poly.0[k]).abs() < 1e-4);
        }
    }
}

/// Near-degenerate neighbourhoods give finite fits with the sparsity reported;
/// a non-finite centre is an error, never NaN.
#[test]
fn degenerate_neighbourhoods_stay_finite() {
    let finite = |p: &Cubic| p.0.iter().all(|c| c.is_finite());
    // Five points in the kernel.
    let few: Vec<DVec3> = (0..5)
        .map(|i| DVec3::new(i as f64 * 0.3, 0.1 * i as f64, 0.0))
        .collect();
    let cloud = PointCloud::from_points(few, vec![DVec3::Z; 5], vec![(DVec3::new(30.0, 0.0, 0.0), DVec3::X); 32]);
    let f = fit(&cloud, DVec3::ZERO, 1.0, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
    assert_eq!(f.kernel_points, 5);
    assert!(finite(&f.poly) && f.pivot_ratio.is_finite());
    // No point at all in the kernel: the plane of the nearest point's normal
    // (the regularisers alone would leave no gradient at the centre).
    let f = fit(
        &cloud,
        DVec3::new(0.0, 0.0, 100.0),
        1.0,
        DMat3::IDENTITY,
        &FitOptions::PAPER,
    )
    .unwrap();
    assert_eq!(f.kernel_points, 0);
    assert_eq!(f.poly, Cubic::plane(DVec3::Z));
    // Collinear points (coplanar in every plane through the line).
    let line: Vec<DVec3> = (0..100).map(|i| DVec3::new(i as f64 * 0.02 - 1.0, 0.0, 0.0)).collect();
    let cloud = PointCloud::from_points(line, vec![DVec3::Z; 100], vec![]);
    let f = fit(&cloud, DVec3::ZERO, 1.0, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
    assert!(finite(&f.poly));
    assert!((f.poly.gradient(DVec3::ZERO) - DVec3::Z).length() < 1e-3);
    // Huge and tiny kernels against a unit sphere.
    for sigma_n in [1e4, 1e-3] {
        let cloud = sphere_cloud(1.0, sigma_n, 1);
        let f = fit(&cloud, DVec3::Z, sigma_n, DMat3::IDENTITY, &FitOptions::PAPER).unwrap();
        assert!(finite(&f.poly), "sigma_n = {sigma_n}");
        assert!(
            f.poly.gradient(DVec3::ZERO).normalize().dot(DVec3::Z) > 0.99,
            "sigma_n = {sigma_n}: gradient {} from {} kernel points",
            f.poly.gradient(DVec3::ZERO),
            f.kernel_points
        );
    }
    let cloud = sphere_cloud(1.0, 0.1, 1);
    assert!(fit(&cloud, DVec3::NAN, 0.1, DMat3::IDENTITY, &FitOptions::PAPER).is_err());
    assert!(PointCloud::sample(&unit_square(), 0.0, 1).is_err());
    assert!(PointCloud::sample(&unit_square(), f64::NAN, 1).is_err());
}

fn unit_square() -> sss::geometry::TriangleMesh {
    use glam::Vec3;
    let p = vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y];
    sss::geometry::TriangleMesh::new("square", p, vec![[0, 1, 2], [0, 2, 3]], None).unwrap()
}

/// The same sphere check through the whole mesh path: a tessellated procedural
/// sphere, the Eq. 17 point sampling and the renderer's entry fits, at random
/// surface points.
#[test]
fn tessellated_sphere_through_entry_fits() {
    use sss::descriptor::EntryFits;
    use sss::geometry::{procedural::Shape, SurfaceSampler};
    let radius = 1.0f32;
    let mesh = Shape::Sphere { radius }.mesh(64).unwrap();
    let sampler = SurfaceSampler::new(&mesh);
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    for ratio in [2.0, 10.0, 50.0] {
        let sigma_n = f64::from(radius) / ratio;
        let descriptors = EntryFits::new(&mesh, sigma_n, &FitOptions::PAPER, 1).unwrap();
        for _ in 0..20 {
            let s = sampler.sample(&mesh, [rng.random(), rng.random(), rng.random()]);
            let normal = mesh.face_normal(s.face as usize).as_dvec3();
            let poly = descriptors.at(&[(s.position.as_dvec3(), normal)]).unwrap()[0];
            let x = s.position.as_dvec3();
            let angle = poly.gradient(DVec3::ZERO).angle_between(x.normalize()).to_degrees();
            assert!(angle < 1.0, "R/sigma_n = {ratio}: normal off by {angle} degrees");
            for _ in 0..20 {
                let q = loop {
                    let q = uniform_sphere_direction(&mut rng) * f64::from(radius);
                    if (q - x).length() <= sigma_n {
                        break q;
                    }
                };
                let d = distance_to_zero_set(&poly, (q - x) / sigma_n, q.normalize());
                assert!(d < 5e-3, "R/sigma_n = {ratio}: zero set {d} sigma_n from the sphere");
            }
        }
    }
}

/// A kernel so small against the mesh that the capped cloud leaves it with
/// fewer points than coefficients: each vertex gets the plane of its normal
/// (the regularisers alone gave gradients from 0.1 to 1.4 long on this sphere
/// at sigma_t 1e3), and the stats say why.
#[test]
fn kernels_the_capped_cloud_cannot_fill_give_planes() {
    use sss::descriptor::VertexDescriptors;
    use sss::geometry::procedural::Shape;
    let mesh = Shape::Sphere { radius: 1.0 }.mesh(8).unwrap();
    let sparse = VertexDescriptors::precompute(&mesh, 1e-5, &FitOptions::PAPER, 3).unwrap();
    assert_eq!(sparse.stats.sparse_fits, mesh.positions.len());
    for (c, n) in sparse.coeffs.iter().zip(&mesh.normals) {
        let poly = Cubic(c.map(f64::from));
        assert!((poly.gradient(DVec3::ZERO) - n.as_dvec3()).length() < 1e-6);
        assert!(c[4..].iter().all(|&c| c == 0.0));
    }
    let warnings = sparse.stats.warnings();
    assert!(
        warnings.len() == 1 && warnings[0].contains("capped") && warnings[0].contains("planes"),
        "{warnings:?}"
    );
    let dense = VertexDescriptors::precompute(&mesh, 0.1, &FitOptions::PAPER, 3).unwrap();
    assert_eq!((dense.stats.sparse_fits, dense.stats.warnings()), (0, vec![]));
    // A kernel wider than the whole sphere (2 across): said, since every fit is of all of it.
    let wide = VertexDescriptors::precompute(&mesh, 4.0, &FitOptions::PAPER, 3).unwrap();
    let warnings = wide.stats.warnings();
    assert!(
        warnings.len() == 1 && warnings[0].contains("5.000e-1 sigma_n across"),
        "{warnings:?}"
    );
}

/// The shared test meshes: `open/` ones are reported open, `train/` and `eval/` closed.
#[test]
fn shared_meshes_watertightness() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes");
    if !root.exists() {
        eprintln!("{} not present: nothing to check", root.display());
        return;
    }
    let mut checked = 0;
    for (folder, closed) in [("train", true), ("eval", true), ("open", false)] {
        for entry in std::fs::read_dir(root.join(folder)).unwrap() {
            let path = entry.unwrap().path();
            let mesh = sss::geometry::load::load_mesh(&path).unwrap();
            let result = mesh.require_closed();
            assert_eq!(result.is_ok(), closed, "{}: {:?}", path.display(), mesh.topology());
            if let Err(e) = result {
                let message = e.to_string();
                assert!(
                    message.contains("boundary edges") && message.contains(&*path.to_string_lossy()),
                    "{message}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 9);
}

/// Needle triangles (aspect ratio 1e5) and kernels far larger or smaller than
/// the mesh: the precompute finishes with finite coefficients at every vertex.
#[test]
fn needles_and_extreme_kernels_stay_finite() {
    use glam::Vec3;
    use sss::descriptor::VertexDescriptors;
    // A tetrahedron-like spike: a unit triangle base and an apex 1e5 away.
    let p = vec![
        Vec3::ZERO,
        Vec3::new(1e-5, 0.0, 0.0),
        Vec3::new(0.0, 1e-5, 0.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let i = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    let needle = sss::geometry::TriangleMesh::new("needle", p, i, None).unwrap();
    assert!(needle.topology().is_closed());
    for sigma_n in [1e-7, 1e-3, 0.1, 1e3] {
        let d = VertexDescriptors::precompute(&needle, sigma_n, &FitOptions::PAPER, 2).unwrap();
        assert!(d.coeffs.iter().flatten().all(|c| c.is_finite()), "sigma_n = {sigma_n}");
        let quality = d.stats.quality.expect("the per-vertex precompute measures its fits");
        assert!(quality.mean_abs_value.is_finite() && quality.mean_normal_angle.is_finite());
    }
}

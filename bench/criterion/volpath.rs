//! Paths per second of one random walk (`sss::volpath::trace_path`), single
//! threaded, inside the exact polynomial and the triangle-mesh boundary of a
//! sphere (radius 1, sigma_t = 5: 10 mean free paths across) and a slab
//! (thickness 1, sigma_t = 10), at albedo 0.9 / 0.999 and g = 0 / 0.9, normal
//! incidence, relative index of refraction eta = 1.5. The mesh boundary runs
//! with and without its [`Clearance`] (the same paths, fewer ray queries).
//!
//! `cargo bench --bench volpath`. Each iteration traces a fixed batch of
//! [`BATCH`] paths from a seeded Pcg64Mcg (reseeded per iteration, so every
//! iteration does the same work); throughput is reported in paths.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::{Affine3A, DVec3, Vec3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use sss::descriptor::Cubic;
use sss::geometry::procedural::Shape;
use sss::geometry::{Bvh, Clearance, TriangleMesh};
use sss::volpath::walk::enter;
use sss::volpath::{trace_path, Boundary, MeshBoundary, PathOutcome, PolyBoundary, WalkMedium};

/// Paths per iteration.
const BATCH: usize = 2000;

const ETA: f64 = 1.5;

/// Sphere mesh tessellation (8 * 64 segments per great circle, ~200k triangles),
/// as in tests/volpath.rs.
const SPHERE_RESOLUTION: u32 = 64;

struct Geometry {
    name: &'static str,
    sigma_t: f64,
    poly: Cubic,
    mesh: TriangleMesh,
}

fn geometries() -> Vec<Geometry> {
    let radius = 1.0f64;
    let mut sphere = [0.0; 20];
    sphere[3] = 1.0;
    for k in [4, 7, 9] {
        sphere[k] = 0.5 / radius;
    }
    let sphere_mesh = Shape::Sphere { radius: radius as f32 }
        .mesh(SPHERE_RESOLUTION)
        .expect("sphere mesh")
        .transformed(Affine3A::from_translation(Vec3::new(0.0, 0.0, -radius as f32)));
    let thickness = 1.0f64;
    let mut slab = [0.0; 20];
    slab[3] = 1.0;
    slab[9] = 1.0 / thickness;
    let slab_mesh = Shape::Slab {
        thickness: thickness as f32,
        half_width: (sss::eval::trace::SLAB_HALF_WIDTH * thickness) as f32,
    }
    .mesh(8)
    .expect("slab mesh");
    vec![
        Geometry {
            name: "sphere",
            sigma_t: 5.0,
            poly: Cubic(sphere),
            mesh: sphere_mesh,
        },
        Geometry {
            name: "slab",
            sigma_t: 10.0,
            poly: Cubic(slab),
            mesh: slab_mesh,
        },
    ]
}

/// Traces one batch and returns a checksum of the outcomes so nothing is
/// optimised away.
fn batch<B: Boundary>(boundary: &B, medium: &WalkMedium, start: DVec3, direction: DVec3) -> u64 {
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut sum = 0u64;
    for _ in 0..BATCH {
        sum += match trace_path(boundary, medium, start, direction, &mut rng) {
            PathOutcome::Exit { bounces, .. } => u64::from(bounces),
            PathOutcome::Absorbed { bounces } => u64::from(bounces) << 20,
            _ => 1 << 40,
        };
    }
    sum
}

fn random_walk(c: &mut Criterion) {
    let direction = enter(-DVec3::Z, DVec3::Z, ETA).expect("normal incidence");
    for geometry in geometries() {
        let bvh = Bvh::new(&geometry.mesh);
        let clearance = Clearance::new(&geometry.mesh);
        let mesh_boundary = MeshBoundary::new(&geometry.mesh, &bvh, geometry.sigma_t);
        let cleared = MeshBoundary::new(&geometry.mesh, &bvh, geometry.sigma_t).with_clearance(&clearance);
        let poly_boundary = PolyBoundary { poly: geometry.poly };
        let mut group = c.benchmark_group(format!("trace_path_{}", geometry.name));
        group.sample_size(10);
        group.warm_up_time(std::time::Duration::from_millis(500));
        group.measurement_time(std::time::Duration::from_secs(2));
        group.throughput(Throughput::Elements(BATCH as u64));
        for albedo in [0.9, 0.999] {
            for g in [0.0, 0.9] {
                let medium = WalkMedium::new(geometry.sigma_t, albedo, g, ETA).expect("medium");
                let parameter = format!("albedo={albedo}/g={g}");
                group.bench_with_input(BenchmarkId::new("poly", &parameter), &medium, |b, medium| {
                    b.iter(|| black_box(batch(&poly_boundary, medium, DVec3::new(0.0, 0.0, -1e-9), direction)))
                });
                group.bench_with_input(BenchmarkId::new("mesh", &parameter), &medium, |b, medium| {
                    b.iter(|| {
                        black_box(batch(
                            &mesh_boundary,
                            medium,
                            mesh_boundary.entry_point(DVec3::ZERO, DVec3::Z),
                            direction,
                        ))
                    })
                });
                group.bench_with_input(BenchmarkId::new("mesh+clearance", &parameter), &medium, |b, medium| {
                    b.iter(|| {
                        black_box(batch(
                            &cleared,
                            medium,
                            cleared.entry_point(DVec3::ZERO, DVec3::Z),
                            direction,
                        ))
                    })
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, random_walk);
criterion_main!(benches);

//! Fits per second of the per-vertex descriptor precompute (cloud sampling,
//! k-d tree and one MLS fit per vertex) on nefertiti (100k faces), at a kernel
//! of ~1/250 and ~1/25 of the mesh extent.
//!
//! `cargo bench --bench descriptor`. Without ../shared/meshes it falls back to
//! a procedural mesh of similar vertex count and says so.

use std::path::Path;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sss::descriptor::{FitOptions, VertexDescriptors};
use sss::geometry::{load::load_mesh, procedural::Shape, TriangleMesh};

fn bench_mesh() -> TriangleMesh {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes/train/nefertiti.obj");
    match load_mesh(&path) {
        Ok(mesh) => mesh,
        Err(e) => {
            eprintln!("{e}; benchmarking a procedural sphere instead");
            Shape::Sphere { radius: 250.0 }.mesh(160).expect("procedural sphere")
        }
    }
}

fn precompute(c: &mut Criterion) {
    let mesh = bench_mesh();
    let (lo, hi) = mesh.bounds();
    let extent = f64::from((hi - lo).max_element());
    let mut group = c.benchmark_group("descriptor_precompute");
    group.sample_size(10);
    group.throughput(Throughput::Elements(mesh.positions.len() as u64));
    for fraction in [250.0, 25.0] {
        let sigma_n = extent / fraction;
        group.bench_with_input(BenchmarkId::new("extent_over_sigma_n", fraction), &sigma_n, |b, &s| {
            b.iter(|| VertexDescriptors::precompute(&mesh, s, &FitOptions::PAPER, 1).expect("precompute"))
        });
    }
    group.finish();
}

criterion_group!(benches, precompute);
criterion_main!(benches);

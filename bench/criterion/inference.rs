//! Samples per second of both backends (criterion): batch sizes 1 to 65 536,
//! 1 and 2 threads, full and shared mode (see `sss::eval::throughput`).
//!
//! `cargo bench --bench inference` (model: `models/`). `sss bench-infer` is the
//! short version of the same measurement, with FLOP/s against the CPU's peak.

use std::path::Path;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sss::eval::throughput::{Batch, Mode};
use sss::inference::{BssrdfModel, NativeBackend, OrtBackend};

fn inference(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let mut models: Vec<Box<dyn BssrdfModel>> = vec![Box::new(NativeBackend::load(&dir).expect("model"))];
        match OrtBackend::load(&dir, threads) {
            Ok(ort) => models.push(Box::new(ort)),
            Err(e) => eprintln!("{e}: benchmarking the native backend only"),
        }
        for model in &mut models {
            for mode in [Mode::Full, Mode::Shared] {
                let mut group = c.benchmark_group(format!("{}_{}_threads{threads}", model.name(), mode.name()));
                group
                    .sample_size(10)
                    .measurement_time(std::time::Duration::from_secs(1));
                for batch in [1usize, 16, 256, 4096, 65_536] {
                    let mut data = Batch::new(mode, batch, 1);
                    group.throughput(Throughput::Elements(batch as u64));
                    group.bench_with_input(BenchmarkId::from_parameter(batch), &batch, |b, _| {
                        b.iter(|| pool.install(|| data.run(model.as_mut()).expect("inference")))
                    });
                }
                group.finish();
            }
        }
    }
}

criterion_group!(benches, inference);
criterion_main!(benches);

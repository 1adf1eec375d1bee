//! Configs per second of `sss gen-data` (fit, 64 absorption paths and 16 exits
//! per config, shard writing included), on all cores.
//!
//! `cargo bench --bench dataset`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use sss::dataset::{generate, GenParams};

fn gen_data(c: &mut Criterion) {
    let configs = 1024;
    let out = std::env::temp_dir().join(format!("sss-bench-dataset-{}", std::process::id()));
    let mut group = c.benchmark_group("gen_data");
    group.sample_size(10);
    group.throughput(Throughput::Elements(configs as u64));
    for (name, paths) in [("absorption_paths_64", 64), ("absorption_paths_1024", 1024)] {
        let mut params = GenParams::new(configs, 1);
        params.absorption_paths = paths;
        params.shard_configs = configs;
        group.bench_function(name, |b| {
            b.iter(|| {
                let _ = std::fs::remove_dir_all(&out);
                generate(&params, &out).expect("generate")
            })
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, gen_data);
criterion_main!(benches);

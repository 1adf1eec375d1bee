//! Numbers per second of the pixel samplers (`sss::render::sampler`), single
//! threaded: each iteration starts [`SAMPLES`] pixel samples of a 400x300
//! image at 64 spp (64 pixels of 64 samples) and draws a camera path's worth
//! of dimensions from each (one 2D footprint, then per bounce a 1D and three
//! 2D draws, over four bounces).
//!
//! `cargo bench --bench sampler`. Throughput is reported in numbers drawn.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sss::render::sampler::{Sampler, SamplerKind};

/// Pixel samples per iteration.
const SAMPLES: u32 = 4096;

const BOUNCES: u32 = 4;

/// Dimensions one pixel sample draws.
const DIMENSIONS: u64 = 2 + BOUNCES as u64 * 7;

fn draw(sampler: &Sampler) -> f32 {
    let mut sum = 0.0;
    for i in 0..SAMPLES {
        let pixel = i / 64;
        let mut s = sampler.start([pixel % 400, pixel / 400], i % 64);
        sum += s.get2d().x;
        for _ in 0..BOUNCES {
            sum += s.get1d() + s.get2d().y + s.get2d().x + s.get2d().y;
        }
    }
    sum
}

fn samplers(c: &mut Criterion) {
    let mut group = c.benchmark_group("sampler");
    group.throughput(Throughput::Elements(u64::from(SAMPLES) * DIMENSIONS));
    for kind in SamplerKind::ALL {
        let sampler = Sampler::new(kind, 7, [400, 300], Some(64));
        group.bench_function(BenchmarkId::from_parameter(kind.name()), |b| {
            b.iter(|| black_box(draw(&sampler)))
        });
    }
    group.finish();
}

criterion_group!(benches, samplers);
criterion_main!(benches);

//! Throughput of a model on this machine: samples per second in the two ways a
//! renderer calls it, useful FLOP/s, and the CPU's peak FLOP/s for comparison.
//! Used by `sss bench-infer` (the criterion bench `inference` times the same calls).

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::dataset::FEATURES;
use crate::error::Result;
use crate::inference::model::{EXIT, LATENT, Z};
use crate::inference::BssrdfModel;

/// How a renderer uses the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Feature net, absorption net (and scale net, where the model has one)
    /// and decoder for every sample.
    Full,
    /// Feature and absorption (and scale) nets once per shading point, the decoder for
    /// [`SAMPLES_PER_POINT`] samples of it.
    Shared,
}

pub const SAMPLES_PER_POINT: usize = 8;

impl Mode {
    /// Useful floating-point operations per sample (2 per multiply-add), given
    /// the model's multiply-adds per shading point and per decoded sample.
    pub fn flops_per_sample(self, [shade, decode]: [usize; 2]) -> f64 {
        match self {
            Mode::Full => 2.0 * (shade + decode) as f64,
            Mode::Shared => 2.0 * (shade as f64 / SAMPLES_PER_POINT as f64 + decode as f64),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Full => "full",
            Mode::Shared => "shared",
        }
    }
}

/// Buffers for one batch of `samples` samples, filled with plausible inputs.
pub struct Batch {
    pub samples: usize,
    pub points: usize,
    features: Vec<f32>,
    latent: Vec<f32>,
    absorption: Vec<f32>,
    log_scale: Vec<f32>,
    z: Vec<f32>,
    latent_per_sample: Vec<f32>,
    exit: Vec<f32>,
}

impl Batch {
    pub fn new(mode: Mode, samples: usize, seed: u64) -> Self {
        let points = match mode {
            Mode::Full => samples,
            Mode::Shared => samples.div_ceil(SAMPLES_PER_POINT),
        };
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        Batch {
            samples,
            points,
            features: (0..points * FEATURES.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            latent: vec![0.0; points * LATENT],
            absorption: vec![0.0; points],
            log_scale: vec![0.0; points],
            z: (0..samples * Z).map(|_| rng.random_range(-2.0..2.0)).collect(),
            latent_per_sample: vec![0.0; samples * LATENT],
            exit: vec![0.0; samples * EXIT],
        }
    }

    /// One batch through the model: shade the points (and run the scale net
    /// where the model has one), then decode every sample with its point's
    /// latent features.
    pub fn run(&mut self, model: &mut dyn BssrdfModel) -> Result<()> {
        model.shade(&self.features, &mut self.latent, &mut self.absorption)?;
        if model.rescales() {
            model.log_scale(&self.features, &self.latent, &mut self.log_scale)?;
        }
        let repeat = self.samples.div_ceil(self.points);
        for (s, row) in self.latent_per_sample.chunks_exact_mut(LATENT).enumerate() {
            let p = s / repeat;
            row.copy_from_slice(&self.latent[p * LATENT..(p + 1) * LATENT]);
        }
        model.decode(&self.latent_per_sample, &self.z, &mut self.exit)
    }
}

/// Samples per second of `model` at batch size `samples`, timed for at least `budget`.
pub fn samples_per_second(model: &mut dyn BssrdfModel, mode: Mode, samples: usize, budget: Duration) -> Result<f64> {
    let mut batch = Batch::new(mode, samples, 1);
    batch.run(model)?; // warm-up: first-call allocations, ORT graph preparation
    let start = Instant::now();
    let mut done = 0usize;
    while start.elapsed() < budget || done == 0 {
        batch.run(model)?;
        done += samples;
    }
    Ok(done as f64 / start.elapsed().as_secs_f64())
}

/// Peak single-precision FLOP/s of one core, measured with 12 independent
/// chains of vector FMAs (enough to cover FMA latency x throughput, 4 x 2, on
/// current x86 cores, and few enough to stay in registers: with 16, LLVM kept
/// three AVX-512 chains on the stack, and the loop ran at about half the peak),
/// and the instruction set used. The best of [`PEAK_REPEATS`] runs, since on a
/// shared machine a run can only be slowed down.
pub fn peak_flops_per_core() -> (f64, &'static str) {
    #[cfg(target_arch = "x86_64")]
    {
        let best = |run: fn() -> f64| (0..PEAK_REPEATS).map(|_| run()).fold(0.0, f64::max);
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the feature was detected.
            return (best(|| unsafe { fma_loop_avx512() }), "AVX-512 FMA");
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected.
            return (best(|| unsafe { fma_loop_avx2() }), "AVX2 FMA");
        }
    }
    (0.0, "unknown")
}

/// Runs of the FMA loop, each of [`FMA_ITERATIONS`] (~0.04 s at 100 GFLOP/s).
const PEAK_REPEATS: usize = 5;

const FMA_ITERATIONS: usize = 10_000_000;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop_avx512() -> f64 {
    use std::arch::x86_64::*;
    let mut acc = [_mm512_set1_ps(0.0); 12];
    let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let start = Instant::now();
    for _ in 0..FMA_ITERATIONS {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, a, b);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let sink: f32 = acc.iter().map(|v| _mm512_reduce_add_ps(*v)).sum();
    std::hint::black_box(sink);
    (FMA_ITERATIONS * 12 * 16 * 2) as f64 / seconds
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2() -> f64 {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_set1_ps(0.0); 12];
    let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let start = Instant::now();
    for _ in 0..FMA_ITERATIONS {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, a, b);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let mut sink = [0.0f32; 8];
    for v in acc {
        let mut lanes = [0.0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), v);
        for (s, l) in sink.iter_mut().zip(lanes) {
            *s += l;
        }
    }
    std::hint::black_box(sink);
    (FMA_ITERATIONS * 12 * 8 * 2) as f64 / seconds
}

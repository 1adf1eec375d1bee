//! The hand-rolled MLP of the native backend: f32, batched, cache-blocked,
//! vectorised by the compiler at fixed tile widths, dispatched at run time to
//! AVX-512 or AVX2+FMA code where the CPU has it.
//!
//! A dense layer computes Y[r, j] = act(b[j] + sum_k X[r, k] W[k, j]) with W
//! stored [in, out] row-major, so for each k the tile's columns of W are one
//! contiguous load. The micro-kernel keeps a 4-row x C-column block of Y in
//! registers (C = 64 with AVX-512: 16 zmm; C = 16 with AVX2: 8 ymm) and walks
//! k: per k, C/lanes loads of W, 4 broadcasts of X and 4 C/lanes FMAs.
//! Measured on a 64x64 layer, one core (2.6 GHz Xeon): AVX-512 64x4 59 GFLOP/s,
//! 64x2 52; AVX2 16x4 42, 32x4 4 (the compiler spills the 16 ymm accumulators),
//! 16x6 29. Other shapes vectorise badly; these are the ones used.

/// Activation after a dense layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Sigmoid,
}

/// One fully connected layer.
#[derive(Clone, Debug)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    /// [inputs, outputs] row-major.
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub activation: Activation,
}

impl Dense {
    /// Folds an input affine map x' = (x - mean) / std into the layer, so that
    /// it takes unstandardised inputs at no cost.
    pub fn fold_input_standardisation(&mut self, mean: &[f32], std: &[f32]) {
        for k in 0..self.inputs {
            let inv = 1.0 / std[k];
            for j in 0..self.outputs {
                let w = self.weight[k * self.outputs + j] * inv;
                self.weight[k * self.outputs + j] = w;
                self.bias[j] -= mean[k] * w;
            }
        }
    }

    /// Folds an output affine map y' = y * std + mean into a linear layer.
    pub fn fold_output_destandardisation(&mut self, mean: &[f32], std: &[f32]) {
        debug_assert_eq!(self.activation, Activation::Identity);
        for j in 0..self.outputs {
            for k in 0..self.inputs {
                self.weight[k * self.outputs + j] *= std[j];
            }
            self.bias[j] = self.bias[j] * std[j] + mean[j];
        }
    }
}

/// The instruction set the kernels were compiled for, chosen once at load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Portable,
}

impl Isa {
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }
}

/// Y[rows, out] = act(X[rows, in] W + b) for a block of rows; `x` has row
/// stride `layer.inputs`, `y` row stride `layer.outputs`.
pub fn dense_block(isa: Isa, layer: &Dense, x: &[f32], y: &mut [f32], rows: usize) {
    debug_assert!(x.len() >= rows * layer.inputs && y.len() >= rows * layer.outputs);
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::detect` found the features these functions are compiled for.
        Isa::Avx512 => unsafe { dense_avx512(layer, x, y, rows) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Isa::Avx2 => unsafe { dense_avx2(layer, x, y, rows) },
        _ => dense_generic::<16, 4, false>(layer, x, y, rows),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn dense_avx512(layer: &Dense, x: &[f32], y: &mut [f32], rows: usize) {
    dense_generic::<64, 4, true>(layer, x, y, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dense_avx2(layer: &Dense, x: &[f32], y: &mut [f32], rows: usize) {
    dense_generic::<16, 4, true>(layer, x, y, rows)
}

/// Column tiles of width C (then 8, then single columns for what is left),
/// row groups of [`ROWS`]. FMA: whether `mul_add` is a hardware instruction
/// here (without it, it is a slow library call, so a*b+c is used instead).
#[inline(always)]
fn dense_generic<const C: usize, const ROWS: usize, const FMA: bool>(
    layer: &Dense,
    x: &[f32],
    y: &mut [f32],
    rows: usize,
) {
    let (n_in, n_out) = (layer.inputs, layer.outputs);
    let mut j0 = 0;
    while j0 < n_out {
        let width = if n_out - j0 >= C {
            C
        } else if n_out - j0 >= 8 {
            8
        } else {
            1
        };
        let mut r0 = 0;
        while r0 + ROWS <= rows {
            match width {
                w if w == C => tile::<C, ROWS, FMA>(layer, x, y, r0, j0, n_in, n_out),
                8 => tile::<8, ROWS, FMA>(layer, x, y, r0, j0, n_in, n_out),
                _ => tile::<1, ROWS, FMA>(layer, x, y, r0, j0, n_in, n_out),
            }
            r0 += ROWS;
        }
        while r0 < rows {
            match width {
                w if w == C => tile::<C, 1, FMA>(layer, x, y, r0, j0, n_in, n_out),
                8 => tile::<8, 1, FMA>(layer, x, y, r0, j0, n_in, n_out),
                _ => tile::<1, 1, FMA>(layer, x, y, r0, j0, n_in, n_out),
            }
            r0 += 1;
        }
        j0 += width;
    }
}

/// The register-blocked micro-kernel: an R x C block of Y at (r0, j0).
// Index loops over the fixed R and C keep the shape the vectoriser needs.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn tile<const C: usize, const R: usize, const FMA: bool>(
    layer: &Dense,
    x: &[f32],
    y: &mut [f32],
    r0: usize,
    j0: usize,
    n_in: usize,
    n_out: usize,
) {
    let bias: &[f32; C] = layer.bias[j0..j0 + C].try_into().expect("C columns");
    let mut acc = [*bias; R];
    // Row slices of exact length n_in let the compiler drop the bounds checks.
    let rows: [&[f32]; R] = std::array::from_fn(|r| &x[(r0 + r) * n_in..][..n_in]);
    for k in 0..n_in {
        let w: &[f32; C] = layer.weight[k * n_out + j0..][..C].try_into().expect("C columns");
        for r in 0..R {
            let xv = rows[r][k];
            for c in 0..C {
                acc[r][c] = if FMA {
                    xv.mul_add(w[c], acc[r][c])
                } else {
                    acc[r][c] + xv * w[c]
                };
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        let out = &mut y[(r0 + r) * n_out + j0..(r0 + r) * n_out + j0 + C];
        for (o, &a) in out.iter_mut().zip(row) {
            *o = match layer.activation {
                Activation::Identity => a,
                Activation::Relu => a.max(0.0),
                Activation::Sigmoid => 1.0 / (1.0 + (-a).exp()),
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(layer: &Dense, x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = vec![0.0; rows * layer.outputs];
        for r in 0..rows {
            for j in 0..layer.outputs {
                let mut a = f64::from(layer.bias[j]);
                for k in 0..layer.inputs {
                    a += f64::from(x[r * layer.inputs + k]) * f64::from(layer.weight[k * layer.outputs + j]);
                }
                y[r * layer.outputs + j] = match layer.activation {
                    Activation::Identity => a as f32,
                    Activation::Relu => a.max(0.0) as f32,
                    Activation::Sigmoid => (1.0 / (1.0 + (-a).exp())) as f32,
                };
            }
        }
        y
    }

    fn layer(inputs: usize, outputs: usize, activation: Activation, seed: u32) -> Dense {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(|_| next()).collect(),
            bias: (0..outputs).map(|_| next()).collect(),
            activation,
        }
    }

    /// Every kernel variant against an f64 reference, for widths that exercise
    /// full tiles, 8-wide tails and single columns, and row counts not divisible by 4.
    #[test]
    fn kernels_match_reference() {
        let isas = [Isa::detect(), Isa::Portable];
        for (inputs, outputs, act) in [
            (23, 64, Activation::Relu),
            (68, 64, Activation::Relu),
            (64, 32, Activation::Relu),
            (32, 1, Activation::Sigmoid),
            (64, 3, Activation::Identity),
            (7, 75, Activation::Identity),
        ] {
            let l = layer(inputs, outputs, act, (inputs * 31 + outputs) as u32);
            for rows in [1, 3, 4, 9, 64] {
                let x: Vec<f32> = (0..rows * inputs)
                    .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
                    .collect();
                let expected = reference(&l, &x, rows);
                for isa in isas {
                    let mut y = vec![f32::NAN; rows * outputs];
                    dense_block(isa, &l, &x, &mut y, rows);
                    for (a, e) in y.iter().zip(&expected) {
                        assert!(
                            (a - e).abs() < 1e-5,
                            "{isa:?} {inputs}x{outputs} rows {rows}: {a} vs {e}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn folding_standardisation_is_exact_in_effect() {
        let mut l = layer(5, 8, Activation::Identity, 3);
        let (mean, std) = ([0.5f32, -1.0, 2.0, 0.0, 3.0], [2.0f32, 0.5, 1.0, 4.0, 0.25]);
        let x = [1.0f32, 2.0, -1.0, 0.5, 3.5];
        let standardised: Vec<f32> = x
            .iter()
            .zip(mean.iter().zip(&std))
            .map(|(x, (m, s))| (x - m) / s)
            .collect();
        let expected = reference(&l, &standardised, 1);
        l.fold_input_standardisation(&mean, &std);
        let folded = reference(&l, &x, 1);
        for (a, e) in folded.iter().zip(&expected) {
            assert!((a - e).abs() < 1e-5);
        }
        let (out_mean, out_std) = ([1.0f32; 8], [3.0f32; 8]);
        let before = reference(&l, &x, 1);
        l.fold_output_destandardisation(&out_mean, &out_std);
        for (a, b) in reference(&l, &x, 1).iter().zip(&before) {
            assert!((a - (b * 3.0 + 1.0)).abs() < 1e-4);
        }
    }
}

//! The native backend: the model's MLPs evaluated by [`super::mlp`], parallel
//! over chunks of rows with rayon, each chunk running all layers while its
//! activations are still in L1 (64 rows x 64 floats = 16 KiB per buffer).

use std::cell::RefCell;

use rayon::prelude::*;

use super::mlp::{dense_block, Dense, Isa};

/// Rows per parallel task: big enough to amortise scheduling, small enough
/// that two activation buffers stay in L1.
const CHUNK: usize = 64;

/// A chain of dense layers.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub layers: Vec<Dense>,
}

thread_local! {
    /// Ping-pong activation buffers, reused across calls: no allocation once warm.
    static SCRATCH: RefCell<[Vec<f32>; 2]> = const { RefCell::new([Vec::new(), Vec::new()]) };
}

impl Mlp {
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    pub fn outputs(&self) -> usize {
        self.layers.last().expect("at least one layer").outputs
    }

    /// Multiply-adds per row.
    pub fn macs(&self) -> usize {
        self.layers.iter().map(|l| l.inputs * l.outputs).sum()
    }

    fn widest(&self) -> usize {
        self.layers.iter().map(|l| l.outputs.max(l.inputs)).max().unwrap_or(0)
    }

    /// Runs the chain on `rows` rows of `x` (row stride `inputs()`), writing `y`
    /// (row stride `outputs()`), on one thread.
    pub fn forward_block(&self, isa: Isa, x: &[f32], y: &mut [f32], rows: usize) {
        SCRATCH.with(|scratch| {
            let mut scratch = scratch.borrow_mut();
            let need = rows * self.widest();
            for buffer in scratch.iter_mut() {
                if buffer.len() < need {
                    buffer.resize(need, 0.0);
                }
            }
            let [a, b] = &mut *scratch;
            let last = self.layers.len() - 1;
            for (i, layer) in self.layers.iter().enumerate() {
                // Layer i reads x (i = 0) or the buffer layer i - 1 wrote, and
                // writes y (last layer) or the other buffer.
                let (src, dst): (&[f32], &mut [f32]) = match (i == 0, i % 2 == 0) {
                    (true, _) => (x, a),
                    (false, true) => (b, a),
                    (false, false) => (a, b),
                };
                if i == last {
                    dense_block(isa, layer, src, y, rows);
                } else {
                    dense_block(isa, layer, src, dst, rows);
                }
            }
        });
    }

    /// Runs the chain on all rows, parallel over chunks.
    pub fn forward(&self, isa: Isa, x: &[f32], y: &mut [f32]) {
        let (n_in, n_out) = (self.inputs(), self.outputs());
        y.par_chunks_mut(CHUNK * n_out)
            .zip(x.par_chunks(CHUNK * n_in))
            .for_each(|(y, x)| self.forward_block(isa, x, y, x.len() / n_in));
    }
}

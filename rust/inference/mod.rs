//! Batched inference of the learned BSSRDF model (section 3, Fig. 2).
//!
//! At a shading point the feature net turns the 23 raw features into 64 latent
//! features and the absorption net into the absorption probability; per sample,
//! the decoder maps (latent, z ~ N(0, I4)) to an exit point in the scaled
//! incident frame, which is then pulled onto the descriptor's P = 0 by the
//! model's [`SurfaceSteps`]. Where the model has a scale net
//! (jax_train/scale.py), each decoded exit is first scaled about the entry by
//! exp(log_scale): the decoder's per-config scale is off by ~6% rms, and the
//! scale net's estimate errs otherwise. [`BssrdfModel`] runs them on batches,
//! writing into the caller's buffers; [`NativeBackend`] (hand-rolled MLP) and
//! [`OrtBackend`] (ONNX Runtime) implement it from the same artifact, and
//! [`ask`] runs the whole sequence for a batch of queries.

pub mod ask;
pub mod mlp;
pub mod model;
pub mod native;
pub mod onnx_runtime;
pub mod onnx_weights;

use std::path::Path;

use crate::dataset::FEATURES;
use crate::error::{Error, Result};
use mlp::Isa;
pub use model::{GraphFile, ModelFiles, ModelSource, Nets, SurfaceSteps, EXIT, LATENT, Z};
use onnx_runtime::OrtGraph;

/// The learned model, batched. Batch size B is implied by the output lengths.
pub trait BssrdfModel: Send {
    /// features [B, 23] (raw) -> latent [B, 64], absorption [B].
    fn shade(&mut self, features: &[f32], latent: &mut [f32], absorption: &mut [f32]) -> Result<()>;
    /// latent [B, 64], z [B, 4] -> exit [B, 3] in the scaled incident frame.
    fn decode(&mut self, latent: &[f32], z: &[f32], exit: &mut [f32]) -> Result<()>;
    /// Whether the model has a scale net ([`BssrdfModel::log_scale`]).
    fn rescales(&self) -> bool;
    /// features [B, 23] (raw), their latent [B, 64] -> log_scale [B]: each
    /// decoded exit of the row is scaled by exp(log_scale) about the entry.
    /// Zeros without a scale net.
    fn log_scale(&mut self, features: &[f32], latent: &[f32], log_scale: &mut [f32]) -> Result<()>;
    /// The steps that pull each decoded exit onto the descriptor's P = 0,
    /// which the caller applies (it holds the polynomials).
    fn surface(&self) -> SurfaceSteps;
    fn name(&self) -> &'static str;
    /// Multiply-adds of one `shade` row (scale net included) and of one `decode` row.
    fn macs(&self) -> [usize; 2];
}

/// Errors unless `features` holds `rows` finite rows: a NaN feature would
/// otherwise surface as a NaN exit point deep inside a render.
pub fn check_features(features: &[f32], rows: usize) -> Result<()> {
    if features.len() != rows * FEATURES.len() {
        return Err(Error::Other(format!(
            "features: {} values for {rows} rows of {}",
            features.len(),
            FEATURES.len()
        )));
    }
    if let Some(i) = features.iter().position(|v| !v.is_finite()) {
        let (row, column) = (i / FEATURES.len(), FEATURES[i % FEATURES.len()]);
        return Err(Error::Other(format!(
            "features: row {row} has a non-finite {column} ({})",
            features[i]
        )));
    }
    Ok(())
}

fn check_len(name: &str, len: usize, rows: usize, width: usize) -> Result<()> {
    if len == rows * width {
        Ok(())
    } else {
        Err(Error::Other(format!("{name}: {len} values for {rows} rows of {width}")))
    }
}

/// Rows [a | b] (`a` rows of `a_width`, as many of `b` of `b_width`) in
/// `buffer`, which grows and never shrinks; returns the filled part.
fn concat_rows<'a>(buffer: &'a mut Vec<f32>, a: &[f32], a_width: usize, b: &[f32], b_width: usize) -> &'a [f32] {
    let width = a_width + b_width;
    let len = a.len() / a_width * width;
    if buffer.len() < len {
        buffer.resize(len, 0.0);
    }
    for ((row, x), y) in buffer[..len]
        .chunks_exact_mut(width)
        .zip(a.chunks_exact(a_width))
        .zip(b.chunks_exact(b_width))
    {
        row[..a_width].copy_from_slice(x);
        row[a_width..].copy_from_slice(y);
    }
    &buffer[..len]
}

/// The hand-rolled backend.
pub struct NativeBackend {
    nets: Nets,
    /// |log_scale| clip (model.json `scale.bound`; the ONNX graph clips itself).
    scale_bound: f32,
    surface: SurfaceSteps,
    isa: Isa,
    /// [latent | z] rows assembled for the decoder; grows, never shrinks.
    decoder_input: Vec<f32>,
    /// [features | latent] rows assembled for the scale net; grows, never shrinks.
    scale_input: Vec<f32>,
}

impl NativeBackend {
    /// Reads the model in `dir`.
    pub fn load(dir: &Path) -> Result<Self> {
        Self::new(&ModelFiles::open(dir)?)
    }

    /// Reads the networks of an opened model.
    pub fn new(files: &ModelFiles) -> Result<Self> {
        let nets = files.networks()?;
        Ok(NativeBackend {
            nets,
            scale_bound: files.metadata.scale.map_or(0.0, |s| s.bound),
            surface: files.metadata.surface,
            isa: Isa::detect(),
            decoder_input: Vec::new(),
            scale_input: Vec::new(),
        })
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }
}

impl BssrdfModel for NativeBackend {
    fn shade(&mut self, features: &[f32], latent: &mut [f32], absorption: &mut [f32]) -> Result<()> {
        let rows = absorption.len();
        check_features(features, rows)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        self.nets.feature_net.forward(self.isa, features, latent);
        self.nets.absorption_net.forward(self.isa, latent, absorption);
        Ok(())
    }

    fn decode(&mut self, latent: &[f32], z: &[f32], exit: &mut [f32]) -> Result<()> {
        let rows = exit.len() / EXIT;
        check_len("exit", exit.len(), rows, EXIT)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        check_len("z", z.len(), rows, Z)?;
        let input = concat_rows(&mut self.decoder_input, latent, LATENT, z, Z);
        self.nets.decoder.forward(self.isa, input, exit);
        Ok(())
    }

    fn rescales(&self) -> bool {
        self.nets.scale_net.is_some()
    }

    fn log_scale(&mut self, features: &[f32], latent: &[f32], log_scale: &mut [f32]) -> Result<()> {
        let rows = log_scale.len();
        check_features(features, rows)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        let Some(net) = &self.nets.scale_net else {
            log_scale.fill(0.0);
            return Ok(());
        };
        let input = concat_rows(&mut self.scale_input, features, FEATURES.len(), latent, LATENT);
        net.forward(self.isa, input, log_scale);
        let bound = self.scale_bound;
        log_scale.iter_mut().for_each(|s| *s = s.clamp(-bound, bound));
        Ok(())
    }

    fn surface(&self) -> SurfaceSteps {
        self.surface
    }

    fn name(&self) -> &'static str {
        "native"
    }

    fn macs(&self) -> [usize; 2] {
        self.nets.macs()
    }
}

/// The ONNX Runtime backend.
pub struct OrtBackend {
    features: OrtGraph,
    decoder: OrtGraph,
    scale: Option<OrtGraph>,
    surface: SurfaceSteps,
    macs: [usize; 2],
}

impl OrtBackend {
    /// Loads the graphs of the model in `dir` with `threads` intra-op threads each.
    pub fn load(dir: &Path, threads: usize) -> Result<Self> {
        Self::new(&ModelFiles::open(dir)?, threads)
    }

    /// Loads the graphs of an opened model with `threads` intra-op threads each.
    pub fn new(files: &ModelFiles, threads: usize) -> Result<Self> {
        // Reading the networks also checks that the graphs hold what model.json names.
        let nets = files.networks()?;
        let scale = files
            .scale_graph()?
            .map(|graph| OrtGraph::load(&graph, threads))
            .transpose()?;
        Ok(OrtBackend {
            features: OrtGraph::load(&files.features_graph()?, threads)?,
            decoder: OrtGraph::load(&files.decoder_graph()?, threads)?,
            scale,
            surface: files.metadata.surface,
            macs: nets.macs(),
        })
    }
}

impl BssrdfModel for OrtBackend {
    fn shade(&mut self, features: &[f32], latent: &mut [f32], absorption: &mut [f32]) -> Result<()> {
        let rows = absorption.len();
        check_features(features, rows)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        if rows == 0 {
            return Ok(());
        }
        self.features.run(
            rows,
            &[("features", features, FEATURES.len())],
            &mut [("latent", latent, LATENT), ("absorption", absorption, 1)],
        )
    }

    fn decode(&mut self, latent: &[f32], z: &[f32], exit: &mut [f32]) -> Result<()> {
        let rows = exit.len() / EXIT;
        check_len("exit", exit.len(), rows, EXIT)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        check_len("z", z.len(), rows, Z)?;
        if rows == 0 {
            return Ok(());
        }
        self.decoder.run(
            rows,
            &[("latent", latent, LATENT), ("z", z, Z)],
            &mut [("exit", exit, EXIT)],
        )
    }

    fn rescales(&self) -> bool {
        self.scale.is_some()
    }

    fn log_scale(&mut self, features: &[f32], latent: &[f32], log_scale: &mut [f32]) -> Result<()> {
        let rows = log_scale.len();
        check_features(features, rows)?;
        check_len("latent", latent.len(), rows, LATENT)?;
        match &mut self.scale {
            Some(graph) if rows > 0 => graph.run(
                rows,
                &[("features", features, FEATURES.len()), ("latent", latent, LATENT)],
                &mut [("log_scale", log_scale, 1)],
            ),
            Some(_) => Ok(()),
            None => {
                log_scale.fill(0.0);
                Ok(())
            }
        }
    }

    fn surface(&self) -> SurfaceSteps {
        self.surface
    }

    fn name(&self) -> &'static str {
        "onnx"
    }

    fn macs(&self) -> [usize; 2] {
        self.macs
    }
}

parse_by_name!(BackendChoice, "backend");

/// Which backend to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// ONNX Runtime when its library is found, else native (saying so once).
    Auto,
    Onnx,
    Native,
}

impl BackendChoice {
    pub const ALL: [BackendChoice; 3] = [BackendChoice::Auto, BackendChoice::Onnx, BackendChoice::Native];

    pub fn name(self) -> &'static str {
        match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Onnx => "onnx",
            BackendChoice::Native => "native",
        }
    }

    /// Auto becomes Onnx when the library is found, else Native, saying so in
    /// one line; the others stay as they are.
    pub fn resolve(self) -> BackendChoice {
        match self {
            BackendChoice::Auto => match onnx_runtime::find_library() {
                Ok(_) => BackendChoice::Onnx,
                Err(e) => {
                    log::warn!("{e}; using the native backend");
                    BackendChoice::Native
                }
            },
            other => other,
        }
    }
}

/// Loads an opened model with the chosen backend.
pub fn load(files: &ModelFiles, choice: BackendChoice, threads: usize) -> Result<Box<dyn BssrdfModel>> {
    match choice.resolve() {
        BackendChoice::Onnx => Ok(Box::new(OrtBackend::new(files, threads)?)),
        _ => Ok(Box::new(NativeBackend::new(files)?)),
    }
}

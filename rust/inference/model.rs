//! The shipped model artifact: `model.json` (written by jax_train/export.py)
//! beside `features.onnx` and `decoder.onnx`, and `scale.onnx` where
//! jax_train/scale.py added a scale net. The metadata is checked against what
//! this build expects before anything runs.
//!
//! A model is read from a folder, or from the copy of `models/` compiled
//! into the binary ([`ModelSource::Shipped`]), so that an installed `render`
//! finds its model from any working folder.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::Deserialize;

use super::mlp::{Activation, Dense};
use super::native::Mlp;
use super::onnx_weights::{parse_onnx, Tensor};
use crate::dataset::FEATURES;
use crate::descriptor::Cubic;
use crate::error::{Error, Result};

/// model.json format version this build reads.
pub const METADATA_VERSION: u32 = 1;
/// Widths of the two interfaces: latent features and the VAE's z.
pub const LATENT: usize = 64;
pub const Z: usize = 4;
pub const EXIT: usize = 3;
/// More surface steps than this is a corrupt model.json, not a design
/// (`jax_train/model.py` `MAX_SURFACE_STEPS`: training and export refuse more).
const MAX_SURFACE_STEPS: u32 = 16;

#[derive(Debug, Deserialize)]
struct Names {
    names: Vec<String>,
}

#[derive(Debug, Deserialize)]
struct Standardisation {
    initializers: InitializerNames,
    /// The training split's statistics (also in the graphs' initializers).
    #[serde(default)]
    mean: Vec<f64>,
    #[serde(default)]
    std: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct InitializerNames {
    mean: String,
    std: String,
}

#[derive(Debug, Deserialize)]
struct Standardisations {
    features: Standardisation,
    exit: Standardisation,
}

#[derive(Debug, Deserialize)]
pub struct Graph {
    pub file: String,
}

#[derive(Debug, Deserialize)]
pub struct Graphs {
    pub features: Graph,
    pub decoder: Graph,
    /// The scale net's graph (absent: the decoder's exits are not rescaled).
    pub scale: Option<Graph>,
}

#[derive(Debug, Deserialize)]
struct Layer {
    weight: String,
    bias: String,
    activation: String,
}

#[derive(Debug, Deserialize)]
struct Network {
    graph: String,
    layers: Vec<Layer>,
}

#[derive(Debug, Deserialize)]
struct Networks {
    feature_net: Network,
    absorption_net: Network,
    decoder: Network,
    scale_net: Option<Network>,
}

/// The model's networks as the native backend runs them, the input
/// standardisation and output de-standardisation folded into their end layers.
pub struct Nets {
    pub feature_net: Mlp,
    pub absorption_net: Mlp,
    pub decoder: Mlp,
    /// [raw features (23) | latent (64)] -> log of the factor that scales a
    /// decoded exit about the entry (jax_train/scale.py), before the clip to
    /// +-`Scale::bound`, where the model has one.
    pub scale_net: Option<Mlp>,
}

impl Nets {
    /// Multiply-adds of one `shade` row (scale net included) and one `decode` row.
    pub fn macs(&self) -> [usize; 2] {
        [
            self.feature_net.macs() + self.absorption_net.macs() + self.scale_net.as_ref().map_or(0, Mlp::macs),
            self.decoder.macs(),
        ]
    }
}

/// How decoded exits are pulled onto P = 0 before projection onto the mesh
/// (model.json `surface`; absent: none, the paper's decoder).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct SurfaceSteps {
    /// Damped Newton steps (0: the exit stays where the decoder put it).
    pub steps: u32,
    /// Added to |grad P|^2 in each step's denominator.
    pub damping: f64,
    /// Longest step, in sigma_n.
    pub max_step: f64,
}

impl Default for SurfaceSteps {
    fn default() -> Self {
        SurfaceSteps {
            steps: 0,
            damping: 1.0,
            max_step: 1.0,
        }
    }
}

impl SurfaceSteps {
    /// A decoded exit `local` (scaled incident frame) after the steps on `poly`,
    /// the descriptor in that frame.
    pub fn apply(&self, poly: &Cubic, local: DVec3) -> DVec3 {
        poly.toward_zero(local, self.steps, self.damping, self.max_step)
    }
}

/// model.json `scale`, beside a scale graph.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Scale {
    /// |log_scale| is clipped to this (scale.onnx does so itself).
    pub bound: f32,
}

/// The parts of model.json that inference relies on.
#[derive(Debug, Deserialize)]
pub struct Metadata {
    format: String,
    version: u32,
    features: Names,
    standardization: Standardisations,
    latent_features: usize,
    latent_z: usize,
    pub graphs: Graphs,
    networks: Networks,
    #[serde(default)]
    pub surface: SurfaceSteps,
    pub scale: Option<Scale>,
}

/// Where a model's files are read from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelSource {
    /// A folder holding model.json and the graphs it names.
    Dir(PathBuf),
    /// The model that was in `models/` when this binary was built.
    Shipped,
}

/// The shipped model's files, compiled in (cargo rebuilds when they change).
const SHIPPED: [(&str, &[u8]); 4] = [
    ("model.json", include_bytes!("../../models/model.json")),
    ("features.onnx", include_bytes!("../../models/features.onnx")),
    ("decoder.onnx", include_bytes!("../../models/decoder.onnx")),
    ("scale.onnx", include_bytes!("../../models/scale.onnx")),
];

impl ModelSource {
    /// The path that names `file` in messages (and on disk, for a folder).
    pub fn path(&self, file: &str) -> PathBuf {
        match self {
            ModelSource::Dir(dir) => dir.join(file),
            ModelSource::Shipped => Path::new("<shipped model>").join(file),
        }
    }

    /// The bytes of `file`.
    pub fn read(&self, file: &str) -> Result<Cow<'static, [u8]>> {
        let path = self.path(file);
        match self {
            ModelSource::Dir(_) => std::fs::read(&path).map(Cow::Owned).map_err(|e| Error::io(&path, e)),
            ModelSource::Shipped => SHIPPED
                .iter()
                .find(|(name, _)| *name == file)
                .map(|(_, bytes)| Cow::Borrowed(*bytes))
                .ok_or_else(|| Error::file(&path, "not compiled into this binary")),
        }
    }
}

/// One ONNX graph of a model: the path that names it and its bytes.
pub struct GraphFile {
    pub path: PathBuf,
    pub bytes: Cow<'static, [u8]>,
}

/// A model: where it comes from and its metadata, validated.
pub struct ModelFiles {
    pub source: ModelSource,
    pub metadata: Metadata,
}

impl ModelFiles {
    /// Reads the model in folder `dir` ([`ModelFiles::load`]).
    pub fn open(dir: &Path) -> Result<Self> {
        ModelFiles::load(ModelSource::Dir(dir.to_path_buf()))
    }

    /// Reads `model.json` and checks format, version, feature layout and sizes.
    pub fn load(source: ModelSource) -> Result<Self> {
        let path = source.path("model.json");
        let bytes = source.read("model.json")?;
        let text = std::str::from_utf8(&bytes).map_err(|e| Error::file(&path, format!("not UTF-8: {e}")))?;
        let metadata: Metadata = serde_json::from_str(text).map_err(|e| Error::file(&path, e.to_string()))?;
        let mismatch = |what: String| Err(Error::file(&path, what));
        if metadata.format != "learned-sss model" {
            return mismatch(format!("format '{}' is not a learned-sss model", metadata.format));
        }
        if metadata.version != METADATA_VERSION {
            return mismatch(format!(
                "model version {} (this build reads {METADATA_VERSION})",
                metadata.version
            ));
        }
        if metadata.features.names != FEATURES {
            return mismatch(format!(
                "feature layout {:?} does not match this build's {:?}",
                metadata.features.names, FEATURES
            ));
        }
        if metadata.latent_features != LATENT || metadata.latent_z != Z {
            return mismatch(format!(
                "latent sizes {} and {} (this build expects {LATENT} and {Z})",
                metadata.latent_features, metadata.latent_z
            ));
        }
        let has_scale = metadata.graphs.scale.is_some();
        if has_scale != metadata.networks.scale_net.is_some() || has_scale != metadata.scale.is_some() {
            return mismatch("graphs.scale, networks.scale_net and scale must come together".into());
        }
        if let Some(scale) = metadata.scale {
            if !(scale.bound.is_finite() && scale.bound > 0.0) {
                return mismatch(format!("scale.bound {}: want a positive finite bound", scale.bound));
            }
        }
        let surface = metadata.surface;
        if surface.steps > MAX_SURFACE_STEPS
            || !(surface.damping.is_finite() && surface.damping > 0.0)
            || !(surface.max_step.is_finite() && surface.max_step > 0.0)
        {
            return mismatch(format!(
                "surface steps {surface:?}: want at most {MAX_SURFACE_STEPS} steps, positive finite damping and max_step"
            ));
        }
        Ok(ModelFiles { source, metadata })
    }

    /// Per raw feature, the interval mean +/- `sigmas` std of the training
    /// split: inputs beyond it are extrapolation. Unbounded where model.json
    /// carries no statistics.
    pub fn training_range(&self, sigmas: f64) -> Vec<(f32, f32)> {
        let s = &self.metadata.standardization.features;
        (0..FEATURES.len())
            .map(|i| match (s.mean.get(i), s.std.get(i)) {
                (Some(&m), Some(&d)) => ((m - sigmas * d) as f32, (m + sigmas * d) as f32),
                _ => (f32::NEG_INFINITY, f32::INFINITY),
            })
            .collect()
    }

    fn graph(&self, file: &str) -> Result<GraphFile> {
        Ok(GraphFile {
            path: self.source.path(file),
            bytes: self.source.read(file)?,
        })
    }

    pub fn features_graph(&self) -> Result<GraphFile> {
        self.graph(&self.metadata.graphs.features.file)
    }

    pub fn decoder_graph(&self) -> Result<GraphFile> {
        self.graph(&self.metadata.graphs.decoder.file)
    }

    pub fn scale_graph(&self) -> Result<Option<GraphFile>> {
        self.metadata
            .graphs
            .scale
            .as_ref()
            .map(|g| self.graph(&g.file))
            .transpose()
    }

    /// The networks with the standardisation folded in, weights read from
    /// the ONNX initializers.
    pub fn networks(&self) -> Result<Nets> {
        let features_file = self.features_graph()?;
        let decoder_file = self.decoder_graph()?;
        let scale_file = self.scale_graph()?;
        let features = parse_onnx(&features_file.path, &features_file.bytes)?.tensors;
        let decoder = parse_onnx(&decoder_file.path, &decoder_file.bytes)?.tensors;
        let scale = scale_file
            .as_ref()
            .map(|f| parse_onnx(&f.path, &f.bytes))
            .transpose()?
            .unwrap_or_default();
        let (features_path, decoder_path) = (features_file.path, decoder_file.path);
        let scale_path = scale_file.map(|f| f.path);
        if let (Some(path), Some(s)) = (&scale_path, self.metadata.scale) {
            // The graph clips for ONNX Runtime, model.json's bound for the native backend: one number.
            if scale.clips != [[-s.bound, s.bound]] {
                return Err(Error::file(
                    path,
                    format!(
                        "the graph clips log_scale to {:?}; model.json's scale.bound is {}",
                        scale.clips, s.bound
                    ),
                ));
            }
        }
        let scale = scale.tensors;
        let tensors = |graph: &str| match (graph, &scale_path) {
            ("decoder", _) => (&decoder, &decoder_path),
            ("scale", Some(path)) => (&scale, path),
            _ => (&features, &features_path),
        };
        let get = |graph: &str, name: &str| -> Result<&Tensor> {
            let (map, path) = tensors(graph);
            map.get(name).ok_or_else(|| {
                Error::file(
                    path,
                    format!("no float initializer named '{name}' (model.json names it)"),
                )
            })
        };
        let network = |n: &Network, inputs: usize, outputs: usize| -> Result<Mlp> {
            let mut layers = Vec::new();
            let mut width = inputs;
            for l in &n.layers {
                let (w, b) = (get(&n.graph, &l.weight)?, get(&n.graph, &l.bias)?);
                let (_, path) = tensors(&n.graph);
                if w.dims.len() != 2 || w.dims[0] != width || b.dims != [w.dims[1]] {
                    return Err(Error::file(
                        path,
                        format!(
                            "'{}' has shape {:?} and '{}' {:?}; expected [{width}, out] and [out]",
                            l.weight, w.dims, l.bias, b.dims
                        ),
                    ));
                }
                // A NaN weight would not stop either backend: the native ReLU (f32::max)
                // would even hide it.
                for (name, t) in [(&l.weight, w), (&l.bias, b)] {
                    if let Some(i) = t.data.iter().position(|x| !x.is_finite()) {
                        return Err(Error::file(
                            path,
                            format!("'{name}' holds a non-finite value ({} at element {i})", t.data[i]),
                        ));
                    }
                }
                layers.push(Dense {
                    inputs: width,
                    outputs: w.dims[1],
                    weight: w.data.clone(),
                    bias: b.data.clone(),
                    activation: match l.activation.as_str() {
                        "relu" => Activation::Relu,
                        "sigmoid" => Activation::Sigmoid,
                        "linear" => Activation::Identity,
                        other => {
                            return Err(Error::file(
                                self.source.path("model.json"),
                                format!("unknown activation '{other}'"),
                            ))
                        }
                    },
                });
                width = w.dims[1];
            }
            if width != outputs || layers.is_empty() {
                return Err(Error::file(
                    self.source.path("model.json"),
                    format!("a network ends at width {width}, expected {outputs}"),
                ));
            }
            Ok(Mlp { layers })
        };
        // A standardisation vector of `len` values: a shorter one would index out of bounds in the fold.
        let vector = |graph: &str, name: &str, len: usize| -> Result<&Tensor> {
            let t = get(graph, name)?;
            if t.data.len() == len {
                Ok(t)
            } else {
                let (_, path) = tensors(graph);
                Err(Error::file(
                    path,
                    format!("'{name}' has shape {:?}; expected [{len}]", t.dims),
                ))
            }
        };
        let mut feature_net = network(&self.metadata.networks.feature_net, FEATURES.len(), LATENT)?;
        let absorption_net = network(&self.metadata.networks.absorption_net, LATENT, 1)?;
        let mut decoder_net = network(&self.metadata.networks.decoder, LATENT + Z, EXIT)?;
        let s = &self.metadata.standardization;
        let (mean, std) = (
            vector("features", &s.features.initializers.mean, FEATURES.len())?,
            vector("features", &s.features.initializers.std, FEATURES.len())?,
        );
        feature_net.layers[0].fold_input_standardisation(&mean.data, &std.data);
        let scale_net = match &self.metadata.networks.scale_net {
            Some(n) => {
                // Input [features | latent]; the scale graph standardises the
                // features with its own copy of the statistics, the latent not at all.
                let mut net = network(n, FEATURES.len() + LATENT, 1)?;
                let (mean, std) = (
                    vector("scale", &s.features.initializers.mean, FEATURES.len())?,
                    vector("scale", &s.features.initializers.std, FEATURES.len())?,
                );
                let mean: Vec<f32> = mean.data.iter().copied().chain([0.0; LATENT]).collect();
                let std: Vec<f32> = std.data.iter().copied().chain([1.0; LATENT]).collect();
                net.layers[0].fold_input_standardisation(&mean, &std);
                Some(net)
            }
            None => None,
        };
        let (mean, std) = (
            vector("decoder", &s.exit.initializers.mean, EXIT)?,
            vector("decoder", &s.exit.initializers.std, EXIT)?,
        );
        decoder_net
            .layers
            .last_mut()
            .expect("non-empty")
            .fold_output_destandardisation(&mean.data, &std.data);
        Ok(Nets {
            feature_net,
            absorption_net,
            decoder: decoder_net,
            scale_net,
        })
    }
}

//! The training set (section 4, "Training dataset", "Polynomial path tracer").
//!
//! Each incident configuration: a shape instance, a point uniform by area, a
//! cosine-weighted direction, eta ~ U(1, 1.5), alpha_eff' ~ U(0, 1) and
//! g ~ U(0, 0.95); the descriptor fitted there and rotated into the incident
//! frame; K exits of the random walk *inside the polynomial* and an absorption
//! estimate from N paths. Everything a sample needs to be re-traced is in its
//! config row, and every config draws from its own counter-based stream, so a
//! seed gives byte-identical shards whatever the thread count.
//!
//! Deviations from the paper, documented: the kernel size is set per config by
//! R / sigma_n log-uniform in [`GenParams::ratio_range`] (R the instance's
//! bounding radius), which fixes sigma_t; the walk starts on the polynomial's
//! own normal (the authors align it with the shading normal before tracing).

pub mod shapes;
mod shard;

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{DMat3, DVec3};
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use rayon::prelude::*;

use crate::descriptor::fit::{fit, FitOptions, PointCloud};
use crate::descriptor::{frame_from_z, incident_frame};
use crate::error::{Error, Result};
use crate::geometry::{SurfaceSampler, TriangleMesh};
use crate::medium::{mad, reduced_albedo_from_effective, Medium};
use crate::random::stream;
use crate::volpath::walk::enter;
use crate::volpath::{trace_path, PathOutcome, PolyBoundary, WalkMedium};

pub use shard::{write_manifest, ShardStats};

/// The incident frame that features and exits are written in; the format
/// version of shards and manifest says which.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// [`incident_frame`]: x along the descriptor normal's part across z (format 2).
    Normal,
    /// The frame of z alone, as the authors build it (format 1: data/v2's).
    Authors,
}

parse_by_name!(Frame, "frame");

impl Frame {
    pub const ALL: [Frame; 2] = [Frame::Normal, Frame::Authors];

    pub fn name(self) -> &'static str {
        match self {
            Frame::Normal => "normal",
            Frame::Authors => "authors",
        }
    }

    /// Format version of shards and manifest written in this frame.
    pub fn version(self) -> u32 {
        match self {
            Frame::Normal => 2,
            Frame::Authors => 1,
        }
    }

    /// World from local for the refracted direction `z` and the descriptor's normal `n`.
    fn world_from_local(self, z: DVec3, n: DVec3) -> DMat3 {
        match self {
            Frame::Normal => incident_frame(z, n),
            Frame::Authors => frame_from_z(z),
        }
    }

    /// What manifest.json says the coefficients are.
    pub(crate) fn features_note(self) -> &'static str {
        match self {
            Frame::Normal => "c1..c20 of P in the scaled incident frame (z = refracted direction, x along the normal's part across z, so c3 = 0 and c2 >= 0), alpha_eff', g, 2 (eta - 1.25); raw, standardise with statistics.train",
            Frame::Authors => "c1..c20 of P in the scaled incident frame (z = refracted direction), alpha_eff', g, 2 (eta - 1.25); raw, standardise with statistics.train",
        }
    }
}

/// Feature columns, in REFERENCE.md's layout: the 20 coefficients of P in the
/// scaled incident frame, alpha_eff', g and 2 (eta - 1.25). Coefficients,
/// alpha_eff' and g are stored raw; training standardises them with the
/// per-column statistics of the training split in the manifest.
pub const FEATURES: [&str; 23] = [
    "c1",
    "c2",
    "c3",
    "c4",
    "c5",
    "c6",
    "c7",
    "c8",
    "c9",
    "c10",
    "c11",
    "c12",
    "c13",
    "c14",
    "c15",
    "c16",
    "c17",
    "c18",
    "c19",
    "c20",
    "albedo_eff",
    "g",
    "eta_feature",
];

/// Columns of `configs.npy` (f64), one row per config that produced samples.
pub const CONFIG_COLUMNS: [&str; 22] = [
    "config",
    "instance",
    "family",
    "split",
    "x",
    "y",
    "z",
    "dx",
    "dy",
    "dz",
    "nx",
    "ny",
    "nz",
    "eta",
    "albedo_eff",
    "g",
    "albedo",
    "sigma_t",
    "sigma_n",
    "absorption",
    "dropped_unscattered",
    "capped",
];

/// Parameters of a generation run (all recorded in the manifest).
#[derive(Clone, Debug)]
pub struct GenParams {
    pub configs: usize,
    pub seed: u64,
    /// K: exits recorded per config (paper: 16).
    pub exits_per_config: usize,
    /// N: paths of the absorption estimate (paper: 1024; default 64, see README).
    pub absorption_paths: usize,
    /// Configs drawn on one shape instance (which shares its point cloud).
    pub configs_per_instance: usize,
    /// Configs per shard file set.
    pub shard_configs: usize,
    /// Range of R / sigma_n (R: the instance's bounding radius), log-uniform.
    pub ratio_range: (f64, f64),
    /// Every `validation_every`-th procedural instance goes to validation.
    pub validation_every: usize,
    /// An evaluation set: every instance is validation, and the evaluation
    /// meshes (never allowed in a training set) are accepted.
    pub evaluation: bool,
    /// User meshes (closed).
    pub meshes: Vec<TrainingMesh>,
    /// User meshes that were skipped, with the reason.
    pub skipped_meshes: Vec<String>,
    /// The incident frame of features and exits.
    pub frame: Frame,
}

impl GenParams {
    pub fn new(configs: usize, seed: u64) -> Self {
        GenParams {
            configs,
            seed,
            exits_per_config: 16,
            absorption_paths: 64,
            configs_per_instance: 64,
            shard_configs: 8192,
            ratio_range: (1.0, 64.0),
            validation_every: 10,
            evaluation: false,
            meshes: Vec::new(),
            skipped_meshes: Vec::new(),
            frame: Frame::Normal,
        }
    }

    fn validate(&self) -> Result<()> {
        let positive = |name: &'static str, v: usize| {
            if v == 0 {
                Err(Error::InvalidParameter {
                    name,
                    value: 0.0,
                    expected: "at least 1",
                })
            } else {
                Ok(())
            }
        };
        positive("configs", self.configs)?;
        positive("exits_per_config", self.exits_per_config)?;
        positive("absorption_paths", self.absorption_paths)?;
        // Each config's exits and paths are held in memory at once.
        for (name, v) in [
            ("exits", self.exits_per_config),
            ("absorption_paths", self.absorption_paths),
        ] {
            if v > MAX_PER_CONFIG {
                return Err(Error::Other(format!(
                    "--{} {v}: expected 1 to {MAX_PER_CONFIG}",
                    name.replace('_', "-")
                )));
            }
        }
        positive("configs_per_instance", self.configs_per_instance)?;
        positive("validation_every", self.validation_every)?;
        if self.shard_configs == 0 || !self.shard_configs.is_multiple_of(self.configs_per_instance) {
            return Err(Error::Other(format!(
                "shard size {} must be a positive multiple of configs per instance {}",
                self.shard_configs, self.configs_per_instance
            )));
        }
        Ok(())
    }
}

/// A user mesh of the shape set.
#[derive(Clone, Debug)]
pub struct TrainingMesh {
    pub mesh: TriangleMesh,
    /// Held out: its instances go to the validation split.
    pub validation: bool,
}

/// Roles of the random streams ([`stream`]), keyed with the instance or config index.
const ROLE_INSTANCE: u64 = 1;
const ROLE_CONFIG: u64 = 2;
const ROLE_CLOUD: u64 = 3;

/// Paths tried per config before giving up on K exits (low albedo rarely exits).
const MAX_ATTEMPTS_PER_EXIT: usize = 32;

/// Samples of one instance, in config order.
#[derive(Default)]
pub struct Rows {
    pub features: Vec<f32>,
    pub exits: Vec<f32>,
    pub absorption: Vec<f32>,
    pub config_index: Vec<i64>,
    pub split: Vec<u8>,
    pub configs: Vec<f64>,
    pub instances: Vec<String>,
    pub skipped_configs: usize,
}

impl Rows {
    fn append(&mut self, other: Rows) {
        self.features.extend(other.features);
        self.exits.extend(other.exits);
        self.absorption.extend(other.absorption);
        self.config_index.extend(other.config_index);
        self.split.extend(other.split);
        self.configs.extend(other.configs);
        self.instances.extend(other.instances);
        self.skipped_configs += other.skipped_configs;
    }

    pub fn samples(&self) -> usize {
        self.absorption.len()
    }
}

/// Generates instance `instance` and all its configs.
fn generate_instance(params: &GenParams, instance: usize) -> Result<Rows> {
    let mut rng = stream(params.seed, ROLE_INSTANCE, instance as u64);
    let use_mesh = !params.meshes.is_empty() && rng.random::<bool>();
    let (family, validation, shape) = if use_mesh {
        let user = &params.meshes[rng.random_range(0..params.meshes.len())];
        (
            shapes::FAMILIES.len() as f64,
            params.evaluation || user.validation,
            shapes::mesh_instance(&user.mesh, &mut rng),
        )
    } else {
        let (family, shape) = shapes::procedural_instance(&mut rng)?;
        (
            family as f64,
            params.evaluation || instance % params.validation_every == params.validation_every - 1,
            shape,
        )
    };
    let mesh = &shape.mesh;
    let sampler = SurfaceSampler::new(mesh);
    let radius = f64::from(shapes::bounding_sphere(mesh).1);
    // One octave of sigma_n per instance, so that one point cloud (sampled for
    // the octave's smallest kernel) serves all its configs.
    let (lo, hi) = (params.ratio_range.0.ln(), params.ratio_range.1.ln());
    let octaves = ((hi - lo) / std::f64::consts::LN_2).ceil().max(1.0) as usize;
    let octave = rng.random_range(0..octaves);
    let ratio_hi = (hi - octave as f64 * std::f64::consts::LN_2).max(lo);
    let ratio_lo = (ratio_hi - std::f64::consts::LN_2).max(lo);
    let cloud = PointCloud::sample(
        mesh,
        radius / ratio_hi.exp(),
        stream(params.seed, ROLE_CLOUD, instance as u64).random(),
    )?;

    let mut rows = Rows::default();
    rows.instances.push(format!(
        "{instance}\t{}\t{:?}",
        shape.source,
        shape.world_from_object.to_cols_array()
    ));
    let first = instance * params.configs_per_instance;
    let last = (first + params.configs_per_instance).min(params.configs);
    for config in first..last {
        let mut rng = stream(params.seed, ROLE_CONFIG, config as u64);
        let sigma_n = radius / rng.random_range(ratio_lo..=ratio_hi).exp();
        let s = sampler.sample(mesh, [rng.random(), rng.random(), rng.random()]);
        let x = s.position.as_dvec3();
        let eta = rng.random_range(1.0..1.5);
        let albedo_eff = rng.random_range(0.0..1.0);
        let g = rng.random_range(0.0..0.95);
        let world = fit(&cloud, x, sigma_n, DMat3::IDENTITY, &FitOptions::PAPER)?.poly;
        let Some(n) = world.gradient(DVec3::ZERO).try_normalize() else {
            rows.skipped_configs += 1;
            continue;
        };
        let d = -cosine_direction(n, [rng.random(), rng.random()]);
        let world_from_local = params.frame.world_from_local(enter(d, n, eta)?, n);
        let poly = world.rotated(world_from_local);
        // sigma_n = 2 MAD / sigma_t' (Eq. 16) fixes sigma_t' and so sigma_t.
        let reduced = reduced_albedo_from_effective(albedo_eff);
        let albedo = crate::medium::albedo_from_reduced(reduced, g);
        let sigma_t = 2.0 * mad(reduced, albedo_eff, g) / sigma_n / (1.0 - g * albedo);
        let medium = Medium::new(sigma_t, albedo, g)?;
        let walk = WalkMedium::new(sigma_t * sigma_n, albedo, g, eta)?;

        let boundary = PolyBoundary { poly };
        let start = DVec3::Z * 1e-9;
        let (mut absorbed, mut exited, mut unscattered, mut capped) = (0usize, 0usize, 0usize, 0usize);
        let mut exits = Vec::with_capacity(params.exits_per_config);
        let max_attempts = params
            .absorption_paths
            .max(MAX_ATTEMPTS_PER_EXIT * params.exits_per_config);
        let mut attempts = 0;
        while attempts < params.absorption_paths || (exits.len() < params.exits_per_config && attempts < max_attempts) {
            let counted = attempts < params.absorption_paths;
            attempts += 1;
            match trace_path(&boundary, &walk, start, DVec3::Z, &mut rng) {
                PathOutcome::Exit { position, .. } => {
                    exited += usize::from(counted);
                    if exits.len() < params.exits_per_config {
                        exits.push(position);
                    }
                }
                PathOutcome::Absorbed { .. } => absorbed += usize::from(counted),
                PathOutcome::Unscattered { .. } => unscattered += usize::from(counted),
                PathOutcome::Capped | PathOutcome::Leaked => capped += usize::from(counted),
            }
        }
        if absorbed + exited == 0 || exits.is_empty() {
            rows.skipped_configs += 1;
            continue;
        }
        let absorption = absorbed as f64 / (absorbed + exited) as f64;
        let coefficients = poly.to_f32();
        for e in &exits {
            rows.features.extend_from_slice(&coefficients);
            rows.features
                .extend([albedo_eff as f32, g as f32, (2.0 * (eta - 1.25)) as f32]);
            rows.exits.extend(e.as_vec3().to_array());
            rows.absorption.push(absorption as f32);
            rows.config_index.push(config as i64);
            rows.split.push(u8::from(validation));
        }
        let n_paths = params.absorption_paths as f64;
        rows.configs.extend([
            config as f64,
            instance as f64,
            family,
            f64::from(u8::from(validation)),
            x.x,
            x.y,
            x.z,
            d.x,
            d.y,
            d.z,
            n.x,
            n.y,
            n.z,
            eta,
            albedo_eff,
            g,
            medium.albedo,
            medium.sigma_t,
            sigma_n,
            absorption,
            unscattered as f64 / n_paths,
            capped as f64 / n_paths,
        ]);
    }
    debug_assert_eq!(rows.features.len(), rows.samples() * FEATURES.len());
    Ok(rows)
}

/// A cosine-weighted direction about unit `n` (Malley's method).
fn cosine_direction(n: DVec3, u: [f64; 2]) -> DVec3 {
    let r = u[0].sqrt();
    let phi = std::f64::consts::TAU * u[1];
    let z = (1.0 - u[0]).max(0.0).sqrt();
    (frame_from_z(n) * DVec3::new(r * phi.cos(), r * phi.sin(), z)).normalize()
}

/// Most exits and absorption paths per config (the evaluation sets use 16 384 exits).
pub const MAX_PER_CONFIG: usize = 1 << 20;

fn shard_name(index: usize) -> String {
    format!("shard-{index:05}")
}

/// Generates (or completes) the data set in `out`: finished shards are kept,
/// unfinished ones are regenerated, and the manifest is rewritten at the end.
pub fn generate(params: &GenParams, out: &Path) -> Result<Vec<ShardStats>> {
    params.validate()?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    shard::remove_partial(out)?;
    let shards = params.configs.div_ceil(params.shard_configs);
    let run = shard::run_parameters(params);
    let (done, todo): (Vec<usize>, Vec<usize>) = (0..shards).partition(|&s| out.join(shard_name(s)).is_dir());
    // A finished shard of another run would be kept as it is: refuse before any work.
    for &s in &done {
        ShardStats::read(&out.join(shard_name(s)), &run)?;
    }
    let remaining: usize = todo
        .iter()
        .map(|&s| params.shard_configs.min(params.configs - s * params.shard_configs))
        .sum();
    let bar = ProgressBar::new(remaining as u64).with_style(
        ProgressStyle::with_template("gen-data {bar:40} {pos}/{len} configs {per_sec} eta {eta}").expect("template"),
    );
    let start = Instant::now();
    for &s in &todo {
        let instances_per_shard = params.shard_configs / params.configs_per_instance;
        let first = s * instances_per_shard;
        let last = (first + instances_per_shard).min(params.configs.div_ceil(params.configs_per_instance));
        let parts: Vec<Rows> = (first..last)
            .into_par_iter()
            .map(|i| {
                let rows = generate_instance(params, i);
                bar.inc(
                    params
                        .configs_per_instance
                        .min(params.configs - i * params.configs_per_instance) as u64,
                );
                rows
            })
            .collect::<Result<_>>()?;
        let mut rows = Rows::default();
        for part in parts {
            rows.append(part);
        }
        shard::write_shard(&out.join(shard_name(s)), &rows, &run)?;
    }
    bar.finish_and_clear();
    let stats = (0..shards)
        .map(|s| ShardStats::read(&out.join(shard_name(s)), &run))
        .collect::<Result<Vec<_>>>()?;
    write_manifest(out, params, &stats)?;
    if !todo.is_empty() {
        let seconds = start.elapsed().as_secs_f64();
        log::info!(
            "generated {} shards ({remaining} configs) in {seconds:.1} s: {:.1} configs/s",
            todo.len(),
            remaining as f64 / seconds
        );
    }
    Ok(stats)
}

/// Adds the meshes of `dir` (`--meshes`) to `params`: closed ones are used, open
/// or broken ones skipped and listed in `params.skipped_meshes`. Refuses the
/// evaluation folder unless `params.evaluation`.
pub fn add_mesh_dir(params: &mut GenParams, dir: &Path) -> Result<()> {
    let canonical = dir.canonicalize().map_err(|e| Error::io(dir, e))?;
    if !params.evaluation && canonical.file_name().is_some_and(|n| n == "eval") {
        return Err(Error::file(dir, "evaluation meshes must never enter a training set"));
    }
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "obj" | "gltf" | "glb"))
        })
        .collect();
    paths.sort();
    let first = params.meshes.len();
    for path in &paths {
        match crate::geometry::load::load_mesh(path).and_then(|m| m.require_closed().map(|()| m)) {
            Ok(mesh) => params.meshes.push(TrainingMesh {
                mesh,
                validation: false,
            }),
            Err(e) => params.skipped_meshes.push(e.to_string()),
        }
    }
    // Hold out the last mesh (by name) for validation when there are several.
    if params.meshes.len() - first > 1 {
        params.meshes.last_mut().expect("non-empty").validation = true;
    }
    Ok(())
}

//! Shards and the manifest: written to a temporary name and renamed into
//! place, so a killed run leaves finished shards and nothing half-written.

use std::io::Seek;
use std::path::Path;

use ndarray_npy::npy::header::Header;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::{GenParams, Rows, CONFIG_COLUMNS, FEATURES};
use crate::error::{Error, Result};
use crate::io::write_atomically;

/// Running moments of one group of columns over the training split.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Moments {
    pub count: u64,
    pub sum: Vec<f64>,
    pub sum_sq: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

impl Moments {
    fn new(columns: usize) -> Self {
        Moments {
            count: 0,
            sum: vec![0.0; columns],
            sum_sq: vec![0.0; columns],
            // Finite identities (JSON has no infinity) for an empty split.
            min: vec![f64::MAX; columns],
            max: vec![f64::MIN; columns],
        }
    }

    fn add_row(&mut self, row: &[f32]) {
        self.count += 1;
        for (k, &v) in row.iter().enumerate() {
            let v = f64::from(v);
            self.sum[k] += v;
            self.sum_sq[k] += v * v;
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
        }
    }

    fn merge(&mut self, other: &Moments) {
        self.count += other.count;
        for k in 0..self.sum.len() {
            self.sum[k] += other.sum[k];
            self.sum_sq[k] += other.sum_sq[k];
            self.min[k] = self.min[k].min(other.min[k]);
            self.max[k] = self.max[k].max(other.max[k]);
        }
    }

    fn summary(&self, names: &[&str]) -> serde_json::Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| (s / n - m * m).max(0.0).sqrt())
            .collect();
        serde_json::json!({ "columns": names, "count": self.count, "mean": mean, "std": std, "min": self.min, "max": self.max })
    }
}

/// What a finished shard holds (its `stats.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ShardStats {
    pub version: u32,
    pub samples: usize,
    pub configs: usize,
    pub skipped_configs: usize,
    pub train_samples: usize,
    pub validation_samples: usize,
    pub features: Moments,
    pub exits: Moments,
    pub absorption: Moments,
    /// The run that wrote it ([`run_parameters`]), so that a resume with other
    /// parameters cannot mix its shards with these; null in shards written
    /// before it was recorded.
    #[serde(default)]
    pub run: serde_json::Value,
}

impl ShardStats {
    fn of(rows: &Rows, run: &serde_json::Value) -> Self {
        let mut stats = ShardStats {
            version: run["version"].as_u64().expect("run_parameters has a version") as u32,
            samples: rows.samples(),
            configs: rows.configs.len() / CONFIG_COLUMNS.len(),
            skipped_configs: rows.skipped_configs,
            train_samples: 0,
            validation_samples: 0,
            features: Moments::new(FEATURES.len()),
            exits: Moments::new(3),
            absorption: Moments::new(1),
            run: run.clone(),
        };
        for i in 0..rows.samples() {
            if rows.split[i] != 0 {
                stats.validation_samples += 1;
                continue;
            }
            stats.train_samples += 1;
            stats
                .features
                .add_row(&rows.features[i * FEATURES.len()..(i + 1) * FEATURES.len()]);
            stats.exits.add_row(&rows.exits[i * 3..i * 3 + 3]);
            stats.absorption.add_row(&rows.absorption[i..i + 1]);
        }
        stats
    }

    /// The shard's stats, refused unless written in this run's format and,
    /// where the shard records them, with this run's parameters (`run`).
    pub fn read(dir: &Path, run: &serde_json::Value) -> Result<Self> {
        let path = dir.join("stats.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let stats: ShardStats = serde_json::from_str(&text).map_err(|e| Error::file(&path, e.to_string()))?;
        if u64::from(stats.version) != run["version"] {
            return Err(Error::file(
                &path,
                format!("shard version {} (this run writes {})", stats.version, run["version"]),
            ));
        }
        if !stats.run.is_null() && stats.run != *run {
            let differ = |key: &str| {
                let (old, new) = (&stats.run[key], &run[key]);
                match (old.as_object(), new.as_object()) {
                    (Some(o), Some(n)) => o
                        .keys()
                        .chain(n.keys().filter(|k| !o.contains_key(*k)))
                        .filter(|k| o.get(*k) != n.get(*k))
                        .map(|k| {
                            format!(
                                "{k} {}, now {}",
                                o.get(k).unwrap_or(&Value::Null),
                                n.get(k).unwrap_or(&Value::Null)
                            )
                        })
                        .collect(),
                    _ if old != new => vec![format!("{key} {old}, now {new}")],
                    _ => vec![],
                }
            };
            let changes: Vec<String> = ["seed", "parameters"].iter().flat_map(|k| differ(k)).collect();
            return Err(Error::file(
                dir,
                format!(
                    "written by a run with other parameters ({}): delete it, or resume with the parameters it was made with",
                    changes.join("; ")
                ),
            ));
        }
        let rows = [stats.samples];
        for (name, dtype, shape) in [
            ("features.npy", "<f4", [stats.samples, FEATURES.len()].as_slice()),
            ("exits.npy", "<f4", &[stats.samples, 3]),
            ("absorption.npy", "<f4", &rows),
            ("config_index.npy", "<i8", &rows),
            ("split.npy", "|u1", &rows),
            ("configs.npy", "<f8", &[stats.configs, CONFIG_COLUMNS.len()]),
        ] {
            check_npy(&dir.join(name), dtype, shape)?;
        }
        Ok(stats)
    }
}

/// Checks that a finished shard's array has the dtype this writer gives it, the
/// shape its stats.json records and all of its bytes: a file cut short after
/// the shard was renamed into place (a full disk, an interrupted copy) or
/// replaced would otherwise be kept by a resume.
fn check_npy(path: &Path, dtype: &str, shape: &[usize]) -> Result<()> {
    let bad = |message: String| Error::file(path, format!("{message}; delete the shard to regenerate it"));
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let header = Header::from_reader(&mut file).map_err(|e| bad(format!("unreadable .npy header ({e})")))?;
    if header.type_descriptor.as_string().map(String::as_str) != Some(dtype) {
        return Err(bad(format!("dtype {}, expected '{dtype}'", header.type_descriptor)));
    }
    if header.shape != shape {
        return Err(bad(format!(
            "shape {:?}, but its stats.json describes {shape:?}",
            header.shape
        )));
    }
    // The dtype is a numpy type string such as '<f4': the item size is its number.
    let item: u64 = dtype[2..].parse().expect("the dtypes above end in their size");
    let data_start = file.stream_position().map_err(|e| Error::io(path, e))?;
    let expected = data_start + item * shape.iter().product::<usize>() as u64;
    let actual = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if actual != expected {
        return Err(bad(format!(
            "{actual} bytes, where its shape {shape:?} takes {expected}"
        )));
    }
    Ok(())
}

fn npy<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(
    path: &Path,
    array: &ndarray::Array<A, D>,
) -> Result<()> {
    ndarray_npy::write_npy(path, array).map_err(|e| Error::file(path, e.to_string()))
}

fn shape_error(e: ndarray::ShapeError) -> Error {
    Error::Other(format!("shard arrays have inconsistent lengths: {e}"))
}

/// Writes one shard directory atomically: files go to `.name.tmp`, which is renamed.
pub fn write_shard(dir: &Path, rows: &Rows, run: &serde_json::Value) -> Result<()> {
    let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("shard");
    let tmp = dir.with_file_name(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let n = rows.samples();
    let features = ndarray::Array2::from_shape_vec((n, FEATURES.len()), rows.features.clone()).map_err(shape_error)?;
    let exits = ndarray::Array2::from_shape_vec((n, 3), rows.exits.clone()).map_err(shape_error)?;
    let configs = ndarray::Array2::from_shape_vec(
        (rows.configs.len() / CONFIG_COLUMNS.len(), CONFIG_COLUMNS.len()),
        rows.configs.clone(),
    )
    .map_err(shape_error)?;
    npy(&tmp.join("features.npy"), &features)?;
    npy(&tmp.join("exits.npy"), &exits)?;
    npy(
        &tmp.join("absorption.npy"),
        &ndarray::Array1::from(rows.absorption.clone()),
    )?;
    npy(
        &tmp.join("config_index.npy"),
        &ndarray::Array1::from(rows.config_index.clone()),
    )?;
    npy(&tmp.join("split.npy"), &ndarray::Array1::from(rows.split.clone()))?;
    npy(&tmp.join("configs.npy"), &configs)?;
    let instances = tmp.join("instances.tsv");
    std::fs::write(&instances, rows.instances.join("\n") + "\n").map_err(|e| Error::io(&instances, e))?;
    let stats = tmp.join("stats.json");
    let json = serde_json::to_string_pretty(&ShardStats::of(rows, run)).expect("stats serialise");
    std::fs::write(&stats, json).map_err(|e| Error::io(&stats, e))?;
    std::fs::rename(&tmp, dir).map_err(|e| Error::io(dir, e))
}

/// Removes temporaries of shards that a killed run left behind.
pub fn remove_partial(out: &Path) -> Result<()> {
    for entry in std::fs::read_dir(out).map_err(|e| Error::io(out, e))? {
        let path = entry.map_err(|e| Error::io(out, e))?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with(".shard-") && name.ends_with(".tmp") {
            std::fs::remove_dir_all(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// What a run's shards depend on: format version, seed and generation
/// parameters. It opens the manifest and is recorded in every shard.
pub fn run_parameters(params: &GenParams) -> serde_json::Value {
    serde_json::json!({
        "version": params.frame.version(),
        "seed": params.seed,
        "parameters": {
            "configs": params.configs,
            "exits_per_config": params.exits_per_config,
            "absorption_paths": params.absorption_paths,
            "configs_per_instance": params.configs_per_instance,
            "shard_configs": params.shard_configs,
            "ratio_range": [params.ratio_range.0, params.ratio_range.1],
            "validation_every": params.validation_every,
            "evaluation": params.evaluation,
            "march_step": crate::volpath::boundary::MARCH_STEP,
            "max_bounces": crate::volpath::MAX_BOUNCES,
            "procedural_families": super::shapes::FAMILIES,
            "meshes": params.meshes.iter().map(|m| serde_json::json!({"name": m.mesh.name, "validation": m.validation})).collect::<Vec<_>>(),
            "skipped_meshes": params.skipped_meshes,
        }
    })
}

/// Writes `manifest.json`: version, seed, parameters, counts and the per-column
/// statistics of the training split.
pub fn write_manifest(out: &Path, params: &GenParams, shards: &[ShardStats]) -> Result<()> {
    let mut features = Moments::new(FEATURES.len());
    let mut exits = Moments::new(3);
    let mut absorption = Moments::new(1);
    for s in shards {
        features.merge(&s.features);
        exits.merge(&s.exits);
        absorption.merge(&s.absorption);
    }
    let sum = |f: fn(&ShardStats) -> usize| shards.iter().map(f).sum::<usize>();
    let mut manifest = run_parameters(params);
    manifest["generator"] = "sss gen-data".into();
    let rest = serde_json::json!({
        "layout": {
            "features": FEATURES,
            "features_note": params.frame.features_note(),
            "exits": "exit position in the scaled incident frame (units of sigma_n), f32 [n, 3]",
            "absorption": "absorbed / (absorbed + exited) over the absorption paths of the sample's config, f32 [n]",
            "config_index": "global config index of each sample, i64 [n]; its row in configs.npy has the same 'config'",
            "split": "0 = train, 1 = validation (by shape instance), u8 [n]",
            "configs": CONFIG_COLUMNS,
        },
        "shards": shards.iter().enumerate().map(|(i, s)| serde_json::json!({
            "name": super::shard_name(i), "samples": s.samples, "configs": s.configs,
            "train_samples": s.train_samples, "validation_samples": s.validation_samples,
        })).collect::<Vec<_>>(),
        "counts": {
            "samples": sum(|s| s.samples),
            "configs": sum(|s| s.configs),
            "skipped_configs": sum(|s| s.skipped_configs),
            "train_samples": sum(|s| s.train_samples),
            "validation_samples": sum(|s| s.validation_samples),
        },
        "statistics": {
            "train": {
                "features": features.summary(&FEATURES),
                "exits": exits.summary(&["x", "y", "z"]),
                "absorption": absorption.summary(&["absorption"]),
            }
        }
    });
    for (key, value) in rest.as_object().expect("an object") {
        manifest[key] = value.clone();
    }
    let path = out.join("manifest.json");
    write_atomically(&path, |tmp| {
        std::fs::write(
            tmp,
            serde_json::to_string_pretty(&manifest).expect("manifest serialises"),
        )
        .map_err(|e| Error::io(tmp, e))
    })
}

//! Both inference backends against each other and against the JAX outputs saved
//! at export, on random and on real features; and every kind of bad input.
//!
//! The model is the shipped one in `models/` (SSS_MODEL_DIR overrides it).

use std::path::{Path, PathBuf};

use glam::DVec3;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use sss::descriptor::{Cubic, N_COEFFS};
use sss::inference::onnx_weights::read_graph;
use sss::inference::{BssrdfModel, NativeBackend, OrtBackend, EXIT, LATENT, Z};

/// Largest accepted difference on latent features, absorption and exits,
/// absolute up to magnitude 1 and relative beyond (see `max_diff`).
const TOLERANCE: f32 = 1e-4;

fn model_dir() -> PathBuf {
    std::env::var_os("SSS_MODEL_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("models"))
}

fn backends() -> (NativeBackend, OrtBackend) {
    let dir = model_dir();
    (NativeBackend::load(&dir).unwrap(), OrtBackend::load(&dir, 2).unwrap())
}

/// max |a - b| / max(1, |a|): float32 rounding of a 64-term dot product grows
/// with the magnitude of its terms, so exits tens of sigma_n away (inputs at
/// +-3 std) are compared relatively.
fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(1.0))
        .fold(0.0, f32::max)
}

fn read(npz: &mut ndarray_npy::NpzReader<std::fs::File>, name: &str) -> Vec<f32> {
    let array: Array2<f32> = npz.by_name(name).unwrap_or_else(|e| panic!("parity.npz: {name}: {e}"));
    array.into_raw_vec_and_offset().0
}

/// Both backends reproduce the JAX outputs saved by the exporter.
#[test]
fn parity_with_jax() {
    let file = std::fs::File::open(model_dir().join("parity.npz")).unwrap();
    let mut npz = ndarray_npy::NpzReader::new(file).unwrap();
    let (features, z) = (read(&mut npz, "features.npy"), read(&mut npz, "z.npy"));
    let (latent, absorption, exit) = (
        read(&mut npz, "latent.npy"),
        read(&mut npz, "absorption.npy"),
        read(&mut npz, "exit.npy"),
    );
    let rows = absorption.len();
    let (mut native, mut ort) = backends();
    for model in [&mut native as &mut dyn BssrdfModel, &mut ort] {
        let (mut l, mut a, mut e) = (vec![0.0; rows * LATENT], vec![0.0; rows], vec![0.0; rows * EXIT]);
        model.shade(&features, &mut l, &mut a).unwrap();
        model.decode(&latent, &z, &mut e).unwrap();
        let name = model.name();
        assert!(
            max_diff(&l, &latent) <= TOLERANCE,
            "{name}: latent off by {}",
            max_diff(&l, &latent)
        );
        assert!(
            max_diff(&a, &absorption) <= TOLERANCE,
            "{name}: absorption off by {}",
            max_diff(&a, &absorption)
        );
        assert!(
            max_diff(&e, &exit) <= TOLERANCE,
            "{name}: exit off by {}",
            max_diff(&e, &exit)
        );
    }
    // The scale net, where the model has one (jax_train/scale.py).
    let shipped_scale = npz.names().unwrap().iter().any(|n| n == "log_scale");
    assert_eq!(native.rescales(), shipped_scale);
    assert_eq!(ort.rescales(), shipped_scale);
    if shipped_scale {
        let log_scale = read(&mut npz, "log_scale.npy");
        for model in [&mut native as &mut dyn BssrdfModel, &mut ort] {
            let mut s = vec![0.0; rows];
            model.log_scale(&features, &latent, &mut s).unwrap();
            let d = max_diff(&s, &log_scale);
            assert!(d <= TOLERANCE, "{}: log_scale off by {d}", model.name());
        }
    }
    // The surface steps, which the caller applies to decoded exits, against JAX's.
    let surface_exit = read(&mut npz, "surface_exit.npy");
    let surface = native.surface();
    assert_eq!(surface, ort.surface());
    let stepped: Vec<f32> = features
        .chunks_exact(23)
        .zip(exit.chunks_exact(EXIT))
        .flat_map(|(f, e)| {
            let poly = Cubic::from_f32(f[..N_COEFFS].try_into().unwrap());
            let local = DVec3::new(f64::from(e[0]), f64::from(e[1]), f64::from(e[2]));
            surface.apply(&poly, local).as_vec3().to_array()
        })
        .collect();
    assert!(
        max_diff(&stepped, &surface_exit) <= TOLERANCE,
        "surface steps off by {}",
        max_diff(&stepped, &surface_exit)
    );
}

/// Native vs ONNX Runtime on `features` rows with random z; returns the max
/// differences of latent, absorption, exit and log scale.
fn compare(features: &[f32], seed: u64) -> [f32; 4] {
    let rows = features.len() / 23;
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let z: Vec<f32> = (0..rows * Z).map(|_| rng.random_range(-3.0..3.0)).collect();
    let (mut native, mut ort) = backends();
    let mut outputs = Vec::new();
    for model in [&mut native as &mut dyn BssrdfModel, &mut ort] {
        let (mut l, mut a, mut e) = (vec![0.0; rows * LATENT], vec![0.0; rows], vec![0.0; rows * EXIT]);
        model.shade(features, &mut l, &mut a).unwrap();
        model.decode(&l, &z, &mut e).unwrap();
        let mut s = vec![0.0; rows];
        model.log_scale(features, &l, &mut s).unwrap();
        assert!(e.iter().chain(&l).chain(&a).chain(&s).all(|v| v.is_finite()));
        outputs.push((l, a, e, s));
    }
    let ((l0, a0, e0, s0), (l1, a1, e1, s1)) = (&outputs[0], &outputs[1]);
    [max_diff(l0, l1), max_diff(a0, a1), max_diff(e0, e1), max_diff(s0, s1)]
}

/// 100 000 random inputs spread over the training distribution (mean +- 3 std
/// of every feature, from the model's standardisation).
#[test]
fn native_matches_onnx_runtime_on_random_inputs() {
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model_dir().join("model.json")).unwrap()).unwrap();
    let stats = &meta["standardization"]["features"];
    let mean: Vec<f32> = stats["mean"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let std: Vec<f32> = stats["std"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let rows = 100_000;
    let features: Vec<f32> = (0..rows * 23)
        .map(|i| mean[i % 23] + std[i % 23] * rng.random_range(-3.0..3.0))
        .collect();
    let d = compare(&features, 2);
    assert!(
        d.iter().all(|&d| d <= TOLERANCE),
        "latent, absorption, exit, log scale differences {d:?}"
    );
}

/// Real features, as `sss gen-data` writes them.
#[test]
fn native_matches_onnx_runtime_on_generated_features() {
    let out = std::env::temp_dir().join(format!("sss-inference-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut params = sss::dataset::GenParams::new(512, 5);
    params.shard_configs = 512;
    sss::dataset::generate(&params, &out).unwrap();
    let features: Array2<f32> = ndarray_npy::read_npy(out.join("shard-00000/features.npy")).unwrap();
    let d = compare(features.as_slice().unwrap(), 3);
    assert!(
        d.iter().all(|&d| d <= TOLERANCE),
        "latent, absorption, exit, log scale differences {d:?}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// A copy of the model folder to break.
fn model_copy(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sss-model-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(model_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() {
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
    }
    dir
}

fn load_error(dir: &Path) -> (String, String) {
    let native = NativeBackend::load(dir)
        .err()
        .expect("native loads a broken model")
        .to_string();
    let ort = OrtBackend::load(dir, 1)
        .err()
        .expect("onnx loads a broken model")
        .to_string();
    (native, ort)
}

#[test]
fn broken_models_are_clear_errors() {
    // Missing folder.
    let (native, ort) = load_error(Path::new("/nonexistent/model"));
    assert!(native.contains("/nonexistent/model/model.json") && ort.contains("/nonexistent/model/model.json"));
    // Truncated graph.
    let dir = model_copy("truncated");
    let graph = dir.join("features.onnx");
    let bytes = std::fs::read(&graph).unwrap();
    std::fs::write(&graph, &bytes[..bytes.len() / 2]).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("features.onnx") && ort.contains("features.onnx"),
        "{native} / {ort}"
    );
    // A feature layout this build does not know.
    let dir = model_copy("layout");
    let meta = std::fs::read_to_string(dir.join("model.json")).unwrap();
    std::fs::write(dir.join("model.json"), meta.replacen("\"albedo_eff\"", "\"albedo\"", 1)).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("feature layout") && ort.contains("feature layout"),
        "{native}"
    );
    // A newer format version.
    let dir = model_copy("version");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    let mut meta = meta;
    meta["version"] = serde_json::json!(99);
    std::fs::write(dir.join("model.json"), meta.to_string()).unwrap();
    assert!(load_error(&dir).0.contains("version 99"));
    // Surface steps that cannot be a model's: negative damping.
    let dir = model_copy("surface");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    meta["surface"]["damping"] = serde_json::json!(-1.0);
    std::fs::write(dir.join("model.json"), meta.to_string()).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("surface steps") && ort.contains("surface steps"),
        "{native}"
    );
    // An initializer that model.json names but the graph lacks.
    let dir = model_copy("names");
    let meta = std::fs::read_to_string(dir.join("model.json")).unwrap();
    std::fs::write(
        dir.join("model.json"),
        meta.replace("\"feature_net.1.weight\"", "\"feature_net.9.weight\""),
    )
    .unwrap();
    assert!(NativeBackend::load(&dir)
        .err()
        .unwrap()
        .to_string()
        .contains("feature_net.9.weight"));
    // A scale graph without its network.
    let dir = model_copy("scale");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    meta["graphs"]["scale"] = serde_json::json!({"file": "scale.onnx"});
    meta["networks"].as_object_mut().unwrap().remove("scale_net");
    std::fs::write(dir.join("model.json"), meta.to_string()).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("scale_net") && ort.contains("scale_net"),
        "{native} / {ort}"
    );
    // A scale net whose clip is not a bound.
    let dir = model_copy("bound");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    meta["graphs"]["scale"] = serde_json::json!({"file": "scale.onnx"});
    meta["networks"]["scale_net"] = meta["networks"]["decoder"].clone();
    meta["scale"] = serde_json::json!({"bound": -1.0});
    std::fs::write(dir.join("model.json"), meta.to_string()).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("scale.bound") && ort.contains("scale.bound"),
        "{native} / {ort}"
    );
    // A bound in model.json that is not the one the scale graph clips to:
    // the native backend would clip elsewhere than ONNX Runtime.
    let dir = model_copy("clip");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    let bound = meta["scale"]["bound"]
        .as_f64()
        .expect("the shipped model has a scale net");
    meta["scale"]["bound"] = serde_json::json!(2.0 * bound);
    std::fs::write(dir.join("model.json"), meta.to_string()).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("scale.onnx") && native.contains("clips") && ort.contains("clips"),
        "{native} / {ort}"
    );
    // A NaN weight (the native ReLU would hide it, ONNX Runtime would return NaN exits).
    let dir = model_copy("nan");
    let graph = dir.join("decoder.onnx");
    let weight = &read_graph(&graph).unwrap().tensors["decoder.0.weight"].data;
    let raw: Vec<u8> = weight[..4].iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut bytes = std::fs::read(&graph).unwrap();
    let at = bytes
        .windows(raw.len())
        .position(|w| w == raw)
        .expect("the weight's raw data");
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&graph, bytes).unwrap();
    let (native, ort) = load_error(&dir);
    assert!(
        native.contains("'decoder.0.weight' holds a non-finite value") && ort.contains("non-finite"),
        "{native} / {ort}"
    );
}

#[test]
fn bad_buffers_and_non_finite_features_are_errors() {
    let (mut native, mut ort) = backends();
    for model in [&mut native as &mut dyn BssrdfModel, &mut ort] {
        let mut features = vec![0.1f32; 4 * 23];
        let (mut l, mut a, mut e) = (vec![0.0; 4 * LATENT], vec![0.0; 4], vec![0.0; 4 * EXIT]);
        features[2 * 23 + 21] = f32::NAN;
        let err = model.shade(&features, &mut l, &mut a).unwrap_err().to_string();
        assert!(err.contains("row 2") && err.contains("non-finite g"), "{err}");
        features[2 * 23 + 21] = 0.5;
        assert!(model.shade(&features, &mut l[..10], &mut a).is_err());
        assert!(model.shade(&features[..50], &mut l, &mut a).is_err());
        assert!(model.decode(&l, &[0.0; 3], &mut e).is_err());
        model.shade(&features, &mut l, &mut a).unwrap();
        model.decode(&l, &[0.0; 16], &mut e).unwrap();
        assert!(e.iter().all(|v| v.is_finite()));
        // Empty batches are fine.
        model.shade(&[], &mut [], &mut []).unwrap();
        model.decode(&[], &[], &mut []).unwrap();
    }
}

/// Without ONNX Runtime, `--backend auto` says so in one line and runs the
/// native backend; `--backend onnx` fails with the same message.
#[test]
fn missing_onnx_runtime_falls_back_or_fails() {
    let run = |backend: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_sss"))
            .args(["bench-infer", "--seconds", "0.001", "--backend", backend, "--model"])
            .arg(model_dir())
            .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
            .output()
            .unwrap()
    };
    let auto = run("auto");
    let stderr = String::from_utf8_lossy(&auto.stderr);
    assert!(auto.status.success(), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("/nonexistent/libonnxruntime.so") && stderr.contains("native backend"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&auto.stdout);
    assert!(stdout.contains("native") && !stdout.contains("onnx "), "{stdout}");
    let onnx = run("onnx");
    assert!(!onnx.status.success());
    assert!(String::from_utf8_lossy(&onnx.stderr).contains("/nonexistent/libonnxruntime.so"));
}

//! ONNX Runtime through `ort` with `load-dynamic`: the library is found at run
//! time (ORT_DYLIB_PATH, then the project's virtualenv, where the onnxruntime
//! wheel ships `capi/libonnxruntime.so*`), never downloaded.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

use super::GraphFile;
use crate::error::{Error, Result};

/// Where libonnxruntime is: $ORT_DYLIB_PATH if set, else the onnxruntime wheel
/// in the project's `.venv` (found next to the executable's ancestors, or the
/// source tree this binary was built from).
pub fn find_library() -> Result<PathBuf> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH") {
        let path = PathBuf::from(path);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(Error::file(path, "ORT_DYLIB_PATH names no file"))
        };
    }
    let mut roots: Vec<PathBuf> = std::env::current_exe()
        .ok()
        .map(|exe| exe.ancestors().skip(1).map(Path::to_path_buf).collect())
        .unwrap_or_default();
    roots.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    for root in roots {
        let lib = root.join(".venv/lib");
        let Ok(pythons) = std::fs::read_dir(&lib) else { continue };
        for python in pythons.flatten() {
            let capi = python.path().join("site-packages/onnxruntime/capi");
            let Ok(files) = std::fs::read_dir(&capi) else { continue };
            let mut candidates: Vec<PathBuf> = files
                .flatten()
                .map(|f| f.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("libonnxruntime.so"))
                })
                .collect();
            candidates.sort();
            if let Some(found) = candidates.pop() {
                return Ok(found);
            }
        }
    }
    Err(Error::Other(
        "ONNX Runtime not found: set ORT_DYLIB_PATH or run `bash scripts/test.sh` once to create .venv with the onnxruntime wheel".into(),
    ))
}

/// The process-wide ONNX Runtime environment (the dylib can be loaded once).
fn environment() -> Result<&'static ort::environment::Environment> {
    static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = find_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        builder
            .with_name("sss")
            .build()
            .map_err(|e| format!("{}: {e}", path.display()))
    })
    .as_ref()
    .map_err(|e| Error::Other(e.clone()))
}

/// One ONNX graph with float inputs and outputs of shape [batch, width].
pub struct OrtGraph {
    session: Session,
    path: PathBuf,
}

fn ort_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::file(path, format!("ONNX Runtime: {e}"))
}

impl OrtGraph {
    /// Loads `graph` with `threads` intra-op threads and full graph optimisation;
    /// spinning is off so idle ORT threads do not steal the renderer's cores.
    pub fn load(graph: &GraphFile, threads: usize) -> Result<Self> {
        let path = &graph.path;
        let env = environment()?;
        let session = Session::builder(env)
            .and_then(|b| {
                b.with_optimization_level(GraphOptimizationLevel::All)
                    .map_err(Into::into)
            })
            .and_then(|b| b.with_intra_threads(threads.max(1)).map_err(Into::into))
            .and_then(|b| b.with_intra_op_spinning(false).map_err(Into::into))
            .and_then(|mut b| b.commit_from_memory(&graph.bytes))
            .map_err(|e| ort_error(path, e))?;
        Ok(OrtGraph {
            session,
            path: path.to_path_buf(),
        })
    }

    /// Input and output names, in graph order.
    pub fn names(&self) -> (Vec<String>, Vec<String>) {
        (
            self.session.inputs().iter().map(|i| i.name().to_string()).collect(),
            self.session.outputs().iter().map(|o| o.name().to_string()).collect(),
        )
    }

    /// Runs the graph on `rows` rows: each input is (name, data, width), each
    /// output (name, destination, width). Inputs are passed without a copy; ort
    /// allocates the outputs (it can bind only its own tensors), copied once.
    pub fn run(
        &mut self,
        rows: usize,
        inputs: &[(&str, &[f32], usize)],
        outputs: &mut [(&str, &mut [f32], usize)],
    ) -> Result<()> {
        let path = self.path.clone();
        let mut values = Vec::with_capacity(inputs.len());
        for &(name, data, width) in inputs {
            let tensor =
                TensorRef::from_array_view(([rows, width], &data[..rows * width])).map_err(|e| ort_error(&path, e))?;
            values.push((
                std::borrow::Cow::Borrowed(name),
                ort::session::SessionInputValue::from(tensor),
            ));
        }
        let results = self.session.run(values).map_err(|e| ort_error(&path, e))?;
        for (name, destination, width) in outputs.iter_mut() {
            let value = results
                .get(*name)
                .ok_or_else(|| Error::file(&path, format!("no output named '{name}'")))?;
            let (shape, data) = value.try_extract_tensor::<f32>().map_err(|e| ort_error(&path, e))?;
            if data.len() != rows * *width {
                return Err(Error::file(
                    &path,
                    format!("output '{name}' has shape {shape:?}, expected [{rows}, {width}]"),
                ));
            }
            destination[..rows * *width].copy_from_slice(data);
        }
        Ok(())
    }
}

//! User-facing errors. Internal invariants use `debug_assert!`; everything a user
//! can cause (a file, a parameter, a mesh) ends up here, naming what and where.

use std::path::PathBuf;

/// Every failure a user can cause, with the file or element it concerns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// What is wrong with a file: its format, its contents or writing it.
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("{mesh}: vertex {vertex} has a non-finite coordinate {value:?}")]
    NonFinite {
        mesh: String,
        vertex: usize,
        value: [f32; 3],
    },
    #[error("{mesh}: vertex {vertex} at {value:?} is beyond +-{limit:e}, where products of coordinates overflow f32 (rescale the mesh)")]
    HugeCoordinate {
        mesh: String,
        vertex: usize,
        value: [f32; 3],
        limit: f32,
    },
    #[error("{mesh}: face {face} references vertex {index}, but the mesh has {count} vertices")]
    BadIndex {
        mesh: String,
        face: usize,
        index: u32,
        count: usize,
    },
    #[error("{mesh}: no non-degenerate triangles")]
    EmptyMesh { mesh: String },
    #[error(
        "{mesh}: not a closed volume ({boundary_edges} boundary edges, {non_manifold_edges} \
         non-manifold edges, {inconsistent_edges} inconsistently oriented edges)"
    )]
    OpenMesh {
        mesh: String,
        boundary_edges: usize,
        non_manifold_edges: usize,
        inconsistent_edges: usize,
    },
    #[error("invalid {name} = {value}: expected {expected}")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("{0}")]
    Other(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    pub fn file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::File {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// Checks that `value` is finite and within `[lo, hi]`.
pub fn check_range(name: &'static str, value: f64, lo: f64, hi: f64, expected: &'static str) -> Result<f64> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(Error::InvalidParameter { name, value, expected })
    }
}

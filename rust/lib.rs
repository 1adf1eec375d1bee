//! Learned shape-adaptive subsurface scattering (Vicini, Koltun, Jakob 2019).
//!
//! Data flows one way: [`geometry`] -> [`descriptor`] (the local polynomial of
//! section 4) -> tracer/dataset -> training -> model -> inference -> renderer.
//! [`medium`] holds the material reparameterisation (Eqs. 12-16) that sets the
//! descriptor's kernel size. [`scenes`] builds the project's glTF scenes, and
//! [`eval`] holds the tools that measure the pipeline against its references.

pub mod dataset;
pub mod descriptor;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod inference;
pub mod io;
pub mod medium;
pub mod random;
pub mod render;
pub mod scenes;
pub mod volpath;

pub use error::{Error, Result};

/// Most worker threads a binary's `--threads` accepts: each is an OS thread,
/// so more than this is a typo, not a machine.
pub const MAX_THREADS: usize = 4096;

/// Sizes rayon's global pool for a binary's `--threads` (0: all cores).
pub fn init_threads(threads: usize) -> Result<()> {
    if threads > MAX_THREADS {
        return Err(Error::Other(format!(
            "--threads {threads}: expected 0 (all cores) to {MAX_THREADS}"
        )));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .map_err(|e| Error::Other(format!("--threads {threads}: {e}")))
}

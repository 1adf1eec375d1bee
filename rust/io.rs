//! Atomic file output: nothing half-written survives a crash or a kill.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Runs `write` on a temporary sibling of `path` (creating its folder), then
/// renames it into place (atomic on POSIX file systems). On failure the
/// temporary file is removed.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let tmp = temporary_sibling(path);
    let result = write(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn temporary_sibling(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Writes a 2-D f32 array as .npy, atomically.
pub fn write_npy_f32(path: &Path, rows: usize, cols: usize, data: Vec<f32>) -> Result<()> {
    let array = ndarray::Array2::from_shape_vec((rows, cols), data).map_err(|e| Error::file(path, e.to_string()))?;
    write_atomically(path, |tmp| {
        ndarray_npy::write_npy(tmp, &array).map_err(|e| Error::file(path, e.to_string()))
    })
}

/// Writes named 2-D f32 arrays (name, rows, columns, row-major data) as one
/// .npz, atomically.
pub fn write_npz_f32(path: &Path, arrays: Vec<(&str, usize, usize, Vec<f32>)>) -> Result<()> {
    let fail = |e: &dyn std::fmt::Display| Error::file(path, e.to_string());
    write_atomically(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| Error::io(tmp, e))?;
        let mut npz = ndarray_npy::NpzWriter::new(file);
        for (name, rows, cols, data) in arrays {
            let array = ndarray::Array2::from_shape_vec((rows, cols), data).map_err(|e| fail(&e))?;
            npz.add_array(name, &array).map_err(|e| fail(&e))?;
        }
        npz.finish().map_err(|e| fail(&e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("sss-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.bin");
        let err = write_atomically(&path, |tmp| {
            std::fs::write(tmp, b"partial").unwrap();
            Err(Error::Other("interrupted".into()))
        });
        assert!(err.is_err());
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        let nested = dir.join("new/folder/out.npy");
        write_npy_f32(&nested, 2, 3, vec![1.0; 6]).unwrap();
        let back: ndarray::Array2<f32> = ndarray_npy::read_npy(&nested).unwrap();
        assert_eq!(back.shape(), &[2, 3]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

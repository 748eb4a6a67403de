//! Writing results: atomic files and JSON helpers.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Const, Matrix, Storage};

/// Writes a file atomically: into `<path>.tmp` first, then renamed over `path`, so a reader
/// never sees half a file and a kill leaves the old one intact.
pub fn atomic_write(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
    let mut w = std::io::BufWriter::new(file);
    write(&mut w)
        .and_then(|_| w.flush())
        .with_context(|| format!("{}: cannot write", tmp.display()))?;
    drop(w);
    std::fs::rename(&tmp, path)
        .with_context(|| format!("{}: cannot rename into place", path.display()))?;
    Ok(())
}

/// A matrix as a row-major array of rows.
pub fn rows<const R: usize, const C: usize, S: Storage<f64, Const<R>, Const<C>>>(
    m: &Matrix<f64, Const<R>, Const<C>, S>,
) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A dynamic matrix as a row-major array of rows.
pub fn rows_dyn(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

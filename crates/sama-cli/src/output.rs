//! Writing results: atomic files and JSON helpers.

use std::io::Write;
use std::path::Path;

use anyhow::Result;
use nalgebra::{Const, Matrix, Storage};

/// Writes a file atomically (see [`sama_sim::io::atomic_write`]).
pub fn atomic_write(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    sama_sim::io::atomic_write(path, write).map_err(anyhow::Error::msg)
}

/// Prints one JSON document and a newline on stdout. A stdout that cannot be written (a closed
/// pipe, a full disk) is an error of the command, not a panic as `println!` would make it.
pub fn print_json(value: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string(value)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{text}")
        .and_then(|()| out.flush())
        .map_err(|e| anyhow::anyhow!("stdout: cannot write the JSON document: {e}"))
}

/// `n` and the noun, plural unless n is 1: "1 step", "2 steps", "0 solver failures".
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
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

#[cfg(test)]
mod tests {
    use super::count;

    #[test]
    fn counts_are_singular_only_for_one() {
        assert_eq!(count(1, "step"), "1 step");
        assert_eq!(count(0, "violation"), "0 violations");
        assert_eq!(count(5000, "solver failure"), "5000 solver failures");
    }
}

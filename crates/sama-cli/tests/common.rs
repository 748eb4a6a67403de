//! Helpers shared by the CLI tests (included with `mod common;`).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `sama` binary with `args` from the repository root.
pub fn sama(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sama"))
        .args(args)
        .current_dir(repo_root())
        .output()
        .expect("sama runs")
}

/// The repository root (two levels above this crate).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh scratch directory under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// stdout parsed as one JSON document.
pub fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "sama failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON document")
}

/// FNV-1a, 64 bit: a stable digest for golden tests.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf29ce484222325u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x100000001b3)
    })
}

//! Writing artifacts atomically.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes a file atomically: into `<path>.tmp` first, flushed and synced, then renamed over
/// `path`, so a reader never sees half a file and a kill leaves the old one intact. The error
/// names the file.
pub fn atomic_write(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), String> {
    check_target(path)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    // the errors name the file the user asked for; the temporary beside it is ours
    let file = std::fs::File::create(&tmp).map_err(|e| {
        format!(
            "{}: cannot create (as {}): {e}",
            path.display(),
            tmp.display()
        )
    })?;
    let mut w = std::io::BufWriter::new(file);
    let written = write(&mut w)
        .and_then(|_| w.flush())
        .and_then(|_| w.get_ref().sync_all());
    drop(w);
    // a failed write or rename leaves no temporary behind
    written
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))
        .and_then(|()| {
            std::fs::rename(&tmp, path)
                .map_err(|e| format!("{}: cannot rename into place: {e}", path.display()))
        })
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })
}

/// Whether [`atomic_write`] may write `path`: it must be a regular file or not exist yet (the
/// rename would replace a device such as `/dev/null`, and cannot replace a directory), in a
/// directory that exists. Commands call it before long work, so a bad `--out` fails at once.
pub fn check_target(path: &Path) -> Result<(), String> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => {
            return Err(format!(
                "{}: exists and is not a regular file (an output is written to a new file and renamed over it)",
                path.display()
            ))
        }
        _ => {}
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(format!(
            "{}: the directory {} does not exist",
            path.display(),
            parent.display()
        ));
    }
    Ok(())
}

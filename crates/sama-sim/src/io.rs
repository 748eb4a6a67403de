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
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let file = std::fs::File::create(&tmp)
        .map_err(|e| format!("{}: cannot create: {e}", tmp.display()))?;
    let mut w = std::io::BufWriter::new(file);
    write(&mut w)
        .and_then(|_| w.flush())
        .and_then(|_| w.get_ref().sync_all())
        .map_err(|e| format!("{}: cannot write: {e}", tmp.display()))?;
    drop(w);
    std::fs::rename(&tmp, path)
        .map_err(|e| format!("{}: cannot rename into place: {e}", path.display()))
}

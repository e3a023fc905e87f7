//! Atomic file writes: write a temporary file beside the target, then rename it into place.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;

/// Write `path` atomically with whatever `fill` writes.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let what = path.display();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".cssc-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .with_context(|| format!("{what}: cannot create a file in {}", dir.display()))?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        fill(&mut w).with_context(|| format!("{what}: write failed"))?;
        w.flush().with_context(|| format!("{what}: write failed"))?;
    }
    // on disk before the rename, so a crash leaves either the old file or the whole new one
    tmp.as_file()
        .sync_all()
        .with_context(|| format!("{what}: write failed"))?;
    tmp.persist(path)
        .map_err(|e| e.error)
        .with_context(|| format!("{what}: cannot move into place"))?;
    Ok(())
}

/// Write `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| Ok(w.write_all(bytes)?))
}

/// Create the output directory `dir` (and parents), with a one-line error.
pub fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create directory", dir.display()))
}

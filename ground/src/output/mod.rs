//! What a run leaves behind: the [`report`] (JSON and table), the [`run_file`] that lets
//! another command find the vehicles, the paper's figures as PNG ([`plots`]) and the Rerun
//! [`recording`]. The JSON files are written with [`write_atomically`].

pub mod plots;
pub mod recording;
pub mod report;
pub mod run_file;

use std::io::Write as _;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file in the same folder, renamed over it:
/// a reader, or a process killed while writing, finds the old file or the new one whole.
/// Creates the folder.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent().filter(|dir| !dir.as_os_str().is_empty()) {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            dir
        }
        None => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    // As `fs::write` would leave it (a temporary file is private to its owner by default).
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
    let mut file = builder.tempfile_in(dir)?;
    file.write_all(bytes)?;
    file.persist(path).map_err(|err| err.error)?;
    Ok(())
}

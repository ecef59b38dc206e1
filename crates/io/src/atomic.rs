//! Atomic writes: the content goes to a temporary sibling (same folder, so the rename
//! cannot cross file systems), which is renamed over the final name only when complete. A
//! process killed at any moment leaves either the old file or the new one, and at most a
//! stray `.name.*.tmp*` beside it.

use std::io::Write;
use std::path::Path;

/// Why an atomic write failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The folder could not be created or the temporary file not made.
    #[error("cannot write: {0}")]
    Io(#[from] std::io::Error),
    /// The writer given to [`write_with`] failed.
    #[error("{0}")]
    Writer(String),
    /// The rename into place failed.
    #[error("cannot rename into place: {0}")]
    Rename(std::io::Error),
}

/// Write `path` atomically with `write`, which writes to the temporary path it is given.
/// The temporary path keeps the final extension (image and plot writers choose the format
/// by it). Creates the parent folder.
pub fn write_with<F, E>(path: &Path, write: F) -> Result<(), WriteError>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: std::fmt::Display,
{
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let suffix = path.extension().map(|e| format!(".tmp.{}", e.to_string_lossy())).unwrap_or_else(|| ".tmp".into());
    let tmp = tempfile::Builder::new().prefix(&format!(".{name}.")).suffix(&suffix).tempfile_in(dir)?;
    // The temporary file is private (0600); the result is an ordinary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    // Dropping the handle on error removes the temporary file.
    write(tmp.path()).map_err(|e| WriteError::Writer(e.to_string()))?;
    tmp.persist(path).map_err(|e| WriteError::Rename(e.error))?;
    Ok(())
}

/// Remove the temporaries that [`write_with`] leaves when a process is killed mid-write
/// (`.NAME.*.tmp*`) from `dir` and, with `recursive`, its subfolders. A rerun of an
/// interrupted job calls this first, so that it ends with the same files as an
/// uninterrupted one.
pub fn remove_temporaries(dir: &Path, recursive: bool) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if path.is_dir() {
            if recursive {
                remove_temporaries(&path, true);
            }
        } else if name.starts_with('.') && name.contains(".tmp") {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Write `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_with(path, |p| std::fs::OpenOptions::new().write(true).truncate(true).open(p)?.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_writer_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.json");
        write_bytes(&p, b"old").unwrap();
        let e = write_with(&p, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err::<(), std::io::Error>(std::io::Error::other("disk full"))
        });
        assert!(matches!(e, Err(WriteError::Writer(_))));
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
        write_with(&p, |tmp| {
            assert!(tmp.to_string_lossy().ends_with(".tmp.json"));
            std::fs::write(tmp, b"new")
        })
        .unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }
}

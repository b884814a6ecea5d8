//! Atomic file writes: a temporary file of this call alone, synced, then renamed over the
//! target, so a reader sees the old file or the new one, never half of one. Below every
//! writer of the crate (datasets, their commit points, sidecars) and the trainer's.

use std::path::{Path, PathBuf};

use crate::error::{Result, SimError};

/// Writes `bytes` to `path` via a temporary file and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    write_via_rename(path, bytes, false)
}

/// [`write_atomically`] for a person's records (labels, imported history): readable and
/// writable by the owner only (mode 0600 on Unix), whatever the umask and the old file's mode.
pub fn write_private_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    write_via_rename(path, bytes, true)
}

fn write_via_rename(path: &Path, bytes: &[u8], private: bool) -> Result<()> {
    // a temporary name of this call alone: two writers of one path (two sweep processes
    // writing one trial file, possibly on two hosts) must not rename each other's
    // half-written file. A writer killed mid-write leaves its `.partial` behind; the next
    // write of the same path removes those a day older than it ([`remove_stale_partials`]).
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let tmp = with_suffix(path, &format!(".{}-{call}-{nanos:09}.partial", std::process::id()));
    let err = |source| SimError::Write { path: path.to_path_buf(), source };
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    if private {
        // a stale temporary file keeps its mode when reopened: start from a new one
        match std::fs::remove_file(&tmp) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(err(e)),
            _ => {}
        }
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    }
    let mut file = options.open(&tmp).map_err(err)?;
    std::io::Write::write_all(&mut file, bytes).map_err(err)?;
    file.sync_all().map_err(err)?; // the bytes are on disk before the name points at them
    drop(file);
    std::fs::rename(&tmp, path).map_err(err)?;
    remove_stale_partials(path, std::time::Duration::from_secs(24 * 3600));
    Ok(())
}

/// Removes the temporary files of earlier writes of `path` (`<name>.<pid>-<call>-<ns>.partial`)
/// last modified more than `age` before `path` itself (just written): what writers killed
/// mid-write left. The name cannot tell a live writer on another host from a dead one, so
/// the age decides; both times come from the clock of the file system that holds them (on
/// NFS the server's), so a host whose clock is off removes nothing early. A writer stopped
/// (SIGSTOP, a suspended job) for longer than `age` loses its file and fails on its rename,
/// loudly. Best effort: a file that cannot be read or removed stays.
fn remove_stale_partials(path: &Path, age: std::time::Duration) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else { return };
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    let Ok(now) = std::fs::metadata(path).and_then(|m| m.modified()) else { return };
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let prefix = format!("{name}.");
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(middle) =
            file_name.to_str().and_then(|n| n.strip_prefix(&prefix)).and_then(|n| n.strip_suffix(".partial"))
        else {
            continue;
        };
        let parts: Vec<&str> = middle.split('-').collect();
        let ours = parts.len() == 3 && parts.iter().all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
        // the file's age only for a temporary name of ours (no stat for the rest)
        if ours
            && entry.metadata().and_then(|m| m.modified()).is_ok_and(|t| now.duration_since(t).is_ok_and(|e| e > age))
        {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// `path` with `suffix` added to its file name (`a.csv` → `a.csv.partial`).
pub(crate) fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(suffix);
    path.with_file_name(name)
}

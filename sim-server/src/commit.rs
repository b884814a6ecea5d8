//! Writing a folder of files that belong together (a checkpoint's weights and the metadata
//! that describes them) so that a reader never pairs one version's weights with another's
//! metadata, whatever moment the writer is killed at.
//!
//! The metadata file is the commit point. Each data file is first staged as `NAME.next`
//! (written, synced, renamed into that name); the metadata, which records each file's
//! length and digest ([`FileDigest`]), is then written atomically; then every `NAME.next`
//! is renamed to `NAME`. A reader ([`read_verified`]) takes `NAME` when it matches the
//! metadata's digest, else `NAME.next` when that matches (a writer killed after the commit
//! point, before its renames), and refuses the folder otherwise. Killed before the commit
//! point, the folder is its previous version (stale `.next` files are ignored and
//! replaced by the next save); after it, its new one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic::write_atomically;
use crate::{Result, SimError};

/// A file's length and content digest, as recorded in the metadata that commits it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileDigest {
    /// Length in bytes.
    pub bytes: u64,
    /// 64-bit FNV-1a of the content, hexadecimal (detects torn and mixed-up writes; it is
    /// not a defence against deliberate tampering).
    pub fnv1a64: String,
}

impl FileDigest {
    /// The digest of `bytes`.
    pub fn of(bytes: &[u8]) -> Self {
        let mut h = Hasher::default();
        h.update(bytes);
        h.digest()
    }
}

/// A [`FileDigest`] computed as the bytes are written.
#[derive(Debug, Clone, Copy)]
pub struct Hasher {
    state: u64,
    bytes: u64,
}

impl Default for Hasher {
    fn default() -> Self {
        Hasher { state: 0xcbf2_9ce4_8422_2325, bytes: 0 }
    }
}

impl Hasher {
    /// Adds `bytes`.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut h = self.state;
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self.state = h;
        self.bytes += bytes.len() as u64;
    }

    /// The digest of everything added.
    pub fn digest(&self) -> FileDigest {
        FileDigest { bytes: self.bytes, fnv1a64: format!("{:016x}", self.state) }
    }
}

/// The staging name of `path`: `NAME.next`.
pub fn staged_path(path: &Path) -> PathBuf {
    crate::atomic::with_suffix(path, ".next")
}

/// Stages `bytes` as `path`'s next version (`NAME.next`, written atomically) and returns
/// the digest the metadata must record.
pub fn stage(path: &Path, bytes: &[u8]) -> Result<FileDigest> {
    write_atomically(&staged_path(path), bytes)?;
    Ok(FileDigest::of(bytes))
}

/// After the metadata is written: moves each staged file into its name.
pub fn finish(paths: &[PathBuf]) -> Result<()> {
    for path in paths {
        std::fs::rename(staged_path(path), path).map_err(|source| SimError::Write { path: path.clone(), source })?;
    }
    Ok(())
}

/// Saves a folder: `files` (name, content) staged, then the metadata file `meta_name`
/// (made by `meta` from the files' digests, which it must record) written atomically as the
/// commit point, then the staged files renamed into place.
pub fn save_folder(
    dir: &Path,
    files: &[(&str, &[u8])],
    meta_name: &str,
    meta: impl FnOnce(BTreeMap<String, FileDigest>) -> std::result::Result<Vec<u8>, String>,
) -> Result<()> {
    let write_err = |path: &Path, source| SimError::Write { path: path.to_path_buf(), source };
    std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e))?;
    let mut digests = BTreeMap::new();
    for (name, bytes) in files {
        digests.insert((*name).to_owned(), stage(&dir.join(name), bytes)?);
    }
    let meta_path = dir.join(meta_name);
    let text = meta(digests).map_err(|e| write_err(&meta_path, std::io::Error::other(e)))?;
    write_atomically(&meta_path, &text)?;
    finish(&files.iter().map(|(name, _)| dir.join(name)).collect::<Vec<_>>())
}

/// Reads `path` as the metadata recorded it: `NAME` if it matches `digest`, else a staged
/// `NAME.next` that does; without a digest (a folder written before digests were
/// recorded), `NAME` as it is. `Err` says what does not match (the caller names the file).
pub fn read_verified(path: &Path, digest: Option<&FileDigest>) -> std::result::Result<Vec<u8>, String> {
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let Some(digest) = digest else { return read(path) };
    let current = std::fs::read(path);
    if let Ok(bytes) = current.as_ref() {
        if FileDigest::of(bytes) == *digest {
            return current.map_err(|e| e.to_string());
        }
    }
    let staged = staged_path(path);
    if let Ok(bytes) = std::fs::read(&staged) {
        if FileDigest::of(&bytes) == *digest {
            // the writer stopped between its commit and its renames: finish its rename
            let _ = std::fs::rename(&staged, path);
            return Ok(bytes);
        }
    }
    match current {
        Err(e) => Err(format!("cannot be read ({e})")),
        Ok(bytes) => Err(format!(
            "{} bytes (digest {}), but its metadata committed {} bytes (digest {}): the folder is damaged — a torn write, or a file from another run; write it again",
            bytes.len(),
            FileDigest::of(&bytes).fnv1a64,
            digest.bytes,
            digest.fnv1a64
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_its_old_or_its_new_version_at_every_step_of_a_save() {
        let dir = tempfile::tempdir().expect("tmp");
        let file = dir.path().join("w.bin");
        std::fs::write(&file, b"old").expect("write");
        let old = FileDigest::of(b"old");
        // killed after staging, before the commit: the old metadata still reads the old file
        let new = stage(&file, b"new!").expect("stage");
        assert_eq!(read_verified(&file, Some(&old)), Ok(b"old".to_vec()));
        // killed after the commit, before the rename: the new metadata reads the staged file
        assert_eq!(read_verified(&file, Some(&new)), Ok(b"new!".to_vec()));
        assert_eq!(std::fs::read(&file).expect("renamed"), b"new!", "the reader finished the rename");
        // a file from another run is refused, naming it
        std::fs::write(&file, b"other").expect("write");
        let e = read_verified(&file, Some(&new)).expect_err("mismatch");
        assert!(e.contains("5 bytes") && e.contains("committed 4 bytes") && e.contains("damaged"), "{e}");
        // without a digest (older folders): as it is
        assert_eq!(read_verified(&file, None), Ok(b"other".to_vec()));
        assert_eq!(FileDigest::of(b"").fnv1a64, "cbf29ce484222325");
    }
}

//! Puts the revision this trainer is built from into `PAINT_REVISION` (the commit, with
//! `+dirty` when tracked files differed from it; `unknown` outside a git checkout), so
//! that every sweep row and checkpoint can say which build made it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into()));
    let root = manifest.parent().unwrap_or(Path::new(".")).to_path_buf();
    // the sources whose change makes another revision (cargo rescans a folder's files)
    for dir in ["ipc-types/src", "sim-server/src", "sim-server/presets", "controller/src", "trainer/src"] {
        println!("cargo:rerun-if-changed={}", root.join(dir).display());
    }
    let revision = match git(&["-C", &root.display().to_string(), "rev-parse", "--short=12", "HEAD"]) {
        Some(commit) => {
            if let Some(dir) = git(&["-C", &root.display().to_string(), "rev-parse", "--absolute-git-dir"]) {
                let dir = PathBuf::from(dir);
                let branch = git(&["-C", &root.display().to_string(), "symbolic-ref", "-q", "HEAD"]);
                // only files that exist: a missing one would rerun this script on every build
                for file in [Some("HEAD".to_string()), branch, Some("packed-refs".to_string())].into_iter().flatten() {
                    if dir.join(&file).is_file() {
                        println!("cargo:rerun-if-changed={}", dir.join(file).display());
                    }
                }
            }
            let dirty = git(&["-C", &root.display().to_string(), "status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{commit}+dirty")
            } else {
                commit
            }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=PAINT_REVISION={revision}");
}

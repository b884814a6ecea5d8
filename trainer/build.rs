//! Puts the revision this trainer is built from into `PAINT_REVISION` (the commit, with
//! `+dirty` when tracked files differed from it; `unknown` outside a git checkout), so
//! that every sweep row and checkpoint can say which build made it, and a digest of the
//! training code (`src/learn/` but the files of [`NOT_IN_LEARN_DIGEST`], and the lock file)
//! into `PAINT_LEARN_DIGEST`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// What goes into the binary: the crates' sources, the tables and assets compiled in, the
/// manifests and the lock file (cargo rescans a folder's files).
const SOURCES: [&str; 12] = [
    "ipc-types/src",
    "sim-server/src",
    "sim-server/presets",
    "sim-server/data",
    "controller/src",
    "trainer/src",
    "trainer/assets",
    "Cargo.toml",
    "Cargo.lock",
    "sim-server/Cargo.toml",
    "controller/Cargo.toml",
    "trainer/Cargo.toml",
];

/// Files of `src/learn/` left out of `PAINT_LEARN_DIGEST`: none of them takes part in a
/// TD3+BC update once its inputs are fixed, and those inputs are in a training state's
/// fingerprint besides the digest (the replay's every number, the starting networks, the
/// hyperparameters, the seed: `learn::resume::fingerprint`). The reward model makes the
/// labels, which reach the update only through the replay; the checkpoint reader and
/// writer load the starting networks and save the result; `inputs.rs` builds the
/// normalised numbers the replay holds; the rest log, benchmark or sample the reward
/// model's batches. Every other file, and any file added later, is in the digest, so an
/// edit to these does not make a stopped sweep job train over.
const NOT_IN_LEARN_DIGEST: [&str; 6] =
    ["reward_model.rs", "checkpoint_io.rs", "inputs.rs", "progress.rs", "bench.rs", "stratified.rs"];

/// FNV-1a over every file under `dir` but the `skip` ones (sorted by path, each path then
/// its bytes) and the files `also` (named relative to `root`): what the training code is,
/// for `PAINT_LEARN_DIGEST` — the same in every checkout of the same sources.
fn digest_of(dir: &Path, root: &Path, skip: &[&str], also: &[PathBuf]) -> String {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                walk(&path, out);
            } else {
                out.push(path);
            }
        }
    }
    let mut files = Vec::new();
    walk(dir, &mut files);
    files.retain(|f| !f.strip_prefix(dir).is_ok_and(|rel| skip.iter().any(|s| rel == Path::new(s))));
    files.sort();
    files.extend(also.iter().cloned());
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for file in files {
        let name = file.strip_prefix(dir).or_else(|_| file.strip_prefix(root)).unwrap_or(&file).display().to_string();
        for b in name.bytes().chain(std::fs::read(&file).unwrap_or_default()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into()));
    let root = manifest.parent().unwrap_or(Path::new(".")).to_path_buf();
    // the sources whose change makes another revision (cargo rescans a folder's files)
    for path in SOURCES {
        if root.join(path).exists() {
            println!("cargo:rerun-if-changed={}", root.join(path).display());
        }
    }
    let revision = match git(&["-C", &root.display().to_string(), "rev-parse", "--short=12", "HEAD"]) {
        Some(commit) => {
            if let Some(dir) = git(&["-C", &root.display().to_string(), "rev-parse", "--absolute-git-dir"]) {
                let dir = PathBuf::from(dir);
                // HEAD's reflog changes with every commit and checkout (also in a linked
                // worktree, and with packed refs); only files that exist, since a missing one
                // would rerun this script on every build
                let reflog = git(&["-C", &root.display().to_string(), "rev-parse", "--git-path", "logs/HEAD"])
                    .map(|p| if Path::new(&p).is_absolute() { PathBuf::from(p) } else { root.join(p) });
                for file in [Some(dir.join("HEAD")), reflog].into_iter().flatten() {
                    if file.is_file() {
                        println!("cargo:rerun-if-changed={}", file.display());
                    }
                }
            }
            // only the files the binary is built from: results/ or docs/ edits are not a build change
            let mut args = vec!["-C".to_string(), root.display().to_string(), "status".into(), "--porcelain".into()];
            args.extend(["--untracked-files=no".to_string(), "--".to_string()]);
            args.extend(SOURCES.iter().map(|s| s.to_string()));
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let dirty = git(&args).is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{commit}+dirty")
            } else {
                commit
            }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=PAINT_REVISION={revision}");
    // the training code alone (the update, the replay, the stages) and the crates it
    // links: a saved training state is resumed only by the same (`learn::resume`)
    for f in NOT_IN_LEARN_DIGEST {
        // a renamed or removed file must leave the list, or the list no longer says what it skips
        assert!(
            manifest.join("src/learn").join(f).is_file(),
            "build.rs: NOT_IN_LEARN_DIGEST names {f}, which src/learn/ lacks"
        );
    }
    let learn = digest_of(&manifest.join("src/learn"), &root, &NOT_IN_LEARN_DIGEST, &[root.join("Cargo.lock")]);
    println!("cargo:rustc-env=PAINT_LEARN_DIGEST={learn}");
}

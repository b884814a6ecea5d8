//! A sweep's results: each finished trial appends one JSON line — the trial and its
//! policy's evaluation summary — to `results.jsonl` (one `write` under a lock), so an
//! interrupted sweep loses only the trials in flight and a rerun skips the finished ones.

use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::Path;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use crate::evaluate::PolicySummary;
use crate::sweep::trial::Trial;

/// Results file inside a sweep folder.
pub const RESULTS_FILE: &str = "results.jsonl";

/// One result row: the trial and what its policy did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// The trial.
    pub trial: Trial,
    /// Evaluation summary of the trial's policy.
    #[serde(flatten)]
    pub summary: PolicySummary,
    /// Seconds: reward model (0 when cached), tuning, evaluation.
    pub wall_s: [f64; 3],
    /// When the trial's job started, seconds since the Unix epoch (0 in rows of older builds).
    #[serde(default)]
    pub started_unix_s: f64,
    /// When the trial's row was written, seconds since the Unix epoch (0 in older rows).
    #[serde(default)]
    pub finished_unix_s: f64,
    /// The trainer build that wrote the row ([`REVISION`]; empty in rows of older builds).
    #[serde(default)]
    pub trainer_revision: String,
    /// The vector instructions the trained numbers came from ([`simd_level`]; empty in rows
    /// of older builds). Two CPUs with the same level give the same bits.
    #[serde(default)]
    pub simd: String,
}

/// The revision this trainer was built from: the commit, `+dirty` when tracked files
/// differed from it, `unknown` outside a git checkout (`trainer/build.rs`).
pub const REVISION: &str = env!("PAINT_REVISION");

/// The widest vector instructions this CPU offers the kernels that choose theirs at run time
/// (gemm's and pulp's): `x86-64-v4` (AVX-512), `x86-64-v3` (AVX2 and FMA) or the target's
/// baseline. Kernels of another width sum in another order, so a build's trained numbers
/// follow this level, not the CPU model (docs/decisions/0015-an-avx2-cpu.md).
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if pulp::x86::V4::try_new().is_some() {
            return "x86-64-v4";
        }
        if pulp::x86::V3::try_new().is_some() {
            return "x86-64-v3";
        }
        "x86-64"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// Seconds since the Unix epoch, now.
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// Appends one line to `path` with a single write under an exclusive lock. A torn last line
/// left by a writer killed mid-append is cut off first (and said), so it never joins the
/// new line; its row was never acknowledged, and its trial runs again.
pub fn append_line(path: &Path, line: &str) -> anyhow::Result<()> {
    use std::io::{Read as _, Seek as _, SeekFrom};
    let mut f = OpenOptions::new()
        .create(true)
        .read(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    f.lock().with_context(|| format!("locking {}", path.display()))?;
    let len = f.metadata().with_context(|| format!("reading {}", path.display()))?.len();
    if len > 0 {
        let torn = (|| -> std::io::Result<Option<u64>> {
            let mut last = [0u8; 1];
            f.seek(SeekFrom::Start(len - 1))?;
            f.read_exact(&mut last)?;
            if last[0] == b'\n' {
                return Ok(None);
            }
            // the start of the torn line: after the last newline before it
            let mut start = len;
            let mut chunk = vec![0u8; 64 << 10];
            while start > 0 {
                let from = start.saturating_sub(chunk.len() as u64);
                let n = (start - from) as usize;
                f.seek(SeekFrom::Start(from))?;
                f.read_exact(&mut chunk[..n])?;
                if let Some(i) = chunk[..n].iter().rposition(|&b| b == b'\n') {
                    return Ok(Some(from + i as u64 + 1));
                }
                start = from;
            }
            Ok(Some(0))
        })()
        .with_context(|| format!("reading the end of {}", path.display()))?;
        if let Some(keep) = torn {
            f.set_len(keep).with_context(|| format!("cutting the torn last line of {}", path.display()))?;
            tracing::warn!(
                "{}: removed a torn last line ({} bytes) left by a writer that was stopped mid-append",
                path.display(),
                len - keep
            );
        }
    }
    f.write_all(format!("{line}\n").as_bytes()).with_context(|| format!("appending to {}", path.display()))?;
    f.sync_data().with_context(|| format!("syncing {}", path.display()))?;
    Ok(())
}

/// A results file's text, read under a shared lock (never half of a row another process is
/// appending); `None` for a missing file.
pub fn read_locked(path: &Path) -> anyhow::Result<Option<String>> {
    use std::io::Read as _;
    let mut f = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    f.lock_shared().with_context(|| format!("locking {}", path.display()))?;
    let mut text = String::new();
    f.read_to_string(&mut text).with_context(|| format!("reading {}", path.display()))?;
    Ok(Some(text))
}

/// Reads every complete row of a results file, under a shared lock (so never half of a
/// row another process is appending); a torn last line from a killed writer is skipped with
/// a message (the next append removes it).
pub fn read_results(path: &Path) -> anyhow::Result<Vec<ResultRow>> {
    let Some(text) = read_locked(path)? else { return Ok(Vec::new()) };
    let mut rows = Vec::new();
    let n = text.lines().count();
    for (i, line) in text.lines().enumerate() {
        match serde_json::from_str::<ResultRow>(line) {
            Ok(r) => rows.push(r),
            Err(_) if i + 1 == n && !text.ends_with('\n') => tracing::warn!(
                "{}, line {}: skipped a torn last line (a writer stopped mid-append); its trial runs again",
                path.display(),
                i + 1
            ),
            Err(e) => bail!(
                "{}, line {}: not a result row ({e}); fix or delete that line (its trial then runs again)",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_torn_last_line_is_cut_before_the_next_append() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("r.jsonl");
        append_line(&path, "{\"a\":1}").expect("append");
        std::fs::OpenOptions::new().append(true).open(&path).expect("open").write_all(b"{\"a\":").expect("torn");
        append_line(&path, "{\"a\":2}").expect("append");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "{\"a\":1}\n{\"a\":2}\n");
        // a file that is one torn line, and one longer than the read chunk
        std::fs::write(&path, "x".repeat(200_000)).expect("write");
        append_line(&path, "{}").expect("append");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "{}\n");
        let long = format!("{}\n{}", "y".repeat(100_000), "z".repeat(100_000));
        std::fs::write(&path, long).expect("write");
        append_line(&path, "{}").expect("append");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), format!("{}\n{{}}\n", "y".repeat(100_000)));
    }
}

//! Running a sweep's trials: on a local pool of `trainer trial` processes (resumable: the
//! finished trials are skipped), or emitted as trial files and a Slurm job-array script.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};

use crate::sweep::results::{finished_ids, RESULTS_FILE};
use crate::sweep::trial::Trial;

/// Writes each trial's config to `dir/trials/<index>.json`; returns their paths.
pub fn write_trials(dir: &Path, trials: &[Trial]) -> anyhow::Result<Vec<PathBuf>> {
    let trials_dir = dir.join("trials");
    std::fs::create_dir_all(&trials_dir).with_context(|| format!("creating {}", trials_dir.display()))?;
    trials
        .iter()
        .map(|t| {
            let path = trials_dir.join(format!("{}.json", t.index));
            sim_server::dataset::write_atomically(&path, &serde_json::to_vec_pretty(t)?)?;
            Ok(path)
        })
        .collect()
}

/// `--emit slurm DIR`: the trial configs and a job-array script running `trainer trial`.
pub fn emit_slurm(dir: &Path, trials: &[Trial], trainer_exe: &Path) -> anyhow::Result<PathBuf> {
    write_trials(dir, trials)?;
    let script = dir.join("sweep.sbatch");
    let text = format!(
        "#!/bin/bash\n#SBATCH --job-name=paint-{name}\n#SBATCH --array=0-{last}\n#SBATCH --cpus-per-task=1\n#SBATCH --output={dir}/slurm-%A_%a.out\n# One PAINT-rs trial per array task; rows go to {dir}/{RESULTS_FILE}.\n# Merge with: trainer sweep-report {dir} --out REPORT_DIR\nset -euo pipefail\nexport RAYON_NUM_THREADS=1\nexec \"{exe}\" trial \"{dir}/trials/${{SLURM_ARRAY_TASK_ID}}.json\"\n",
        name = trials.first().map_or("sweep", |t| t.sweep.as_str()),
        last = trials.len().saturating_sub(1),
        dir = dir.display(),
        exe = trainer_exe.display(),
    );
    sim_server::dataset::write_atomically(&script, text.as_bytes())?;
    Ok(script)
}

/// Runs every unfinished trial on `workers` local `trainer trial` processes; prints
/// progress with an ETA.
pub fn run_local(dir: &Path, trials: &[Trial], workers: usize, trainer_exe: &Path) -> anyhow::Result<usize> {
    let paths = write_trials(dir, trials)?;
    let done = finished_ids(dir)?;
    let todo: Vec<(usize, &PathBuf)> =
        paths.iter().enumerate().filter(|(i, _)| !done.contains(&trials[*i].id)).collect();
    let total = trials.len();
    let mut finished = total - todo.len();
    eprintln!("sweep: {} trials, {finished} already done, {} to run on {workers} workers", total, todo.len());
    let start = Instant::now();
    let mut queue = todo.into_iter();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut ran = 0usize;
    loop {
        while running.len() < workers.max(1) {
            let Some((i, path)) = queue.next() else { break };
            let child = std::process::Command::new(trainer_exe)
                .arg("trial")
                .arg(path)
                .env("RAYON_NUM_THREADS", "1")
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .with_context(|| format!("starting {}", trainer_exe.display()))?;
            running.push((i, child));
        }
        if running.is_empty() {
            break;
        }
        let (i, child) = running.remove(0);
        let out = child.wait_with_output().context("waiting for a trial")?;
        finished += 1;
        ran += 1;
        if !out.status.success() {
            let tail: String =
                String::from_utf8_lossy(&out.stderr).lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            failed.push(format!("trial {i}: {tail}"));
        }
        let per = start.elapsed().as_secs_f64() / ran as f64;
        let eta = per * (total - finished) as f64 / workers.max(1) as f64;
        eprintln!("sweep: {finished}/{total} trials done, ETA {eta:.0} s");
    }
    if !failed.is_empty() {
        bail!("{} trials failed (rerun to retry them):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(ran)
}

//! Running a sweep's trials: on a local pool of `trainer trial` processes (resumable: the
//! finished trials are skipped), or emitted as trial files and a Slurm job-array script.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};

use crate::sweep::results::{finished_ids, RESULTS_FILE};
use crate::sweep::trial::{group_jobs, Trial};

/// Threads per job: one. Two one-thread jobs side by side against one two-thread job at a
/// time, measured in docs/DECISIONS.md ("Sweep jobs"), and every stage of a job but
/// TD3+BC (data, labels, the reward model, evaluation) runs on one thread anyway.
pub const THREADS_PER_JOB: usize = 1;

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

/// `--emit slurm DIR`: the trial configs, one list of trial files per job
/// (`jobs/<k>.txt`, see [`group_jobs`]) and a job-array script running `trainer trial` on
/// each job's list.
pub fn emit_slurm(dir: &Path, trials: &[Trial], trainer_exe: &Path) -> anyhow::Result<PathBuf> {
    let paths = write_trials(dir, trials)?;
    let jobs = group_jobs(trials);
    let jobs_dir = dir.join("jobs");
    std::fs::create_dir_all(&jobs_dir).with_context(|| format!("creating {}", jobs_dir.display()))?;
    for (k, job) in jobs.iter().enumerate() {
        let list: String = job.iter().map(|&i| format!("{}\n", paths[i].display())).collect();
        sim_server::dataset::write_atomically(&jobs_dir.join(format!("{k}.txt")), list.as_bytes())?;
    }
    let script = dir.join("sweep.sbatch");
    let text = format!(
        "#!/bin/bash\n#SBATCH --job-name=paint-{name}\n#SBATCH --array=0-{last}\n#SBATCH --cpus-per-task={THREADS_PER_JOB}\n#SBATCH --output={dir}/slurm-%A_%a.out\n# One PAINT-rs job per array task: the trials listed in jobs/<task>.txt (those that differ only\n# in λ, tuned as one ensemble); rows go to {dir}/{RESULTS_FILE}.\n# Merge with: trainer sweep-report {dir} --out REPORT_DIR\nset -euo pipefail\nexport RAYON_NUM_THREADS={THREADS_PER_JOB}\nmapfile -t trials < \"{dir}/jobs/${{SLURM_ARRAY_TASK_ID}}.txt\"\nexec \"{exe}\" trial \"${{trials[@]}}\"\n",
        name = trials.first().map_or("sweep", |t| t.sweep.as_str()),
        last = jobs.len().saturating_sub(1),
        dir = dir.display(),
        exe = trainer_exe.display(),
    );
    sim_server::dataset::write_atomically(&script, text.as_bytes())?;
    Ok(script)
}

/// Runs every unfinished trial on `workers` local `trainer trial` processes, one job (the
/// unfinished trials of one [`group_jobs`] group) per process with
/// [`THREADS_PER_JOB`] threads; prints progress with an ETA.
pub fn run_local(dir: &Path, trials: &[Trial], workers: usize, trainer_exe: &Path) -> anyhow::Result<usize> {
    let paths = write_trials(dir, trials)?;
    let done = finished_ids(dir)?;
    let todo: Vec<usize> = (0..trials.len()).filter(|&i| !done.contains(&trials[i].id)).collect();
    let jobs: Vec<Vec<usize>> = group_jobs(todo.iter().map(|&i| &trials[i]))
        .into_iter()
        .map(|job| job.into_iter().map(|k| todo[k]).collect())
        .collect();
    let total = trials.len();
    let mut finished = total - todo.len();
    eprintln!(
        "sweep: {} trials, {finished} already done, {} to run as {} jobs on {workers} workers",
        total,
        todo.len(),
        jobs.len()
    );
    let start = Instant::now();
    let mut queue = jobs.into_iter();
    let mut running: Vec<(Vec<usize>, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut ran = 0usize;
    loop {
        while running.len() < workers.max(1) {
            let Some(job) = queue.next() else { break };
            let child = std::process::Command::new(trainer_exe)
                .arg("trial")
                .args(job.iter().map(|&i| &paths[i]))
                .env("RAYON_NUM_THREADS", THREADS_PER_JOB.to_string())
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .with_context(|| format!("starting {}", trainer_exe.display()))?;
            running.push((job, child));
        }
        if running.is_empty() {
            break;
        }
        let (job, child) = running.remove(0);
        let out = child.wait_with_output().context("waiting for a job")?;
        finished += job.len();
        ran += job.len();
        if !out.status.success() {
            let tail: String =
                String::from_utf8_lossy(&out.stderr).lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            let names: Vec<String> = job.iter().map(ToString::to_string).collect();
            failed.push(format!("trials {}: {tail}", names.join(", ")));
        }
        let per = start.elapsed().as_secs_f64() / ran as f64;
        let eta = per * (total - finished) as f64 / workers.max(1) as f64;
        eprintln!("sweep: {finished}/{total} trials done, ETA {eta:.0} s");
    }
    if !failed.is_empty() {
        bail!("{} jobs failed (rerun to retry them):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(ran)
}

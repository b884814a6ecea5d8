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
/// [`THREADS_PER_JOB`] threads, starting the next job as soon as any running one ends; each
/// job's stderr goes, as it is written, to `dir/logs/<trial id>.log` (one file, hard-linked
/// under each of the job's trial ids); prints progress with an ETA.
pub fn run_local(dir: &Path, trials: &[Trial], workers: usize, trainer_exe: &Path) -> anyhow::Result<usize> {
    let paths = write_trials(dir, trials)?;
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let done = finished_ids(dir)?;
    let todo: Vec<usize> = (0..trials.len()).filter(|&i| !done.contains(&trials[i].id)).collect();
    let jobs: Vec<Vec<usize>> = group_jobs(todo.iter().map(|&i| &trials[i]))
        .into_iter()
        .map(|job| job.into_iter().map(|k| todo[k]).collect())
        .collect();
    let total = trials.len();
    let workers = workers.max(1);
    let mut finished = total - todo.len();
    eprintln!(
        "sweep: {} trials, {finished} already done, {} to run as {} jobs on {workers} workers (logs in {})",
        total,
        todo.len(),
        jobs.len(),
        logs.display()
    );
    let start = Instant::now();
    let (ended_tx, ended) = std::sync::mpsc::channel::<(usize, std::io::Result<std::process::ExitStatus>)>();
    let (mut next, mut running, mut ran) = (0usize, 0usize, 0usize);
    let mut failed = Vec::new();
    let log_of = |job: &[usize]| logs.join(format!("{}.log", trials[job[0]].id));
    loop {
        while running < workers && next < jobs.len() {
            let job = &jobs[next];
            let log_path = log_of(job);
            let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
            for &i in &job[1..] {
                let link = logs.join(format!("{}.log", trials[i].id));
                let _ = std::fs::remove_file(&link);
                std::fs::hard_link(&log_path, &link)
                    .with_context(|| format!("linking {} to {}", link.display(), log_path.display()))?;
            }
            let mut child = std::process::Command::new(trainer_exe)
                .arg("trial")
                .args(job.iter().map(|&i| &paths[i]))
                .env("RAYON_NUM_THREADS", THREADS_PER_JOB.to_string())
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::from(log))
                .spawn()
                .with_context(|| format!("starting {}", trainer_exe.display()))?;
            let tx = ended_tx.clone();
            let k = next;
            // one waiting thread per child: whichever ends first is the one received
            std::thread::spawn(move || {
                let _ = tx.send((k, child.wait()));
            });
            running += 1;
            next += 1;
        }
        if running == 0 {
            break;
        }
        let (k, status) = ended.recv().context("waiting for a job")?;
        running -= 1;
        let job = &jobs[k];
        finished += job.len();
        ran += job.len();
        let success = status.as_ref().is_ok_and(std::process::ExitStatus::success);
        if !success {
            let log_path = log_of(job);
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            let tail: String = text.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            let names: Vec<String> = job.iter().map(ToString::to_string).collect();
            let how = match &status {
                Ok(s) => s.to_string(),
                Err(e) => format!("not waited for: {e}"),
            };
            failed.push(format!("trials {} ({how}; {}): {tail}", names.join(", "), log_path.display()));
        }
        // wall seconds per trial at this pool's parallelism (not divided by the workers again)
        let per = start.elapsed().as_secs_f64() / ran as f64;
        let eta = per * (total - finished) as f64;
        eprintln!("sweep: {finished}/{total} trials done, ETA {eta:.0} s");
    }
    if !failed.is_empty() {
        bail!("{} jobs failed (rerun to retry them):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(ran)
}

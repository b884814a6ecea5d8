//! Running a sweep's trials: on a local pool of `trainer trial` processes (resumable: the
//! finished trials are skipped), or emitted as trial files and a Slurm job-array script.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};

use crate::sweep::cache::prior_key;
use crate::sweep::job::check_one_job;
use crate::sweep::results::{read_results, RESULTS_FILE, REVISION};
use crate::sweep::trial::{group_jobs, has_tuning_state, job_key, Trial};

/// Threads per job: one. Two one-thread jobs side by side against one two-thread job at a
/// time, measured in docs/decisions/0017-sweep-jobs.md, and every stage of a job but
/// TD3+BC (data, labels, the reward model, evaluation) runs on one thread anyway.
pub const THREADS_PER_JOB: usize = 1;

/// Writes each trial's config to `dir/trials/<id>.json` (by id, so that processes sharing a
/// sweep folder on different restrictions of its grid never overwrite each other's trial
/// files); returns their paths.
pub fn write_trials(dir: &Path, trials: &[Trial]) -> anyhow::Result<Vec<PathBuf>> {
    let trials_dir = dir.join("trials");
    std::fs::create_dir_all(&trials_dir).with_context(|| format!("creating {}", trials_dir.display()))?;
    trials
        .iter()
        .map(|t| {
            let path = trials_dir.join(format!("{}.json", t.id));
            sim_server::dataset::write_atomically(&path, &serde_json::to_vec_pretty(t)?)?;
            Ok(path)
        })
        .collect()
}

/// Seconds until the jobs `left` (each its kind and the seconds it has run, 0 if queued)
/// are done: each at its kind's mean measured wall time, less what it has run, spread over
/// `workers`. A kind with no finished job yet gives no estimate (`Err` names it): taking
/// another kind's time for it said "ETA 2 s" from two one-second PID jobs while hour-long
/// tunings ran.
pub fn eta_s<'a>(
    left: &[(&'a str, f64)],
    measured: &BTreeMap<&str, (f64, usize)>,
    workers: usize,
) -> Result<f64, &'a str> {
    let work = left.iter().try_fold(0.0, |work, &(kind, ran)| match measured.get(kind).filter(|m| m.1 > 0) {
        Some(m) => Ok(work + (m.0 / m.1 as f64 - ran).max(0.0)),
        None => Err(kind),
    })?;
    Ok(work / workers.max(1) as f64)
}

/// `--emit slurm --into DIR`: the trial configs, one list of trial files per job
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
    for path in [dir, trainer_exe] {
        if path.to_string_lossy().contains(['\'', '"', '\n']) {
            anyhow::bail!(
                "{}: a path with a quote or a line break cannot be written into a Slurm script; use another folder",
                path.display()
            );
        }
    }
    // single-quoted for the shell; in a #SBATCH line sbatch groups by double quotes, takes a
    // backslash as an escape and an unescaped `#` as a comment (src/sbatch/opt.c)
    let quoted = |p: &Path| format!("'{}'", p.display());
    let sbatch_output =
        format!("\"{}/slurm-%A_%a.out\"", dir.display().to_string().replace('\\', "\\\\").replace('#', "\\#"));
    let text = format!(
        "#!/bin/bash\n#SBATCH --job-name=paint-{name}\n#SBATCH --array=0-{last}\n#SBATCH --cpus-per-task={THREADS_PER_JOB}\n#SBATCH --output={sbatch_output}\n# One PAINT-rs job per array task: the trials listed in jobs/<task>.txt (those that differ only\n# in λ, tuned as one ensemble); rows go to {dir}/{RESULTS_FILE}.\n# Merge with: trainer sweep-report {dir} --out REPORT_DIR\nset -euo pipefail\nexport RAYON_NUM_THREADS={THREADS_PER_JOB}\nmapfile -t trials < {dir_q}/jobs/\"${{SLURM_ARRAY_TASK_ID}}\".txt\n# --claim: the task takes its job's claim, as a local pool's job does (another process on\n# this folder running the job is waited for; the trials it leaves without a row run here).\nexec {exe} trial --claim \"${{trials[@]}}\"\n",
        name = trials.first().map_or("sweep", |t| t.sweep.as_str()),
        last = jobs.len().saturating_sub(1),
        dir = dir.display(),
        dir_q = quoted(dir),
        exe = quoted(trainer_exe),
    );
    sim_server::dataset::write_atomically(&script, text.as_bytes())?;
    Ok(script)
}

/// The order the local pool starts `jobs` (positions in `trials`) in: the PID jobs first
/// (seconds each: every report's baselines are in within minutes of a start), then the
/// jobs of each π_priori in turn — the first job of every prior, then the second of every
/// prior, … — so that the workers train different priors side by side instead of one
/// worker waiting on the cache lock of the prior another is training (the grid lists a
/// patient's jobs together, and a paper-profile π_priori is a third of an hour on one
/// thread). Before those, the jobs a stopped run left half-trained (`resumed`: a saved
/// tuning state): they go on from where they stopped, and hours of training no longer wait
/// on disk behind jobs that start from nothing. Within a group the grid's order is kept;
/// the results do not depend on the order.
pub fn schedule(
    trials: &[Trial],
    jobs: impl IntoIterator<Item = Vec<usize>>,
    resumed: impl Fn(&Trial) -> bool,
) -> Vec<Vec<usize>> {
    let mut pid = Vec::new();
    let mut half_trained = Vec::new();
    let mut groups: Vec<(String, std::collections::VecDeque<Vec<usize>>)> = Vec::new();
    for job in jobs {
        let t = &trials[job[0]];
        if t.paint().is_none() {
            pid.push(job);
            continue;
        }
        if resumed(t) {
            half_trained.push(job);
            continue;
        }
        let key = prior_key(t);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, q)) => q.push_back(job),
            None => groups.push((key, [job].into())),
        }
    }
    let mut out = pid;
    out.append(&mut half_trained);
    while groups.iter().any(|(_, q)| !q.is_empty()) {
        for (_, q) in &mut groups {
            out.extend(q.pop_front());
        }
    }
    out
}

/// Runs every unfinished trial on `workers` local `trainer trial` processes, one job (the
/// unfinished trials of one [`group_jobs`] group) per process with
/// [`THREADS_PER_JOB`] threads, starting the next job as soon as any running one ends; each
/// job's stderr goes, as it is written, to `dir/logs/<trial id>.log` (one file, hard-linked
/// under each of the job's trial ids); prints progress with an ETA. Other sweep processes
/// may run on the same folder at the same time: each job runs in one of them
/// ([`take_job`]).
pub fn run_local(dir: &Path, trials: &[Trial], workers: usize, trainer_exe: &Path) -> anyhow::Result<usize> {
    let paths = write_trials(dir, trials)?;
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let (mut jobs, todo) = unfinished_jobs(dir, trials)?;
    let total = trials.len();
    let workers = workers.max(1);
    let mut finished = total - todo;
    tracing::info!(
        "sweep: {} trials, {finished} already done, {todo} to run as {} jobs on {workers} workers (logs in {})",
        total,
        jobs.len(),
        logs.display()
    );
    let start = Instant::now();
    let (ended_tx, ended) = std::sync::mpsc::channel::<(usize, std::io::Result<std::process::ExitStatus>)>();
    let (mut running, mut ran) = (0usize, 0usize);
    let mut queue = JobQueue::default();
    let mut failed = Vec::new();
    let kind = |job: &[usize]| trials[job[0]].kind_name();
    let mut started: Vec<Option<Instant>> = vec![None; jobs.len()];
    let mut measured: BTreeMap<&'static str, (f64, usize)> = BTreeMap::new();
    let log_of = |job: &[usize]| logs.join(format!("{}.log", trials[job[0]].id));
    loop {
        while running < workers {
            let Some((k, claim)) = queue.next(dir, trials, &mut jobs, running, &mut finished)? else { break };
            let job = &jobs[k];
            let others: Vec<&str> = job[1..].iter().map(|&i| trials[i].id.as_str()).collect();
            let mut child =
                start_job(trainer_exe, job.iter().map(|&i| &paths[i]), &log_of(job), claim, &logs, &others)?;
            let tx = ended_tx.clone();
            // one waiting thread per child: whichever ends first is the one received
            std::thread::spawn(move || {
                let _ = tx.send((k, child.wait()));
            });
            started[k] = Some(Instant::now());
            running += 1;
        }
        if running == 0 {
            break;
        }
        let (k, status) = ended.recv().context("waiting for a job")?;
        running -= 1;
        let job = &jobs[k];
        let wall = started[k].take().map_or(0.0, |t| t.elapsed().as_secs_f64());
        let m = measured.entry(kind(job)).or_insert((0.0, 0));
        *m = (m.0 + wall, m.1 + 1);
        finished += job.len();
        ran += job.len();
        let success = status.as_ref().is_ok_and(std::process::ExitStatus::success);
        if !success {
            failed.push(failure(job.iter().map(|&i| trials[i].id.as_str()), &status, &log_of(job)));
        }
        let left: Vec<(&'static str, f64)> = (0..jobs.len())
            .filter(|&j| (j >= queue.next || started[j].is_some()) && !jobs[j].is_empty())
            .map(|j| (kind(&jobs[j]), started[j].map_or(0.0, |t| t.elapsed().as_secs_f64())))
            .collect();
        let eta = match eta_s(&left, &measured, workers) {
            Ok(s) => format!("{s:.0} s"),
            Err(kind) => format!("unknown until a {kind} job ends"),
        };
        tracing::info!(
            "sweep: {finished}/{total} trials done in {:.0} s, ETA {eta} (from the measured job times by kind)",
            start.elapsed().as_secs_f64()
        );
    }
    if !failed.is_empty() {
        bail!("{} jobs failed (rerun to retry them):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(ran)
}

/// The jobs of the trials without a row in `dir`'s results (their indices into `trials`,
/// in [`schedule`]'s order), and how many trials they hold.
fn unfinished_jobs(dir: &Path, trials: &[Trial]) -> anyhow::Result<(Vec<Vec<usize>>, usize)> {
    let finished_rows = read_results(&dir.join(RESULTS_FILE))?;
    warn_of_other_builds(&finished_rows, dir);
    let done: BTreeSet<String> = finished_rows.into_iter().map(|r| r.trial.id).collect();
    let todo: Vec<usize> = (0..trials.len()).filter(|&i| !done.contains(&trials[i].id)).collect();
    let jobs = schedule(
        trials,
        group_jobs(todo.iter().map(|&i| &trials[i])).into_iter().map(|job| job.into_iter().map(|k| todo[k]).collect()),
        has_tuning_state,
    );
    Ok((jobs, todo.len()))
}

/// Which job runs next: the queue's position, and the jobs whose claim another process
/// on this folder holds, tried again whenever a slot is free and waited for when nothing
/// of ours runs (so that the report holds their rows).
#[derive(Default)]
struct JobQueue {
    /// The first job of the queue not yet taken.
    next: usize,
    deferred: std::collections::VecDeque<usize>,
}

impl JobQueue {
    /// The next job whose claim is ours and that still has trials without a row: first the
    /// deferred ones, in their order, then the queue; with nothing of ours `running`, a
    /// deferred one is waited for. `None` when none is left to start now.
    fn next(
        &mut self,
        dir: &Path,
        trials: &[Trial],
        jobs: &mut [Vec<usize>],
        running: usize,
        finished: &mut usize,
    ) -> anyhow::Result<Option<(usize, File)>> {
        let mut retry = std::mem::take(&mut self.deferred);
        while let Some(k) = retry.pop_front() {
            match take_job(dir, trials, &mut jobs[k], false, finished)? {
                Take::Elsewhere => self.deferred.push_back(k),
                Take::Done => {}
                Take::Run(claim) => {
                    self.deferred.extend(retry);
                    return Ok(Some((k, claim)));
                }
            }
        }
        while self.next < jobs.len() {
            let k = self.next;
            self.next += 1;
            match take_job(dir, trials, &mut jobs[k], false, finished)? {
                Take::Elsewhere => {
                    tracing::info!(
                        "sweep: the job of trial {} runs in another sweep process on this folder; this one takes the next and waits for it at the end",
                        trials[jobs[k][0]].id
                    );
                    self.deferred.push_back(k);
                }
                Take::Done => {}
                Take::Run(claim) => return Ok(Some((k, claim))),
            }
        }
        // nothing of ours runs: wait for the deferred ones in turn
        if running == 0 {
            while let Some(k) = self.deferred.pop_front() {
                tracing::info!(
                    "sweep: waiting for the job of trial {}, which another sweep process runs",
                    trials[jobs[k][0]].id
                );
                if let Take::Run(claim) = take_job(dir, trials, &mut jobs[k], true, finished)? {
                    return Ok(Some((k, claim)));
                }
            }
        }
        Ok(None)
    }
}

/// Warns when rows of `finished` came from other trainer builds (their trials are not
/// rerun) than this one.
fn warn_of_other_builds(finished: &[crate::sweep::results::ResultRow], dir: &Path) {
    let others: BTreeSet<&str> = finished
        .iter()
        .map(|r| r.trainer_revision.as_str())
        .filter(|&r| r != REVISION)
        .map(|r| if r.is_empty() { "(older builds)" } else { r })
        .collect();
    if !others.is_empty() {
        tracing::warn!(
            "sweep: resuming rows written by other trainer builds ({}); this build is {REVISION}. Their trials are not rerun; delete {} to retrain them all",
            others.into_iter().collect::<Vec<_>>().join(", "),
            dir.join(RESULTS_FILE).display()
        );
    }
}

/// Starts one job: `trainer trial --claim` on its trial files `configs`, its stderr into
/// `log_path` (hard-linked in `logs` under each of the job's other trial ids, `others`),
/// the job's `claim` handed over on its stdin.
fn start_job<'a>(
    trainer_exe: &Path,
    configs: impl Iterator<Item = &'a PathBuf>,
    log_path: &Path,
    claim: std::fs::File,
    logs: &Path,
    others: &[&str],
) -> anyhow::Result<std::process::Child> {
    let log = std::fs::File::create(log_path).with_context(|| format!("creating {}", log_path.display()))?;
    for id in others {
        let link = logs.join(format!("{id}.log"));
        let _ = std::fs::remove_file(&link);
        std::fs::hard_link(log_path, &link)
            .with_context(|| format!("linking {} to {}", link.display(), log_path.display()))?;
    }
    std::process::Command::new(trainer_exe)
        .args(["trial", "--claim"])
        .args(configs)
        .env("RAYON_NUM_THREADS", THREADS_PER_JOB.to_string())
        // the job's claim, held as long as the job runs (also past this process): the
        // child takes it over from its stdin (`trial --claim`, [`open_claim`])
        .stdin(std::process::Stdio::from(claim))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::from(log))
        .spawn()
        .with_context(|| format!("starting {}", trainer_exe.display()))
}

/// The line a failed job leaves in the pool's error: its trials, how it ended, its log
/// and the log's last three lines.
fn failure<'a>(
    ids: impl Iterator<Item = &'a str>,
    status: &std::io::Result<std::process::ExitStatus>,
    log_path: &Path,
) -> String {
    let text = std::fs::read_to_string(log_path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let tail = lines[lines.len().saturating_sub(3)..].join(" | ");
    let how = match status {
        Ok(s) => s.to_string(),
        Err(e) => format!("not waited for: {e}"),
    };
    format!("trials {} ({how}; {}): {tail}", ids.collect::<Vec<_>>().join(", "), log_path.display())
}

/// `trainer trial --claim` (what every job's process runs, a local pool's and a Slurm
/// array task's): takes the claim of the job `trials` form in this process
/// ([`claim_path`]), waiting while another process holds it. Returns the claim, to be held
/// while the job runs, and the trials still without a row: none when another process
/// finished them meanwhile. So array tasks and local sweeps on one folder run each trial
/// once. A waiting array task holds its allocation idle meanwhile (and counts it against
/// its time limit).
pub fn claim_job(trials: &[Trial]) -> anyhow::Result<(Option<File>, Vec<Trial>)> {
    let Some(first) = trials.first() else { return Ok((None, Vec::new())) };
    check_one_job(trials)?;
    let dir = &first.sweep_dir;
    let mut job: Vec<usize> = (0..trials.len()).collect();
    let mut finished = 0;
    let mut take = take_job(dir, trials, &mut job, false, &mut finished)?;
    if let Take::Elsewhere = take {
        tracing::info!(
            "trial: another process on {} runs the job of trial {}; waiting for it, then running the trials it leaves without a row",
            dir.display(),
            first.id
        );
        take = take_job(dir, trials, &mut job, true, &mut finished)?;
    }
    Ok(match take {
        Take::Run(claim) => (Some(claim), job.iter().map(|&i| trials[i].clone()).collect()),
        Take::Done | Take::Elsewhere => {
            tracing::info!(
                "trial: every trial of the job of trial {} has a row in {}; nothing to run",
                first.id,
                dir.display()
            );
            (None, Vec::new())
        }
    })
}

/// What became of a job this process tried to take ([`take_job`]).
enum Take {
    /// Another process holds its claim: it runs there.
    Elsewhere,
    /// Every trial of it has a row (counted as finished).
    Done,
    /// Ours to run, holding its claim: an open file with the lock.
    Run(File),
}

/// Claims `job` (positions in `trials`) for this process: an exclusive lock on
/// [`claim_path`]. The pool hands it to the job's process as its stdin, which takes it over
/// ([`claim_job`], `trainer trial --claim`, [`open_claim`]) and holds it exactly as long as
/// the job runs, also if this sweep process is stopped first. Several `trainer sweep` processes and
/// Slurm array tasks can therefore share one folder (another worker added to a running
/// sweep, two chains of sweeps meeting on one): each job runs in one of them. The results
/// are read again under the claim and `job` keeps only its trials without a row (those with
/// one count as `finished`), so a job another process has finished since this one started
/// is not run twice. Without `wait` a claim held elsewhere is [`Take::Elsewhere`]; with it,
/// this blocks until the claim is released. Locks are `flock(2)`: a local pool's on a
/// local file system (NFS emulates them with POSIX locks, which the pool releases when it
/// closes its copy after starting the job's process, before the child takes them over);
/// an array task's own claim holds wherever the file system's locks reach every host.
fn take_job(
    dir: &Path,
    trials: &[Trial],
    job: &mut Vec<usize>,
    wait: bool,
    finished: &mut usize,
) -> anyhow::Result<Take> {
    let path = claim_path(dir, &trials[job[0]]);
    let claim = open_claim(&path).with_context(|| format!("creating {}", path.display()))?;
    if wait {
        claim.lock().with_context(|| format!("locking {}", path.display()))?;
    } else {
        match claim.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => return Ok(Take::Elsewhere),
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()))
            }
        }
    }
    let done: BTreeSet<String> = read_results(&dir.join(RESULTS_FILE))?.into_iter().map(|r| r.trial.id).collect();
    let before = job.len();
    job.retain(|&i| !done.contains(&trials[i].id));
    *finished += before - job.len();
    Ok(if job.is_empty() { Take::Done } else { Take::Run(claim) })
}

/// The claim file `path`: this process's stdin where that is the file (the local pool
/// starts a job's process with the claim it holds as its stdin, and locking the same open
/// file again succeeds at once, so the claim passes to the child with no moment free
/// between the two), else the file opened anew.
fn open_claim(path: &Path) -> std::io::Result<File> {
    #[cfg(unix)]
    {
        use std::os::fd::AsFd as _;
        use std::os::unix::fs::MetadataExt as _;
        let stdin = std::io::stdin().as_fd().try_clone_to_owned().map(File::from);
        if let (Ok(stdin), Ok(want)) = (stdin, std::fs::metadata(path)) {
            if stdin.metadata().is_ok_and(|m| m.is_file() && m.dev() == want.dev() && m.ino() == want.ino()) {
                return Ok(stdin);
            }
        }
    }
    File::create(path)
}

/// The claim file of the job `t` belongs to: `dir/trials/job-<key>.claim`, named by the
/// job's key ([`job_key`], without the folder's path), not by its first unfinished trial,
/// so that a process that finds part of a job's rows written (a job in its evaluations)
/// claims the same job as the process running it.
pub fn claim_path(dir: &Path, t: &Trial) -> PathBuf {
    let mut keyed = t.clone();
    keyed.sweep_dir = PathBuf::new();
    dir.join("trials").join(format!("job-{}.claim", job_key(&keyed)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_job_names_its_trials_how_it_ended_and_its_logs_last_lines() {
        use std::os::unix::process::ExitStatusExt;
        let dir = tempfile::tempdir().expect("tmp");
        let log = dir.path().join("a.log");
        std::fs::write(&log, "start\nepoch 1\nepoch 2\nerror: the reward model is missing\n").expect("log");
        let exited = Ok(std::process::ExitStatus::from_raw(1 << 8));
        let line = failure(["abc", "def"].into_iter(), &exited, &log);
        assert!(line.starts_with("trials abc, def (exit status: 1; "), "{line}");
        assert!(line.ends_with("): epoch 1 | epoch 2 | error: the reward model is missing"), "{line}");
        let lost = Err(std::io::Error::other("no child"));
        let line = failure(["abc"].into_iter(), &lost, &dir.path().join("none.log"));
        assert!(line.contains("not waited for: no child") && line.ends_with("): "), "{line}");
    }

    #[test]
    fn the_eta_weighs_each_job_by_its_kinds_measured_time() {
        let mut measured = BTreeMap::new();
        assert_eq!(eta_s(&[("pid", 0.0)], &measured, 2), Err("pid"), "nothing measured yet");
        assert_eq!(eta_s(&[], &measured, 2), Ok(0.0), "nothing left");
        measured.insert("paint", (600.0, 2)); // 300 s a PAINT job
        measured.insert("pid", (4.0, 2)); // 2 s a PID job
                                          // a PAINT job 100 s in, one queued, three PIDs queued, two workers
        let left = [("paint", 100.0), ("paint", 0.0), ("pid", 0.0), ("pid", 0.0), ("pid", 0.0)];
        assert_eq!(eta_s(&left, &measured, 2), Ok((200.0 + 300.0 + 6.0) / 2.0));
        // a job past its mean adds nothing
        assert_eq!(eta_s(&[("pid", 9.0), ("paint", 250.0)], &measured, 1), Ok(50.0));
        // a kind not measured yet gives no estimate, however many of another kind ended
        let only_pid = BTreeMap::from([("pid", (4.0, 2))]);
        assert_eq!(eta_s(&[("pid", 0.0), ("paint", 0.0)], &only_pid, 1), Err("paint"));
    }
}

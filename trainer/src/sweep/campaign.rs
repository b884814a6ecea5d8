//! Campaigns (`trainer campaign FILE`): the sweeps of an experiment in one file. Chains run
//! side by side, each chain's jobs one after the other; a job is one `trainer sweep` (sweep
//! file, profile, seeds, run folder) with a committed rows folder under `results/`. Before
//! a job starts, the committed rows its run folder lacks are added to it (so a fresh
//! checkout goes on from what was committed instead of rerunning it); while it runs and when
//! it ends, the run's rows the committed folder lacks are added there; then the reports are
//! written. Rows are merged by trial id and never removed or reordered: neither a stale run
//! folder nor a stale commit loses a row. `--sync` does only the merging back and the
//! reports (safe while the campaign runs, from another shell); `--plan` prints what is done
//! and what is left. Training state stays in the run folders (ignored by git).
//!
//! ```toml
//! about = "what the campaign is for"
//! [[chain]]
//! workers = 2
//! [[chain.job]]
//! sweep = "sweeps/bg-targets-slider.toml"
//! profile = "paper"
//! seeds = [2]
//! out = "runs/bg-targets-slider-seed2"
//! rows = "results/bg-targets-slider/seed-2"
//! cache = "runs/cache"            # optional: one cache shared by the jobs
//! report = false                  # a report of the job's rows in rows/report
//! [[report]]                      # reports over several rows folders, after every chain
//! inputs = ["results/bg-targets-slider", "results/bg-targets-slider/seed-2"]
//! out = "results/bg-targets-slider/three-seeds/report"
//! ```
//!
//! Paths are relative to the folder the command runs in (the repository root).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Deserialize;

use crate::learn::Profile;
use crate::sweep::results::{append_line, read_locked, RESULTS_FILE};
use crate::sweep::{report, run_local, SweepFile, Trial};

/// How often a running campaign copies its rows back to the committed folders.
const SYNC_EVERY: Duration = Duration::from_secs(600);

/// A campaign file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Campaign {
    /// What the campaign is for.
    #[serde(default)]
    pub about: String,
    /// Chains, run side by side.
    #[serde(default)]
    pub chain: Vec<Chain>,
    /// Reports over several rows folders, written after every chain.
    #[serde(default)]
    pub report: Vec<ReportSpec>,
}

/// Jobs run one after the other.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chain {
    /// Parallel trials of each of its sweeps (`trainer sweep --workers`).
    #[serde(default = "one")]
    pub workers: usize,
    /// The jobs, in order.
    pub job: Vec<Job>,
}

fn one() -> usize {
    1
}

/// One sweep of a chain.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    /// Sweep file.
    pub sweep: PathBuf,
    /// Epoch budget.
    pub profile: Profile,
    /// Restrict the grid to these seeds.
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    /// Restrict the grid to these patients.
    #[serde(default)]
    pub patients: Option<Vec<String>>,
    /// Run folder (ignored by git: training state, trial configs, logs, rows).
    pub out: PathBuf,
    /// Committed rows folder (`rows/results.jsonl`).
    pub rows: PathBuf,
    /// A cache folder shared with other jobs (`out/cache` links to it).
    #[serde(default)]
    pub cache: Option<PathBuf>,
    /// Write a report of the committed rows into `rows/report`.
    #[serde(default)]
    pub report: bool,
}

/// A report over several rows folders.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportSpec {
    /// Rows folders (each with a `results.jsonl`).
    pub inputs: Vec<PathBuf>,
    /// Report folder.
    pub out: PathBuf,
}

impl Campaign {
    /// Reads and checks a campaign file: every sweep file loads, no run folder belongs to
    /// two jobs, every report has inputs.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let c: Self = toml::from_str(&text).with_context(|| format!("{} is not a campaign file", path.display()))?;
        let mut outs = BTreeSet::new();
        for (i, job) in c.jobs().enumerate() {
            SweepFile::load(&job.sweep).with_context(|| format!("{}: job {}", path.display(), i + 1))?;
            if !outs.insert(&job.out) {
                bail!(
                    "{}: job {} runs in {}, which another job already runs in; give each job its own out (a cache can be shared)",
                    path.display(),
                    i + 1,
                    job.out.display()
                );
            }
        }
        if let Some(chain) = c.chain.iter().position(|ch| ch.workers == 0 || ch.job.is_empty()) {
            bail!("{}: chain {} needs workers >= 1 and at least one [[chain.job]]", path.display(), chain + 1);
        }
        if let Some(r) = c.report.iter().find(|r| r.inputs.is_empty()) {
            bail!("{}: the report into {} has no inputs", path.display(), r.out.display());
        }
        Ok(c)
    }

    /// Every job, chain by chain.
    pub fn jobs(&self) -> impl Iterator<Item = &Job> {
        self.chain.iter().flat_map(|c| &c.job)
    }
}

/// The id of a result row's line (`{"trial":{"id":"…"`), read without parsing the row.
fn row_id(line: &str) -> Option<&str> {
    let rest = line.strip_prefix("{\"trial\":{\"id\":\"")?;
    rest.split('"').next()
}

/// The complete lines of a rows file's text (a torn last line, from a writer stopped
/// mid-append, is left out: its trial runs again).
fn complete_lines(text: &str) -> impl Iterator<Item = &str> {
    let n = if text.ends_with('\n') { text.lines().count() } else { text.lines().count().saturating_sub(1) };
    text.lines().take(n)
}

/// The trial ids of a rows file's complete lines, read under a shared lock (never half of
/// a row being appended); none for a missing file.
fn ids_in(path: &Path) -> anyhow::Result<BTreeSet<String>> {
    let text = read_locked(path)?.unwrap_or_default();
    Ok(complete_lines(&text).filter_map(row_id).map(str::to_string).collect())
}

/// An exclusive lock for merges into `into`, held until the file it returns is dropped.
fn merge_lock(into: &Path) -> anyhow::Result<std::fs::File> {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    std::path::absolute(into)?.hash(&mut h);
    let path = std::env::temp_dir().join(format!("paint-rs-merge-{:016x}.lock", h.finish()));
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    f.lock().with_context(|| format!("locking {}", path.display()))?;
    Ok(f)
}

/// Appends to `into` every row of `from` whose trial has none in `into`, each line as it
/// is (byte for byte), in `from`'s order; returns how many. A missing `from` adds nothing.
pub fn merge_rows(from: &Path, into: &Path) -> anyhow::Result<usize> {
    let Some(text) = read_locked(from)? else { return Ok(0) };
    // one merge into a file at a time (a campaign's periodic sync, its end-of-job sync and a
    // `--sync` from another shell), so that two never both find a row missing and add it
    // twice; the lock file lives in the temporary folder, not beside the committed rows
    let _merging = merge_lock(into)?;
    let have = ids_in(into)?;
    let mut missing = Vec::new();
    for (i, line) in complete_lines(&text).enumerate() {
        let Some(id) = row_id(line) else {
            bail!("{}, line {}: not a result row (it does not start with its trial's id)", from.display(), i + 1);
        };
        if !have.contains(id) {
            missing.push(line);
        }
    }
    if let (Some(dir), false) = (into.parent(), missing.is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    for line in &missing {
        append_line(into, line)?;
    }
    Ok(missing.len())
}

/// The committed rows into the run folder, then the cache link.
fn prepare(job: &Job) -> anyhow::Result<()> {
    std::fs::create_dir_all(&job.out).with_context(|| format!("creating {}", job.out.display()))?;
    let added = merge_rows(&job.rows.join(RESULTS_FILE), &job.out.join(RESULTS_FILE))?;
    if added > 0 {
        tracing::info!("campaign: {} committed rows of {} added to {}", added, job.rows.display(), job.out.display());
    }
    if let Some(cache) = &job.cache {
        let link = job.out.join("cache");
        std::fs::create_dir_all(cache).with_context(|| format!("creating {}", cache.display()))?;
        if link.symlink_metadata().is_err() {
            let target = std::path::absolute(cache)?;
            std::os::unix::fs::symlink(&target, &link)
                .with_context(|| format!("linking {} to {}", link.display(), target.display()))?;
        }
    }
    Ok(())
}

/// The run folder's rows into the committed folder; returns how many were new.
fn sync_job(job: &Job) -> anyhow::Result<usize> {
    merge_rows(&job.out.join(RESULTS_FILE), &job.rows.join(RESULTS_FILE))
}

/// Copies every job's new rows back and writes the reports (`--sync`, and a campaign's end).
pub fn sync(campaign: &Campaign) -> anyhow::Result<()> {
    for job in campaign.jobs() {
        let added = sync_job(job)?;
        if added > 0 {
            println!("{}: {added} new rows from {}", job.rows.display(), job.out.display());
        }
    }
    for job in campaign.jobs().filter(|j| j.report) {
        if job.rows.join(RESULTS_FILE).is_file() {
            let rows = report(std::slice::from_ref(&job.rows), &job.rows.join("report"))?;
            println!("{}: report of {} rows", job.rows.join("report").display(), rows.len());
        }
    }
    for r in &campaign.report {
        if let Some(missing) = r.inputs.iter().find(|d| !d.join(RESULTS_FILE).is_file()) {
            println!("{}: not written yet ({} has no rows)", r.out.display(), missing.display());
            continue;
        }
        let rows = report(&r.inputs, &r.out)?;
        println!("{}: report of {} rows", r.out.display(), rows.len());
    }
    Ok(())
}

/// A job's run folder (absolute) and the trials of its sweep there.
fn trials(job: &Job) -> anyhow::Result<(PathBuf, Vec<Trial>)> {
    let sweep = SweepFile::load(&job.sweep)?;
    let dir = std::path::absolute(&job.out)?;
    let trials = sweep
        .expand_restricted(&dir, job.profile, job.patients.as_deref(), job.seeds.as_deref())
        .map_err(|e| anyhow::anyhow!("{}: {e}", job.sweep.display()))?;
    Ok((dir, trials))
}

/// A job's trials and how many have a row in the run folder or the committed one.
fn progress(job: &Job) -> anyhow::Result<(usize, usize)> {
    let (_, trials) = trials(job)?;
    let mut done = ids_in(&job.out.join(RESULTS_FILE))?;
    done.extend(ids_in(&job.rows.join(RESULTS_FILE))?);
    Ok((trials.len(), trials.iter().filter(|t| done.contains(&t.id)).count()))
}

/// A profile as the command line names it.
fn profile_name(p: Profile) -> String {
    clap::ValueEnum::to_possible_value(&p).map(|v| v.get_name().to_string()).unwrap_or_default()
}

/// What is done and what is left (`--plan`).
pub fn plan(campaign: &Campaign) -> anyhow::Result<String> {
    let mut out = String::new();
    for (c, chain) in campaign.chain.iter().enumerate() {
        out += &format!("chain {} ({} workers):\n", c + 1, chain.workers);
        for job in &chain.job {
            let (trials, done) = progress(job)?;
            let seeds = job
                .seeds
                .as_ref()
                .map(|s| format!(" --seeds {}", s.iter().map(u64::to_string).collect::<Vec<_>>().join(",")))
                .unwrap_or_default();
            let patients = job.patients.as_ref().map(|p| format!(" --patients '{}'", p.join(","))).unwrap_or_default();
            out += &format!(
                "  {} --profile {}{seeds}{patients}: {done} of {trials} trials have rows; {} → {}\n",
                job.sweep.display(),
                profile_name(job.profile),
                job.out.display(),
                job.rows.display()
            );
        }
    }
    for r in &campaign.report {
        out += &format!("report {} from {} rows folders\n", r.out.display(), r.inputs.len());
    }
    Ok(out)
}

/// Runs the campaign: every chain side by side, each job resumed from the rows it has, the
/// rows copied back every ten minutes and after each job, then [`sync`].
pub fn run(campaign: &Campaign, trainer_exe: &Path) -> anyhow::Result<()> {
    let done = AtomicBool::new(false);
    let started = Instant::now();
    let outcome = std::thread::scope(|s| {
        let syncer = s.spawn(|| {
            let mut last = Instant::now();
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(500));
                if last.elapsed() >= SYNC_EVERY {
                    last = Instant::now();
                    for job in campaign.jobs() {
                        if let Err(e) = sync_job(job) {
                            tracing::warn!("campaign: copying the rows of {} back: {e:#}", job.out.display());
                        }
                    }
                }
            }
        });
        let chains: Vec<_> = campaign
            .chain
            .iter()
            .map(|chain| {
                s.spawn(move || -> anyhow::Result<()> {
                    for job in &chain.job {
                        run_job(job, chain.workers, trainer_exe)?;
                    }
                    Ok(())
                })
            })
            .collect();
        let results: Vec<anyhow::Result<()>> =
            chains.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a chain panicked")))).collect();
        done.store(true, Ordering::Relaxed);
        let _ = syncer.join();
        results
    });
    // a chain that failed leaves the others' rows and reports to be written
    sync(campaign)?;
    println!("campaign: {:.1} h", started.elapsed().as_secs_f64() / 3600.0);
    outcome.into_iter().collect()
}

fn run_job(job: &Job, workers: usize, trainer_exe: &Path) -> anyhow::Result<()> {
    prepare(job)?;
    let (dir, trials) = trials(job)?;
    if trials.is_empty() {
        bail!("{}: its seeds and patients leave no trial of the grid", job.sweep.display());
    }
    tracing::info!(
        "campaign: {} --profile {} into {}",
        job.sweep.display(),
        profile_name(job.profile),
        job.out.display()
    );
    run_local(&dir, &trials, workers, trainer_exe)
        .with_context(|| format!("the sweep {} in {}", job.sweep.display(), job.out.display()))?;
    report(std::slice::from_ref(&dir), &dir.join("report"))?;
    let added = sync_job(job)?;
    tracing::info!("campaign: {} done; {added} new rows in {}", job.out.display(), job.rows.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: &str, x: u32) -> String {
        format!("{{\"trial\":{{\"id\":\"{id}\",\"kind\":\"pid\"}},\"x\":{x}}}")
    }

    #[test]
    fn rows_merge_by_trial_id_byte_for_byte_and_none_is_lost_or_doubled() {
        let dir = tempfile::tempdir().expect("tmp");
        let (committed, run) = (dir.path().join("c.jsonl"), dir.path().join("r/results.jsonl"));
        std::fs::write(&committed, format!("{}\n{}\n", row("aa", 1), row("bb", 2))).expect("write");
        assert_eq!(merge_rows(&committed, &run).expect("into an empty run"), 2);
        std::fs::write(&run, format!("{}\n{}\n{}\n", row("aa", 1), row("bb", 2), row("cc", 3))).expect("write");
        assert_eq!(merge_rows(&run, &committed).expect("back"), 1);
        assert_eq!(merge_rows(&run, &committed).expect("again"), 0, "a second sync adds nothing");
        let text = std::fs::read_to_string(&committed).expect("read");
        assert_eq!(text, format!("{}\n{}\n{}\n", row("aa", 1), row("bb", 2), row("cc", 3)));
        assert_eq!(merge_rows(&dir.path().join("missing"), &committed).expect("missing"), 0);
        // a torn last line of a run (a stopped writer) is not copied
        std::fs::write(&run, format!("{}\n{}", row("dd", 4), &row("ee", 5)[..10])).expect("write");
        assert_eq!(merge_rows(&run, &committed).expect("torn"), 1);
        std::fs::write(&run, "not a row\n").expect("write");
        let e = merge_rows(&run, &committed).expect_err("not a row").to_string();
        assert!(e.contains("line 1") && e.contains("not a result row"), "{e}");
    }

    #[test]
    fn a_campaign_file_is_checked_before_anything_runs() {
        let dir = tempfile::tempdir().expect("tmp");
        let sweep = dir.path().join("s.toml");
        std::fs::write(
            &sweep,
            "format_version = 1\nname = \"s\"\n[grid]\npatients = [\"adult#003\"]\nseeds = [0]\npreferences = [\"target100\"]\nlambdas = [0]\n",
        )
        .expect("sweep");
        let job = |out: &str| {
            format!(
                "[[chain.job]]\nsweep = \"{}\"\nprofile = \"quick\"\nout = \"{out}\"\nrows = \"results/x\"\n",
                sweep.display()
            )
        };
        let file = dir.path().join("c.toml");
        std::fs::write(&file, format!("[[chain]]\n{}{}", job("runs/a"), job("runs/a"))).expect("campaign");
        let e = Campaign::load(&file).expect_err("one run folder, two jobs").to_string();
        assert!(e.contains("runs/a") && e.contains("its own out"), "{e}");
        std::fs::write(&file, format!("[[chain]]\nworkers = 2\n{}{}", job("runs/a"), job("runs/b"))).expect("campaign");
        let c = Campaign::load(&file).expect("valid");
        assert_eq!((c.chain[0].workers, c.jobs().count()), (2, 2));
        let restricted = job("runs/c").replace("rows = ", "patients = [\"adult#003\"]\nrows = ");
        std::fs::write(&file, format!("[[chain]]\n{restricted}")).expect("campaign");
        let plan = plan(&Campaign::load(&file).expect("a job for one patient")).expect("plan");
        assert!(plan.contains("--profile quick --patients 'adult#003': 0 of 1 trials have rows"), "{plan}");
        std::fs::write(&file, format!("[[chain]]\n{}", job("runs/a").replace("quick", "fast"))).expect("campaign");
        assert!(Campaign::load(&file).is_err(), "an unknown profile");
    }
}

//! Sweeps through the real commands on a tiny grid: the local pool, a sweep killed and
//! resumed, and the emitted Slurm array run locally by looping SLURM_ARRAY_TASK_ID all give
//! the same table.

use std::path::{Path, PathBuf};
mod common;
use common::ok;
use std::process::Command;
use std::time::{Duration, Instant};

fn trainer() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_trainer"))
}

/// `trainer sweep FILE --emit ENGINE --into DIR`.
fn emit(file: &Path, engine: &str, dir: &Path) -> std::process::Output {
    Command::new(trainer()).arg("sweep").arg(file).args(["--emit", engine, "--into"]).arg(dir).output().expect("emit")
}

const SWEEP: &str = r#"format_version = 1
name = "tiny"
samples = 2000
episodes = 1
days = 1
[grid]
patients = ["adult#003"]
seeds = [0]
preferences = ["tir2", "target120"]
lambdas = [0, 1]
label_counts = [960]
pid_targets = [120, 140]
[train]
profile = "quick"
prior_epochs = 2
tune_epochs = 1
[train.td3bc]
hidden = [16, 16]
[train.reward_model]
hidden = [16, 16, 16]
max_epochs = 2
patience = 1
"#;

/// trials.csv without the wall-time columns.
fn table(report: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(report.join("trials.csv")).expect("trials.csv");
    text.lines().map(|l| l.split(',').take(30).collect::<Vec<_>>().join(",")).collect()
}

/// trials.csv without the wall-time columns, and report.md without its section "The run"
/// (start times, job time and builds, which differ between two runs of one sweep).
fn report(dir: &Path, out: &Path) -> (Vec<String>, String) {
    ok(&Command::new(trainer()).arg("sweep-report").arg(dir).arg("--out").arg(out).output().expect("report"));
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let at = md.find("## The run\n").unwrap_or_else(|| panic!("no run section:\n{md}"));
    let end = md[at + 1..].find("\n## ").map_or(md.len(), |k| at + 2 + k);
    assert!(md[at..end].contains("`trainer sweep FILE --profile quick --seeds 0"), "{}", &md[at..end]);
    (table(out), format!("{}{}", &md[..at], &md[end..]))
}

/// `trainer sweep FILE --workers N --out DIR`.
fn sweep_command(file: &Path, workers: usize, dir: &Path) -> Command {
    let mut c = Command::new(trainer());
    c.arg("sweep").arg(file).arg("--workers").arg(workers.to_string()).arg("--out").arg(dir);
    c
}

/// [`sweep_command`] started with its stdout and stderr piped.
fn spawn_sweep(file: &Path, workers: usize, dir: &Path) -> std::process::Child {
    let mut c = sweep_command(file, workers, dir);
    c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().expect("sweep")
}

/// [`sweep_command`], which must succeed; its stdout.
fn run_sweep(file: &Path, workers: usize, dir: &Path) -> String {
    ok(&sweep_command(file, workers, dir).output().expect("sweep"))
}

fn rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("results.jsonl")).map_or(0, |t| t.lines().count())
}

#[test]
fn local_pool_resumed_sweep_and_slurm_array_give_the_same_table() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("tiny.toml");
    std::fs::write(&file, SWEEP).expect("sweep file");

    // the local pool, two workers
    let a = tmp.path().join("a");
    let o = run_sweep(&file, 2, &a);
    assert!(o.contains("ran 6 trials"), "{o}");
    let (table_a, md_a) = report(&a, &tmp.path().join("ra"));
    assert_eq!(table_a.len(), 1 + 6);
    assert!(
        md_a.contains("## Preference tir2") && md_a.contains("## PID benchmark") && md_a.contains("## BG targets"),
        "{md_a}"
    );
    // λ = 0 trials evaluate π_priori itself: no tuning time
    let csv = std::fs::read_to_string(tmp.path().join("ra/trials.csv")).expect("trials.csv");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect("column");
    let (lambda, tune_s) = (col("lambda"), col("tune_s"));
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[lambda] == "0" {
            assert_eq!(f[tune_s], "0", "{line}");
        } else if f[lambda] == "1" {
            assert_ne!(f[tune_s], "0", "{line}");
        }
    }
    // the training states a stopped job would go on from are gone once its rows are in
    for sub in ["cache", "trials"] {
        let names: Vec<String> = std::fs::read_dir(a.join(sub))
            .expect(sub)
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.ends_with(".resume")), "{sub}: {names:?}");
        let made = if sub == "cache" { "prior-" } else { "-tuned" };
        assert!(names.iter().any(|n| n.starts_with(made) || n.ends_with(made)), "{sub}: {names:?}");
    }
    // a rerun has nothing left to do
    let o = run_sweep(&file, 2, &a);
    assert!(o.contains("ran 0 trials"), "{o}");

    // killed after its first finished trial, then resumed
    let b = tmp.path().join("b");
    let mut child = Command::new(trainer())
        .arg("sweep")
        .arg(&file)
        .args(["--workers", "1", "--out"])
        .arg(&b)
        .spawn()
        .expect("start");
    let until = Instant::now() + Duration::from_secs(120);
    while rows(&b) < 1 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("kill");
    child.wait().expect("reap");
    assert!(rows(&b) < 6, "the sweep was killed before it finished");
    run_sweep(&file, 2, &b);
    let (table_b, md_b) = report(&b, &tmp.path().join("rb"));
    assert_eq!(table_b, table_a);
    assert_eq!(md_b, md_a);

    // the Slurm array, run here by looping over its task ids: one task per job (the PAINT
    // trials of one preference, λ = 0 and 1, are one job; each PID trial is its own)
    let emit = |engine: &str, dir: &Path| {
        Command::new(trainer())
            .arg("sweep")
            .arg(&file)
            .args(["--emit", engine, "--into"])
            .arg(dir)
            .output()
            .expect("emit")
    };
    let c = tmp.path().join("c, a space and #1");
    let o = ok(&emit("slurm", &c));
    assert!(o.contains("6 trial configs"), "{o}");
    let script = std::fs::read_to_string(c.join("sweep.sbatch")).expect("script");
    assert!(script.contains("#SBATCH --array=0-3") && script.contains("trial"), "{script}");
    assert!(script.contains(&format!("< '{}'/jobs/", c.display())), "the folder is quoted: {script}");
    let escaped = c.display().to_string().replace('#', "\\#");
    assert!(script.contains(&format!("#SBATCH --output=\"{escaped}/slurm-")), "sbatch's quoting: {script}");
    let quote = tmp.path().join("it's");
    let o = emit("slurm", &quote);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("a quote or a line break"));
    // the engines are a fixed list that the error (and --help) names
    let o = emit("pbs", &c);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("'pbs'") && e.contains("slurm"), "{e}");
    let job_sizes: Vec<usize> = (0..4)
        .map(|k| std::fs::read_to_string(c.join(format!("jobs/{k}.txt"))).expect("job list").lines().count())
        .collect();
    assert_eq!(job_sizes.iter().sum::<usize>(), 6, "{job_sizes:?}");
    assert_eq!(job_sizes.iter().filter(|&&n| n == 2).count(), 2, "two PAINT jobs of two trials: {job_sizes:?}");
    for task in 0..4 {
        ok(&Command::new("bash")
            .arg(c.join("sweep.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", task.to_string())
            .output()
            .expect("task"));
    }
    let (table_c, md_c) = report(&c, &tmp.path().join("rc"));
    assert_eq!(table_c, table_a);
    assert_eq!(md_c, md_a);
}

/// `fixtures/sweep-before-layout/results.jsonl` is what this sweep file left with the build
/// before the trainer's layout change (trials with six options beside a kind tag, mean CGM
/// named `mean_bg_mg_dl`): the trial ids computed now match it, so nothing is rerun, and
/// the report reads its rows.
#[test]
fn a_results_file_of_an_earlier_build_resumes() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("tiny.toml");
    std::fs::write(&file, SWEEP).expect("sweep file");
    let dir = tmp.path().join("old");
    std::fs::create_dir_all(&dir).expect("dir");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/sweep-before-layout/results.jsonl");
    std::fs::copy(&fixture, dir.join("results.jsonl")).expect("fixture");
    let o = run_sweep(&file, 1, &dir);
    assert!(o.contains("ran 0 trials") && o.contains("6 rows"), "{o}");
    assert_eq!(rows(&dir), 6, "no trial was appended again");
    let (table, md) = report(&dir, &tmp.path().join("report"));
    assert_eq!(table.len(), 1 + 6);
    assert!(table[0].contains("mean_cgm_mg_dl"), "{}", table[0]);
    assert!(md.contains("## Preference target120") && md.contains("## PID benchmark"), "{md}");
}

/// [`SWEEP`] with one preference at λ = 0 alone: one PAINT job (π_priori, no tuning) beside
/// the PID jobs, for the pool tests.
fn pool_sweep() -> String {
    SWEEP
        .replace("preferences = [\"tir2\", \"target120\"]", "preferences = [\"tir2\"]")
        .replace("lambdas = [0, 1]", "lambdas = [0]")
}

/// `trainer sweep` on two workers: every trial's row records when it started and ended (Unix
/// seconds, the start before the end), which vector kernels made its numbers, and the trial
/// has its log in `DIR/logs/<trial id>.log`. (Which job the pool starts when is
/// [`the_pool_starts_the_next_job_when_any_job_ends`]'s.)
#[test]
fn a_two_worker_pool_records_each_trials_times_and_log() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("pool.toml");
    std::fs::write(&file, pool_sweep()).expect("sweep file");
    let dir = tmp.path().join("s");
    let o = run_sweep(&file, 2, &dir);
    assert!(o.contains("ran 3 trials"), "{o}");
    let text = std::fs::read_to_string(dir.join("results.jsonl")).expect("results");
    let rows: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).expect("row")).collect();
    assert_eq!(rows.len(), 3, "{text}");
    for r in &rows {
        let (start, end) =
            (r["started_unix_s"].as_f64().expect("a start"), r["finished_unix_s"].as_f64().expect("an end"));
        assert!(start > 1.0e9 && start <= end, "times are Unix seconds, the start first: {r}");
        let id = r["trial"]["id"].as_str().expect("id");
        assert!(dir.join("logs").join(format!("{id}.log")).is_file(), "a log for trial {id}");
        // which vector kernels made the row's numbers
        assert_eq!(r["simd"], trainer::sweep::results::simd_level(), "{r}");
    }
}

/// One long job and two short ones on two workers: the second short job must start when the
/// first short one ends, not after the long one (a pool that waits on its oldest child
/// starts it after the long one). The pool runs a stand-in for `trainer trial --claim
/// FILE…` that takes 3 s for the PID trial with target 120 and 0.2 s for the others, and
/// records each job's start and end. The pool starts the PID jobs first, in the grid's
/// order, so the long job is the oldest of the first two: the one an oldest-child pool
/// waits on. Read from those recorded times, not from a wall-clock threshold.
#[test]
fn the_pool_starts_the_next_job_when_any_job_ends() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("pool.toml");
    let sweep = pool_sweep().replace("pid_targets = [120, 140]", "pid_targets = [120, 140, 160]");
    std::fs::write(&file, sweep).expect("sweep file");
    let times = tmp.path().join("times.txt");
    let job = tmp.path().join("job.sh");
    // $1 = trial, $2 = --claim, $3 = the job's first trial file (pretty JSON)
    std::fs::write(
        &job,
        format!(
            "#!/bin/sh\nstart=$(date +%s.%N)\ntarget=$(sed -n 's/.*\"pid_target\": \\([0-9.]*\\).*/\\1/p' \"$3\")\ncase \"$target\" in 120*) sleep 3 ;; *) sleep 0.2 ;; esac\necho \"${{target:-paint}} $start $(date +%s.%N)\" >> '{}'\n",
            times.display()
        ),
    )
    .expect("job script");
    #[cfg(unix)]
    std::fs::set_permissions(&job, std::os::unix::fs::PermissionsExt::from_mode(0o755)).expect("chmod");
    let dir = tmp.path().join("s");
    let trials = trainer::sweep::SweepFile::load(&file)
        .expect("sweep file")
        .expand_restricted(&dir, trainer::learn::Profile::Quick, None, None)
        .expect("trials");
    assert_eq!(trainer::sweep::run_local(&dir, &trials, 2, &job).expect("pool"), 4);
    let text = std::fs::read_to_string(&times).expect("times");
    let time = |target: &str| -> (f64, f64) {
        let line = text
            .lines()
            .find(|l| l.split(' ').next() == Some(target))
            .unwrap_or_else(|| panic!("no {target} job: {text}"));
        let v: Vec<f64> = line.split(' ').skip(1).map(|x| x.parse().expect("a time")).collect();
        (v[0], v[1])
    };
    let ((long_start, long_end), (_, first_end), (second_start, _)) = (time("120.0"), time("140.0"), time("160.0"));
    assert!(long_start > 1.0e9, "times are Unix seconds: {text}");
    assert!(
        first_end < long_end,
        "the long job must outlast the first short one for this test to mean anything: {text}"
    );
    assert!(
        second_start >= first_end && second_start < long_end,
        "the second short job started at {second_start}, the first ended at {first_end}, the long one at {long_end}"
    );
    for t in &trials {
        assert!(dir.join("logs").join(format!("{}.log", t.id)).is_file(), "a log for trial {}", t.id);
    }
}

/// Two sweep processes started together on one folder: each job runs in one of them (its
/// claim), so every trial has one row and the two ran the grid's trials between them.
#[test]
fn two_sweep_processes_on_one_folder_run_each_trial_once() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("shared.toml");
    // one π_priori (under the cache lock) for both processes' tuning jobs
    std::fs::write(&file, SWEEP.replace("prior_epochs = 2", "prior_epochs = 60")).expect("sweep file");
    let dir = tmp.path().join("s");
    let (a, b) = (spawn_sweep(&file, 1, &dir), spawn_sweep(&file, 1, &dir));
    let (a, b) = (a.wait_with_output().expect("a"), b.wait_with_output().expect("b"));
    let ran = |o: &std::process::Output| -> usize {
        let text = ok(o);
        let at = text.find("ran ").unwrap_or_else(|| panic!("no count: {text}"));
        text[at + 4..].split(' ').next().and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("{text}"))
    };
    let text = std::fs::read_to_string(dir.join("results.jsonl")).expect("results");
    let ids: Vec<String> = text
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).expect("row")["trial"]["id"].as_str().expect("id").to_owned()
        })
        .collect();
    let unique: std::collections::BTreeSet<&String> = ids.iter().collect();
    // the grid: 2 PID targets, and 2 preferences × 2 λ
    assert_eq!((ids.len(), unique.len()), (6, 6), "each trial once:\n{text}");
    assert_eq!(ran(&a) + ran(&b), 6, "the two processes ran the grid between them");
}

/// A finished tiny sweep in `tmp/s` with one PAINT λ = 1 row cut from its results, as a
/// job stopped in its evaluations leaves it, and that job's claim held by the caller (as
/// the process evaluating it would): the folder, the sweep file, the cut trial and the claim.
fn half_evaluated_job(tmp: &Path) -> (PathBuf, PathBuf, trainer::sweep::Trial, std::fs::File) {
    let file = tmp.join("tiny.toml");
    std::fs::write(&file, SWEEP).expect("sweep file");
    let dir = tmp.join("s");
    run_sweep(&file, 1, &dir);
    let text = std::fs::read_to_string(dir.join("results.jsonl")).expect("results");
    let lines: Vec<&str> = text.lines().collect();
    let rows: Vec<serde_json::Value> = lines.iter().map(|l| serde_json::from_str(l).expect("row")).collect();
    let cut =
        rows.iter().position(|r| r["trial"]["kind"] == "paint" && r["trial"]["lambda"] == 1.0).expect("a λ = 1 row");
    let kept: String = lines.iter().enumerate().filter(|&(i, _)| i != cut).map(|(_, l)| format!("{l}\n")).collect();
    std::fs::write(dir.join("results.jsonl"), kept).expect("results");
    let trial: trainer::sweep::Trial = serde_json::from_value(rows[cut]["trial"].clone()).expect("trial");
    let claim = std::fs::File::create(trainer::sweep::pool::claim_path(&dir, &trial)).expect("claim");
    claim.lock().expect("lock");
    (dir, file, trial, claim)
}

/// Reads `child`'s stderr up to the first line containing `until`; what it read and the
/// rest of the stream.
fn stderr_until(
    child: &mut std::process::Child,
    until: &str,
) -> (String, std::io::BufReader<std::process::ChildStderr>) {
    use std::io::BufRead as _;
    let mut stderr = std::io::BufReader::new(child.stderr.take().expect("stderr"));
    let mut said = String::new();
    for line in (&mut stderr).lines() {
        let line = line.expect("stderr line");
        said.push_str(&line);
        said.push('\n');
        if line.contains(until) {
            break;
        }
    }
    (said, stderr)
}

/// Waits for `child` after releasing `claim` (the job "ends" without its cut row): it must
/// succeed, and the folder must hold each of the six trials' rows once. Its stdout.
fn release_and_check(
    claim: std::fs::File,
    child: std::process::Child,
    said: &str,
    mut stderr: impl std::io::Read,
    dir: &Path,
) -> String {
    drop(claim);
    let mut rest = String::new();
    stderr.read_to_string(&mut rest).expect("stderr");
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{said}{rest}");
    let text = std::fs::read_to_string(dir.join("results.jsonl")).expect("results");
    let ids: std::collections::BTreeSet<&str> =
        text.lines().map(|l| &l[l.find("\"id\":\"").expect("id") + 6..][..16]).collect();
    assert_eq!((text.lines().count(), ids.len()), (6, 6), "{text}{said}{rest}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A sweep process that finds a job half-evaluated (one of its λ rows written, as a process
/// running it leaves it mid-way) while another process holds that job's claim leaves the
/// job to it, and once nothing of its own is left waits for the claim and runs what is
/// still missing: the missing row lands once, and nothing else runs again.
#[test]
fn a_sweep_meeting_a_claimed_job_waits_for_it_and_runs_only_its_missing_trials() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (dir, file, _, claim) = half_evaluated_job(tmp.path());
    let mut b = spawn_sweep(&file, 1, &dir);
    let (said, stderr) = stderr_until(&mut b, "waiting for the job of trial");
    assert!(said.contains("runs in another sweep process") && said.contains("waiting for the job"), "{said}");
    let stdout = release_and_check(claim, b, &said, stderr, &dir);
    assert!(stdout.contains("ran 1 trials"), "only the missing trial runs: {stdout}{said}");
}

/// A Slurm array task (the emitted `sweep.sbatch` run with its task id) whose job another
/// process holds, half-evaluated, waits for the claim and then runs only the trial still
/// without a row; run again once every row is in, it runs nothing.
#[test]
fn an_array_task_meeting_a_claimed_job_waits_for_it_and_runs_only_its_missing_trials() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (dir, file, trial, claim) = half_evaluated_job(tmp.path());
    ok(&emit(&file, "slurm", &dir));
    let list_of = |k: usize| std::fs::read_to_string(dir.join(format!("jobs/{k}.txt"))).expect("job list");
    let tasks = std::fs::read_dir(dir.join("jobs")).expect("jobs").count();
    let task = (0..tasks).find(|&k| list_of(k).contains(&trial.id)).expect("the cut trial's task");
    let run_task = || {
        let mut c = Command::new("bash");
        c.arg(dir.join("sweep.sbatch")).env("SLURM_ARRAY_TASK_ID", task.to_string());
        c
    };
    let mut t =
        run_task().stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().expect("task");
    let (said, stderr) = stderr_until(&mut t, "waiting for it");
    let list = list_of(task);
    let first = Path::new(list.lines().next().expect("a trial")).file_stem().expect("id").to_string_lossy();
    assert!(said.contains(&format!("another process on {} runs the job of trial {first}", dir.display())), "{said}");
    // a trial of this grid takes under a second: a task that did not wait would most likely
    // have written its row by now
    std::thread::sleep(Duration::from_secs(2));
    assert!(t.try_wait().expect("task status").is_none(), "the task waits while the claim is held: {said}");
    assert_eq!(rows(&dir), 5, "nothing runs while the claim is held elsewhere");
    let printed = release_and_check(claim, t, &said, stderr, &dir);
    assert_eq!(printed.lines().count(), 1, "only the missing trial runs: {printed}{said}");
    assert!(printed.contains(&trial.id), "{printed}");
    // every row in: the task runs nothing
    let again = run_task().output().expect("task");
    assert!(again.status.success(), "{again:?}");
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to run"), "{again:?}");
    assert_eq!((again.stdout.len(), rows(&dir)), (0, 6), "{again:?}");
}

/// The emitted `sweep.sbatch` submitted with real `sbatch` to a running Slurm (`.ci/run`
/// starts a one-node cluster with `.ci/slurm-up.sh`): `sweep-report` of the array's results
/// equals the local pool's (wall-time columns aside). SKIPPED where no Slurm answers, unless
/// `PAINT_SLURM_TESTS=require`.
#[test]
fn a_real_slurm_array_gives_the_local_pools_table() {
    let up = Command::new("sinfo").args(["-h", "-o", "%T"]).output();
    let idle = up.as_ref().is_ok_and(|o| {
        o.status.success()
            && String::from_utf8_lossy(&o.stdout).lines().any(|l| l.starts_with("idle") || l.starts_with("mix"))
    });
    if !idle {
        let msg = "the real-Slurm test needs a running Slurm with an idle node (Debian's slurm-wlm and munge; .ci/slurm-up.sh starts one)";
        if std::env::var("PAINT_SLURM_TESTS").as_deref() == Ok("require") {
            panic!("{msg}: sinfo said {up:?}");
        }
        eprintln!("SKIPPED: {msg}");
        return;
    }
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("tiny.toml");
    std::fs::write(&file, SWEEP).expect("sweep file");
    let local = tmp.path().join("local");
    run_sweep(&file, 2, &local);
    let (table_local, md_local) = report(&local, &tmp.path().join("r-local"));
    let slurm = tmp.path().join("slurm");
    ok(&emit(&file, "slurm", &slurm));
    let script = std::fs::read_to_string(slurm.join("sweep.sbatch")).expect("script");
    assert!(script.contains("#SBATCH --cpus-per-task=1"), "never more CPUs per task than a node has: {script}");
    let mut submit = Command::new("sbatch")
        .args(["--wait", "--parsable"])
        .arg(slurm.join("sweep.sbatch"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sbatch");
    let until = Instant::now() + Duration::from_secs(300);
    let status = loop {
        if let Some(s) = submit.try_wait().expect("sbatch status") {
            break s;
        }
        if Instant::now() > until {
            let _ = submit.kill();
            let _ = Command::new("scancel").args(["--name", "paint-tiny"]).status();
            panic!("the Slurm array did not finish in 300 s");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let out = submit.wait_with_output().expect("sbatch output");
    let logs: String = std::fs::read_dir(&slurm)
        .expect("slurm folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("slurm-")))
        .map(|p| std::fs::read_to_string(&p).unwrap_or_default())
        .collect();
    assert!(status.success(), "sbatch: {}\n{}\ntask logs:\n{logs}", String::from_utf8_lossy(&out.stderr), status);
    assert_eq!(rows(&slurm), 6, "every trial's row; task logs:\n{logs}");
    let (table_slurm, md_slurm) = report(&slurm, &tmp.path().join("r-slurm"));
    assert_eq!(table_slurm, table_local);
    assert_eq!(md_slurm, md_local);
}

/// `trainer campaign`: a chain of two sweeps. The first has committed rows and an empty run
/// folder (a fresh checkout): they are added to it and nothing reruns. The second runs,
/// and its rows come back to its committed folder byte for byte, with its report and the
/// campaign's report over both. `--plan` then finds every trial with a row, and `--sync`
/// has nothing new to copy.
#[test]
fn a_campaign_resumes_from_committed_rows_runs_what_is_left_and_copies_its_rows_back() {
    let tmp = tempfile::tempdir().expect("tmp");
    let file = tmp.path().join("pool.toml");
    std::fs::write(&file, pool_sweep()).expect("sweep file");
    // the committed rows of the first job, from an earlier run elsewhere
    let earlier = tmp.path().join("earlier");
    run_sweep(&file, 2, &earlier);
    let committed_a = tmp.path().join("results/a");
    std::fs::create_dir_all(&committed_a).expect("results/a");
    let rows_a = std::fs::read_to_string(earlier.join("results.jsonl")).expect("rows");
    std::fs::write(committed_a.join("results.jsonl"), &rows_a).expect("committed rows");
    let job = |out: &str, rows: &str, report: bool| {
        format!("[[chain.job]]\nsweep = \"pool.toml\"\nprofile = \"quick\"\nout = \"{out}\"\nrows = \"{rows}\"\ncache = \"runs/cache\"\nreport = {report}\n")
    };
    let campaign = format!(
        "about = \"test\"\n[[chain]]\nworkers = 2\n{}{}[[report]]\ninputs = [\"results/a\", \"results/b\"]\nout = \"results/both/report\"\n",
        job("runs/a", "results/a", false),
        job("runs/b", "results/b", true)
    );
    std::fs::write(tmp.path().join("c.toml"), campaign).expect("campaign");
    let campaign_cmd = |extra: &[&str]| {
        let mut c = Command::new(trainer());
        c.arg("campaign").arg("c.toml").args(extra).current_dir(tmp.path());
        ok(&c.output().expect("campaign"))
    };
    campaign_cmd(&[]);
    let read = |p: &str| std::fs::read_to_string(tmp.path().join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    assert_eq!(read("runs/a/results.jsonl"), rows_a, "the committed rows seeded the run folder, nothing reran");
    assert_eq!(read("results/a/results.jsonl"), rows_a, "the committed rows are as they were");
    let run_b = read("runs/b/results.jsonl");
    assert_eq!(run_b.lines().count(), 3);
    assert_eq!(read("results/b/results.jsonl"), run_b, "the new rows came back byte for byte");
    assert!(read("results/b/report/report.md").contains("## PID benchmark"));
    assert!(tmp.path().join("runs/b/cache").is_symlink(), "the jobs share one cache");
    let (table, _) = report(&tmp.path().join("results/a"), &tmp.path().join("ra"));
    let both = read("results/both/report/trials.csv");
    assert_eq!(both.lines().count(), 1 + 3, "one row per trial over both folders (the same trials): {both}");
    assert_eq!(table.len(), 1 + 3);
    let plan = campaign_cmd(&["--plan"]);
    assert_eq!(plan.matches("3 of 3 trials have rows").count(), 2, "{plan}");
    let sync = campaign_cmd(&["--sync"]);
    assert!(!sync.contains("new rows"), "{sync}");
    assert_eq!(read("results/b/results.jsonl"), run_b, "a second sync adds nothing");
}

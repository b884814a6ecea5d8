//! The three real processes (sim-server serve, controller serve, trainer record) on tiny
//! budgets: the recorded dataset equals `sim-server generate` byte for byte, and the
//! faults of the architecture — a controller killed and restarted, a recorder killed, a
//! whole run killed and started again on its stale shared memory — each behave as
//! documented.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use sim_server::generate::{generate, GenerateRequest};
use sim_server::{Catalog, SimConfig};

fn bin(name: &str) -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_trainer")).with_file_name(name)
}

/// A unique run name per test and process, so parallel tests never share services.
fn run_name(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

fn write_config(dir: &Path, body: &str) -> PathBuf {
    let path = dir.join("run.toml");
    std::fs::write(&path, body).expect("write config");
    path
}

fn spawn(name: &str, args: &[&str]) -> Child {
    Command::new(bin(name))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("start {name}: {e}"))
}

/// Forwards a child's stderr lines to a channel (and keeps them for messages).
fn watch_stderr(child: &mut Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().expect("stderr");
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn wait_line(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration, seen: &mut Vec<String>) {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100)) {
            let hit = line.contains(needle);
            seen.push(line);
            if hit {
                return;
            }
        }
    }
    panic!("no line containing '{needle}' within {timeout:?}; saw: {seen:#?}");
}

fn finish(child: Child, timeout: Duration) -> Output {
    let until = Instant::now() + timeout;
    let mut child = child;
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if Instant::now() > until {
            let _ = child.kill();
            panic!("process did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn last_json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap_or("null")).expect("summary json")
}

/// Rows the sidecar says a file holds (what a reader may trust after a crash).
fn sidecar_rows(dir: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(dir.join("dataset.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["patients"][0]["rows"].as_u64()
}

fn wait_rows(dir: &Path, at_least: u64, timeout: Duration) {
    let until = Instant::now() + timeout;
    while sidecar_rows(dir).unwrap_or(0) < at_least {
        assert!(Instant::now() < until, "recorder did not reach {at_least} rows in {timeout:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn recorded_dataset_equals_the_in_process_one_byte_for_byte() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("e2e");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adolescent#006,adult#003,child#004\"\nticks = 1200\nseed = 11\nflush_every_ticks = 100\n\n[sim.episode]\ndays = 1\n"),
    );
    let out = dir.path().join("ipc");
    let summary = collect(&config, &out);
    assert_eq!(summary["record"]["transitions_received"], 3600);
    assert_eq!(summary["record"]["transitions_published"], 3600);
    assert_eq!(summary["simulator"]["deadline_fallback_ticks"], 0);

    let catalog = Catalog::embedded();
    let mut sim = SimConfig::default();
    sim.episode.days = 1;
    let reference = dir.path().join("inproc");
    let request = GenerateRequest {
        patients: catalog.select("adolescent#006,adult#003,child#004").expect("p"),
        copies: 1,
        samples: 1200,
        seed: 11,
        out_dir: reference.clone(),
        overwrite: false,
        config: sim,
    };
    generate(&catalog, &request, &|_| {}).expect("generate");
    for f in ["adolescent_006.csv", "adult_003.csv", "child_004.csv"] {
        let (a, b) = (std::fs::read(out.join(f)).expect("ipc"), std::fs::read(reference.join(f)).expect("ref"));
        assert!(a == b, "{f}: the IPC dataset differs from the in-process one");
    }
    let sidecar = |d: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("dataset.json")).expect("sidecar")).expect("json");
        v.as_object_mut().expect("object").remove("generator");
        // generate commits its whole-written files with digests; a recorder's files grow
        // as it runs and carry none (sim_server::commit)
        for p in v["patients"].as_array_mut().expect("patients") {
            p.as_object_mut().expect("entry").remove("digest");
        }
        v
    };
    assert_eq!(sidecar(&out), sidecar(&reference));
}

/// `trainer collect --config CONFIG --out OUT`, which must succeed; its summary.
fn collect(config: &Path, out: &Path) -> serde_json::Value {
    let o = Command::new(bin("trainer"))
        .args(["collect", "--config", config.to_str().expect("utf8"), "--out", out.to_str().expect("utf8")])
        .output()
        .expect("collect");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    last_json(&o)
}

/// A recorder that reads only after the run has ended (here: stopped with SIGSTOP right
/// after it subscribed; in practice a short run, or a recorder many ticks behind) still
/// gets every batch: the simulator keeps its shared memory until its recorders have left.
#[test]
fn a_recorder_that_reads_after_the_run_ended_gets_all_of_it() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("late");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\ncopies = 3\nticks = 5\nidle_timeout_s = 10.0\n"),
    );
    let cfg = config.to_str().expect("utf8");
    let out = dir.path().join("late");
    let mut recorder = spawn("trainer", &["record", "--config", cfg, "--out", out.to_str().expect("utf8")]);
    let rx = watch_stderr(&mut recorder);
    let mut seen = Vec::new();
    wait_line(&rx, "recording run", Duration::from_secs(30), &mut seen);
    let signal = |sig: &str| {
        let ok = Command::new("kill").args([sig, &recorder.id().to_string()]).status().expect("kill");
        assert!(ok.success(), "kill {sig}");
    };
    signal("-STOP");
    let sim = spawn("sim-server", &["serve", "--config", cfg]);
    let controller = spawn("controller", &["serve", "--config", cfg]);
    // the controller leaves on the end-of-run batch: the run is over before the recorder reads
    assert!(finish(controller, Duration::from_secs(60)).status.success());
    signal("-CONT");
    let rec_out = finish(recorder, Duration::from_secs(60));
    let messages: Vec<String> = rx.try_iter().collect();
    assert!(rec_out.status.success(), "{}", messages.join("\n"));
    let summary = last_json(&rec_out);
    assert_eq!(summary["transitions_received"], 15, "{summary}");
    assert_eq!(summary["complete"], true, "{summary}");
    let rows = std::fs::read_to_string(out.join("adult_003-copy2.csv")).expect("last slot's file").lines().count();
    assert_eq!(rows, 6, "header and five rows");
    assert!(finish(sim, Duration::from_secs(60)).status.success());
}

#[test]
fn killed_controller_falls_back_to_basal_and_is_taken_back() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("ctl");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\nticks = 40000\ndose_deadline_ms = 5.0\nflush_every_ticks = 50\n"),
    );
    let cfg = config.to_str().expect("utf8");
    let out = dir.path().join("rec");
    let recorder = spawn("trainer", &["record", "--config", cfg, "--out", out.to_str().expect("utf8")]);
    let mut sim = spawn("sim-server", &["serve", "--config", cfg]);
    let sim_log = watch_stderr(&mut sim);
    let mut controller = spawn("controller", &["serve", "--config", cfg, "--policy", "pid"]);
    wait_rows(&out, 200, Duration::from_secs(30));
    controller.kill().expect("kill controller");
    let _ = controller.wait();
    let mut seen = Vec::new();
    wait_line(&sim_log, "no valid dose batch", Duration::from_secs(10), &mut seen);
    let outage_start = sidecar_rows(&out).unwrap_or(0);
    wait_rows(&out, outage_start + 100, Duration::from_secs(30));
    let restarted = spawn("controller", &["serve", "--config", cfg, "--policy", "pid"]);
    wait_line(&sim_log, "controller answering again", Duration::from_secs(10), &mut seen);
    let sim_out = finish(sim, Duration::from_secs(120));
    assert!(sim_out.status.success());
    let summary = last_json(&sim_out);
    let fallbacks = summary["deadline_fallback_ticks"].as_u64().expect("count");
    assert!((20..40000).contains(&fallbacks), "{summary}");
    assert!(finish(restarted, Duration::from_secs(30)).status.success());
    let rec = finish(recorder, Duration::from_secs(30));
    assert!(rec.status.success(), "{}", String::from_utf8_lossy(&rec.stderr));
    assert_eq!(last_json(&rec)["transitions_received"], 40000);
    // during the outage the action was the scheduled basal
    let basal = Catalog::embedded().patient("adult#003").expect("p").basal_u_per_min();
    let mut rdr = csv::Reader::from_path(out.join("adult_003.csv")).expect("csv");
    let col = rdr.headers().expect("h").iter().position(|h| h == "action_u_per_min").expect("col");
    let at_basal = rdr.records().filter(|r| r.as_ref().expect("row")[col].parse::<f64>().ok() == Some(basal)).count();
    assert!(at_basal as u64 >= fallbacks, "{at_basal} rows at basal, {fallbacks} fallback ticks");
}

#[test]
fn killed_recorder_stops_the_run_cleanly_and_keeps_its_data() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("rec");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003,child#004\"\nticks = 200000\nflush_every_ticks = 50\nrecorder_timeout_ms = 300.0\non_recorder_loss = \"stop\"\n"),
    );
    let cfg = config.to_str().expect("utf8");
    let out = dir.path().join("rec");
    let mut recorder = spawn("trainer", &["record", "--config", cfg, "--out", out.to_str().expect("utf8")]);
    let sim = spawn("sim-server", &["serve", "--config", cfg]);
    let controller = spawn("controller", &["serve", "--config", cfg]);
    wait_rows(&out, 300, Duration::from_secs(30));
    recorder.kill().expect("kill recorder");
    let _ = recorder.wait();
    let sim_out = finish(sim, Duration::from_secs(60));
    assert!(sim_out.status.success(), "{}", String::from_utf8_lossy(&sim_out.stderr));
    let summary = last_json(&sim_out);
    assert_eq!(summary["stopped_early"], true, "{summary}");
    assert!(summary["transition_batches_lost"].as_u64() >= Some(1));
    assert!(summary["ticks"].as_u64() < Some(200000));
    assert!(String::from_utf8_lossy(&sim_out.stderr).contains("reached no recorder"));
    assert!(finish(controller, Duration::from_secs(30)).status.success());
    // what was flushed is readable: the sidecar's rows parse, row by row
    let rows = sidecar_rows(&out).expect("sidecar");
    assert!(rows >= 300);
    let mut rdr = csv::Reader::from_path(out.join("adult_003.csv")).expect("csv");
    let parsed = rdr.records().take(rows as usize).filter(|r| r.as_ref().is_ok_and(|r| r.len() == 54)).count();
    assert_eq!(parsed as u64, rows);
}

#[test]
fn a_run_killed_mid_way_leaves_nothing_that_blocks_the_next() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("stale");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\nticks = 300000\nflush_every_ticks = 50\n"),
    );
    let cfg = config.to_str().expect("utf8");
    let out = dir.path().join("first");
    let mut procs = [
        spawn("trainer", &["record", "--config", cfg, "--out", out.to_str().expect("utf8")]),
        spawn("sim-server", &["serve", "--config", cfg]),
        spawn("controller", &["serve", "--config", cfg]),
    ];
    wait_rows(&out, 100, Duration::from_secs(30));
    for p in &mut procs {
        p.kill().expect("kill");
        let _ = p.wait();
    }
    // the same run name again, on the dead run's shared memory
    let small = write_config(dir.path(), &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\nticks = 300\n"));
    let again = dir.path().join("second");
    let o = Command::new(bin("trainer"))
        .args(["collect", "--config", small.to_str().expect("utf8"), "--out", again.to_str().expect("utf8")])
        .output()
        .expect("collect");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = last_json(&o);
    assert_eq!(summary["record"]["transitions_received"], 300);
    assert_eq!(summary["record"]["complete"], true);
}

#[test]
fn mismatched_controller_is_a_clear_error_and_the_simulator_doses_basal() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("mismatch");
    let sim_cfg = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003,child#004\"\nticks = 30\ndose_deadline_ms = 5.0\nrequire_recorder = false\n"),
    );
    let ctl_dir = dir.path().join("ctl");
    std::fs::create_dir(&ctl_dir).expect("mkdir");
    let ctl_cfg = write_config(&ctl_dir, &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\n"));
    let sim = spawn("sim-server", &["serve", "--config", sim_cfg.to_str().expect("utf8")]);
    let controller = spawn("controller", &["serve", "--config", ctl_cfg.to_str().expect("utf8")]);
    let ctl_out = finish(controller, Duration::from_secs(30));
    assert!(!ctl_out.status.success());
    let e = String::from_utf8_lossy(&ctl_out.stderr);
    assert!(e.contains("cohort has 2 patients") && e.contains("same --config"), "{e}");
    let sim_out = finish(sim, Duration::from_secs(30));
    assert!(sim_out.status.success());
    assert_eq!(last_json(&sim_out)["deadline_fallback_ticks"], 30);
}

#[test]
fn bad_configs_and_missing_peers_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let bad = write_config(dir.path(), "[run]\nticks = 0\n");
    for (exe, args) in [
        ("sim-server", vec!["serve"]),
        ("controller", vec!["serve"]),
        ("trainer", vec!["collect", "--out", "/tmp/never"]),
    ] {
        let mut a = args.clone();
        a.extend(["--config", bad.to_str().expect("utf8")]);
        let o = Command::new(bin(exe)).args(&a).output().expect("run");
        assert!(!o.status.success(), "{exe}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("run.ticks"),
            "{exe}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let lonely =
        write_config(dir.path(), &format!("[run]\nname = \"{}\"\nstartup_timeout_s = 0.5\n", run_name("lonely")));
    let o = Command::new(bin("sim-server"))
        .args(["serve", "--config", lonely.to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no controller subscribed"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A slider checkpoint for `patient` under `config`'s action range: π_priori a constant
/// dose, the conditioned actor a function of the state and λ, safe up to λ = 2.
fn slider_checkpoint(config: &Path, patient: &str, dir: &Path) -> controller::checkpoint::Checkpoint {
    use controller::checkpoint::*;
    use sim_server::controller::N_FEATURES;
    let (serve, catalog) = sim_server::run_config::ServeConfig::load_with_catalog(Some(config)).expect("config");
    let p = catalog.patient(patient).expect("patient");
    let max = serve.action_max_u_per_min(&catalog, &p).expect("range");
    let layer = |inputs: usize, outputs: usize, w: &dyn Fn(usize) -> f32, b: f32| Dense {
        inputs,
        outputs,
        weight: (0..inputs * outputs).map(w).collect(),
        bias: vec![b; outputs],
    };
    let prior = ActorNet { layers: vec![layer(N_FEATURES, 4, &|_| 0.01, 0.0), layer(4, 1, &|_| 0.0, -0.87)] };
    let actor = ActorNet {
        layers: vec![layer(N_FEATURES + 1, 4, &|k| 0.02 * ((k % 7) as f32 - 3.0), 0.1), layer(4, 1, &|_| 0.5, 0.0)],
    };
    let c = Checkpoint {
        meta: CheckpointMeta {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            state_layout: STATE_LAYOUT.into(),
            n_features: N_FEATURES,
            patient: patient.into(),
            kind: "tuned".into(),
            lambda: 1.0,
            normalization: StateNormalization { mean: vec![0.0; N_FEATURES], std: vec![100.0; N_FEATURES] },
            action: ActionRange { min_u_per_min: 0.0, max_u_per_min: max },
            actor_layers: vec![],
            critic_layers: vec![],
            created_by: "test".into(),
            training: serde_json::json!({}),
            files: Default::default(),
            slider: Some(SliderSpec {
                radius_per_lambda: 0.1,
                lambda_max: 5.0,
                low_guard_mg_dl: 100.0,
                guard: Default::default(),
                high_guard_mg_dl: None,
                safe_lambda_max: Some(2.0),
                prior_layers: prior.shapes(),
            }),
        },
        actor,
        prior: Some(prior),
    };
    c.save(dir).expect("save");
    c
}

/// The slider moves while the controller runs: `controller set-lambda` reaches the running
/// `controller serve` over iceoryx2, the new λ doses from the tick the log names, and a λ
/// beyond the checkpoint's safe range is refused and leaves the λ served as it was.
#[test]
fn the_controller_takes_a_new_lambda_while_it_runs() {
    let dir = tempfile::tempdir().expect("tmp");
    let name = run_name("lambda");
    let config = write_config(
        dir.path(),
        &format!("[run]\nname = \"{name}\"\npatients = \"adult#003\"\nticks = 40000\nflush_every_ticks = 50\n"),
    );
    let cfg = config.to_str().expect("utf8");
    let ckpt = dir.path().join("slider");
    let checkpoint = slider_checkpoint(&config, "adult#003", &ckpt);
    let policy = format!("checkpoint:{}", ckpt.display());
    let out = dir.path().join("rec");
    let recorder = spawn("trainer", &["record", "--config", cfg, "--out", out.to_str().expect("utf8")]);
    let sim = spawn("sim-server", &["serve", "--config", cfg]);
    let mut controller = spawn("controller", &["serve", "--config", cfg, "--policy", &policy, "--lambda", "1"]);
    let log = watch_stderr(&mut controller);
    wait_rows(&out, 200, Duration::from_secs(30));
    let set = |lambda: &str| {
        Command::new(bin("controller"))
            .args(["set-lambda", "--config", cfg, "--lambda", lambda])
            .output()
            .expect("start controller set-lambda")
    };
    // each command is answered once the controller has read it between two ticks
    let taken = set("2");
    assert!(taken.status.success(), "{}", String::from_utf8_lossy(&taken.stderr));
    assert!(
        String::from_utf8_lossy(&taken.stderr).contains("λ = 2 taken"),
        "{}",
        String::from_utf8_lossy(&taken.stderr)
    );
    let refused = set("9");
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && e.contains("refused") && e.contains("serves λ = 2"), "{e}");
    let mut seen = Vec::new();
    wait_line(&log, "λ = 2 from tick", Duration::from_secs(30), &mut seen);
    let tick: usize = seen
        .iter()
        .find_map(|l| l.split("λ = 2 from tick ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .expect("the tick λ = 2 took effect from");
    wait_line(&log, "refused", Duration::from_secs(30), &mut seen);
    assert!(seen.iter().any(|l| l.contains("safe range 0..=2") && l.contains("λ stays 2")), "{seen:#?}");
    let ctl = finish(controller, Duration::from_secs(120));
    assert!(ctl.status.success());
    let summary = last_json(&ctl);
    assert_eq!(
        (summary["lambda_changes"].as_u64(), summary["lambda_refused"].as_u64()),
        (Some(1), Some(1)),
        "{summary}"
    );
    assert_eq!(summary["lambda"], 2.0);
    assert!(finish(sim, Duration::from_secs(60)).status.success());
    assert!(finish(recorder, Duration::from_secs(60)).status.success());
    // every tick's dose is the checkpoint's at λ = 1 before the switch and at λ = 2 from it
    let at = |lambda: f64| checkpoint.at_lambda_unchecked(lambda);
    let (one, two) = (at(1.0), at(2.0));
    let mut rdr = csv::Reader::from_path(out.join("adult_003.csv")).expect("csv");
    let headers = rdr.headers().expect("h").clone();
    let names = sim_server::features::feature_names();
    let cols: Vec<usize> = names
        .iter()
        .map(|n| headers.iter().position(|h| h == format!("s_{n}")).unwrap_or_else(|| panic!("no column s_{n}")))
        .collect();
    let action = headers.iter().position(|h| h == "action_u_per_min").expect("action column");
    let (mut before, mut after, mut differ) = (0, 0, 0);
    for (row, record) in rdr.records().enumerate() {
        let record = record.expect("row");
        let state: [f64; sim_server::controller::N_FEATURES] =
            std::array::from_fn(|k| record[cols[k]].parse().expect("feature"));
        let dose: f64 = record[action].parse().expect("dose");
        let (d1, d2) = (one.act_u_per_min(&state), two.act_u_per_min(&state));
        differ += usize::from((d1 - d2).abs() > 1e-9);
        if row < tick {
            before += usize::from((dose - d1).abs() <= 1e-12);
        } else {
            after += usize::from((dose - d2).abs() <= 1e-12);
        }
    }
    assert!((200..40000).contains(&tick), "switched mid-run: tick {tick}");
    assert_eq!((before, after), (tick, 40000 - tick), "doses at λ = 1 before tick {tick}, at λ = 2 from it");
    assert!(differ > 1000, "λ = 1 and λ = 2 dose differently on most states ({differ} of 40000)");
}

//! The learning chain through the real commands on a tiny budget: `trainer pipeline`
//! (data → π_priori → labels → reward model → tuning → evaluation), the stage commands on
//! its outputs, the trained policy served by `controller serve` through `trainer collect`,
//! and the errors for bad inputs.

use std::path::{Path, PathBuf};
mod common;
use common::ok;
use std::process::{Command, Output};

fn bin(name: &str) -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_trainer")).with_file_name(name)
}

fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name)).args(args).output().unwrap_or_else(|e| panic!("start {name}: {e}"))
}

/// Runs `name` with a whitespace-separated argument line (temporary paths hold no spaces).
fn cmd(name: &str, line: &str) -> Output {
    run(name, &line.split_whitespace().collect::<Vec<_>>())
}

fn err(o: &Output) -> String {
    assert!(!o.status.success(), "expected a failure:\n{}", String::from_utf8_lossy(&o.stdout));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Epochs small enough for CI: one pass of 2,000 rows is 8 TD3+BC updates.
const TINY: &str = "profile = \"quick\"\nprior_epochs = 2\ntune_epochs = 2\n[td3bc]\nhidden = [32, 32]\n[reward_model]\nhidden = [32, 32, 32]\nmax_epochs = 3\npatience = 2\n";

#[test]
fn pipeline_stage_commands_and_serving_a_checkpoint() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path().display();
    std::fs::write(dir.path().join("train.toml"), TINY).expect("config");
    let stdout = ok(&cmd(
        "trainer",
        &format!("pipeline --sim-preset spec --preference tir2 --samples 2000 --labels 960 --lambda 0,2.5 --episodes 2 --days 1 --config {d}/train.toml --out {d}/run"),
    ));
    assert!(
        stdout.contains("| prior |") && stdout.contains("| tuned λ=2.5 |") && stdout.contains("| pid-144 |"),
        "{stdout}"
    );

    // every stage's folder, and one evaluation row per policy and episode
    let out = dir.path().join("run");
    for f in ["data/dataset.json", "prior/checkpoint.json", "prior/actor.bin", "prior/critic.bin", "labels.csv"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(out.join("reward-model/reward_model.json").is_file());
    let csv = std::fs::read_to_string(out.join("evaluation.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 4 * 2, "{csv}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("pipeline.json")).expect("json")).expect("parse");
    assert_eq!(summary["prior"]["updates"], 16);
    // the printed total covers the stages, run one after the other
    let t = &summary["stage_times"];
    let stages: f64 = ["data_s", "prior_s", "reward_model_s", "tuning_s", "evaluation_s"]
        .iter()
        .map(|k| t[k].as_f64().expect(k))
        .sum();
    let total = t["total_s"].as_f64().expect("total_s");
    assert!(total >= stages, "total {total} s against the stages' {stages} s");
    assert!(stdout.contains(&format!("{total:.1} s in all")), "{stdout}");

    // λ = 0 returns π_priori: the tuned actor is π_priori's, bit for bit
    let prior = std::fs::read(out.join("prior/actor.bin")).expect("prior");
    assert_eq!(std::fs::read(out.join("tuned-lambda-0/actor.bin")).expect("tuned"), prior);
    assert_ne!(std::fs::read(out.join("tuned-lambda-2.5/actor.bin")).expect("tuned"), prior);

    // the stage commands on the same data
    let common = format!("--data {d}/run/data --patient adult#003");
    let o = ok(&cmd(
        "trainer",
        &format!("train-reward {common} --labels {d}/run/labels.csv --config {d}/train.toml --out {d}/rm"),
    ));
    assert!(o.contains("best held-out MSE"), "{o}");
    let tune = format!("tune {common} --prior {d}/run/prior --reward-model {d}/rm");
    let run_tune = cmd("trainer", &format!("{tune} --lambda 1 --epochs 1 --config {d}/train.toml --out {d}/tuned"));
    let o = ok(&run_tune);
    assert!(o.contains("8 updates"), "{o}");
    assert!(!String::from_utf8_lossy(&run_tune.stderr).contains("another dataset"), "the models' own data");
    // a reward model and a π_priori of another dataset of the same patient are named, with the fix
    ok(&cmd("sim-server", &format!("generate --patients adult#003 --samples 600 --seed 7 --out {d}/other-seed")));
    // on the other seed's data: a run that succeeds, and its warnings
    let warnings = |line: String| {
        let o = cmd("trainer", &line);
        ok(&o);
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let other =
        format!("--data {d}/other-seed --patient adult#003 --prior {d}/run/prior --config {d}/train.toml --lambda 1");
    let e = warnings(format!("tune {other} --reward-model {d}/rm --epochs 1 --out {d}/x-seed"));
    assert!(e.contains("reward model was trained on another dataset") && e.contains("trainer train-reward"), "{e}");
    assert!(e.contains("run/data/adult_003.csv"), "the model names the data it was trained on: {e}");
    assert!(e.contains("policy was trained on another dataset") && e.contains("trainer train-prior"), "{e}");
    assert!(e.contains("state mean cgm_mg_dl"), "the first statistic that differs: {e}");
    // `pipeline --prior` warns the same way
    let e = warnings(format!("pipeline {other} --labels 300 --episodes 1 --days 1 --out {d}/x-pipe"));
    assert!(e.contains("policy was trained on another dataset") && e.contains("reusing π_priori"), "{e}");
    let o = ok(&cmd(
        "trainer",
        &format!(
            "evaluate {common} --policy pid --policy basal --policy checkpoint:{d}/tuned --episodes 1 --days 1 --out {d}/eval"
        ),
    ));
    assert!(o.contains("| basal |") && o.contains("| pid-144 |"), "{o}");
    // how strongly λ acts on π_priori's and the tuned policy's critics: a row each
    let o = ok(&cmd("trainer", &format!("critic-scale {common} {d}/run/prior {d}/tuned")));
    assert_eq!(o.lines().filter(|l| l.contains("/run/prior |") || l.contains("/tuned |")).count(), 2, "{o}");
    assert!(o.contains("mean \\|∂Q₁/∂a\\|"), "{o}");

    // the controller serves the checkpoint over IPC, every dose inside the limits
    let serve = format!(
        "[run]\nname = \"t{}-ckpt\"\npatients = \"adult#003\"\nticks = 480\nseed = 3\n\n[sim.episode]\ndays = 1\n",
        std::process::id()
    );
    std::fs::write(dir.path().join("serve.toml"), serve).expect("run config");
    let o =
        ok(&cmd("trainer", &format!("collect --config {d}/serve.toml --out {d}/served --policy checkpoint:{d}/tuned")));
    assert!(
        o.contains("480 transitions") && o.contains("deadline fallbacks 0") && o.contains("invalid doses 0"),
        "{o}"
    );
    let sidecar = std::fs::read_to_string(dir.path().join("served/dataset.json")).expect("sidecar");
    assert!(sidecar.contains("checkpoint"), "the sidecar names the served policy");

    // bad inputs: another patient's checkpoint, labels outside [−1, 1], λ < 0, a missing checkpoint
    ok(&cmd("sim-server", &format!("generate --patients child#004 --samples 600 --out {d}/other")));
    let e = err(&cmd("trainer", &format!("critic-scale --data {d}/other --patient child#004 {d}/run/prior")));
    assert!(e.contains("trained for patient adult#003"), "{e}");
    let e = err(&cmd(
        "trainer",
        &format!("tune --data {d}/other --patient child#004 --prior {d}/run/prior --reward-model {d}/rm --lambda 1 --out {d}/x"),
    ));
    assert!(e.contains("trained for patient adult#003"), "{e}");
    std::fs::write(dir.path().join("bad.csv"), "patient,episode,step,reward\nadult#003,0,0,1.5\n").expect("labels");
    let e = err(&cmd("trainer", &format!("train-reward {common} --labels {d}/bad.csv --out {d}/rm2")));
    assert!(e.contains("bad.csv, line 2") && e.contains("outside [-1, 1]"), "{e}");
    let e = err(&cmd("trainer", &format!("{tune} --lambda=-1 --out {d}/x")));
    assert!(e.contains("λ must be a number >= 0"), "{e}");
    let e = err(&cmd("controller", &format!("serve --policy checkpoint:{d}/nonexistent --config {d}/serve.toml")));
    assert!(e.contains("not a checkpoint folder"), "{e}");
}

/// The pipeline on the slider (a `[slider]` config, the default tuning): one actor for
/// every λ, its λ-curve and safe range found in closed loop and written into each tuned
/// checkpoint, λ = 0 serving π_priori's doses exactly, and nothing beyond the range served.
#[test]
fn the_slider_pipeline_finds_its_safe_range_and_lambda_zero_is_the_prior() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path().display();
    std::fs::write(dir.path().join("train.toml"), format!("{TINY}[slider]\n")).expect("config");
    let stdout = ok(&cmd(
        "trainer",
        &format!("pipeline --samples 2000 --labels 960 --preference target120 --lambda 0,2.5 --curve-points 3 --episodes 1 --days 1 --config {d}/train.toml --out {d}/run"),
    ));
    assert!(stdout.contains("# λ-curve: adult#003") && stdout.contains("| PID at 120 mg/dL |"), "{stdout}");
    assert!(stdout.contains("| λ = 0 (π_priori) |") && stdout.contains("| λ = 5.00 |"), "{stdout}");
    let out = dir.path().join("run");
    for f in ["lambda-curve/curve.csv", "lambda-curve/curve.md", "lambda-curve/curve-mean-cgm.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let load = |name: &str| controller::checkpoint::Checkpoint::load(&out.join(name)).expect(name);
    let (prior, zero, tuned) = (load("prior"), load("tuned-lambda-0"), load("tuned-lambda-2.5"));
    let safe = tuned.meta.slider.as_ref().and_then(|s| s.safe_lambda_max).expect("the safe range is stored");
    assert_eq!(zero.meta.slider.as_ref().and_then(|s| s.safe_lambda_max), Some(safe), "in every member");
    assert_eq!(tuned.actor, zero.actor, "one actor for every λ");
    // λ = 0 is π_priori's dose on every state of the data
    let data = trainer::data::load_data(&out.join("data"), "adult#003").expect("data");
    for s in data.transitions.state.iter().step_by(7) {
        let s = s.map(f64::from);
        assert_eq!(zero.act_u_per_min(&s), prior.act_u_per_min(&s));
    }
    // the controller refuses to start beyond the safe range
    let beyond = format!("{}", safe + 1.0);
    let serve = format!("[run]\nname = \"t{}-slider\"\npatients = \"adult#003\"\n", std::process::id());
    std::fs::write(dir.path().join("serve.toml"), serve).expect("run config");
    let e = err(&cmd(
        "controller",
        &format!("serve --config {d}/serve.toml --policy checkpoint:{d}/run/tuned-lambda-2.5 --lambda {beyond}"),
    ));
    assert!(e.contains("safe range"), "{e}");
}

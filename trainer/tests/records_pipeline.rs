//! The worked example of `examples/own-records/` end to end on a tiny budget: a simulated
//! patient's Nightscout export and sketched labels → `trainer pipeline --nightscout …` →
//! dataset, π_priori and tuned policies learnt from the earlier stretch only, judged
//! offline on the later one, checked against the simulator; then the sketch page's
//! suggestion lane from the trained checkpoint, and the errors for bad requests.

use std::path::Path;
use std::process::{Command, Output};
mod common;
use common::ok;

fn example(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/own-records").join(file).display().to_string()
}

fn trainer(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer")).args(args).output().expect("start trainer")
}

fn words(line: &str) -> Vec<String> {
    line.split_whitespace().map(str::to_owned).collect()
}

/// Epochs small enough for CI.
const TINY: &str = "profile = \"quick\"\nprior_epochs = 1\ntune_epochs = 1\n[td3bc]\nhidden = [16, 16]\n[reward_model]\nhidden = [16, 16, 16]\nmax_epochs = 2\npatience = 2\n";

fn records_args(out: &Path, config: &Path) -> String {
    format!(
        "pipeline --nightscout {} --treatments {} --nightscout-profile {} --weight-kg 81.631 --patient adult#003 --labels {} --config {} --lambda 1,25 --judge-gamma 0.5 --judge-epochs 1 --out {}",
        example("entries.json"),
        example("treatments.json"),
        example("profile.json"),
        example("labels.csv"),
        config.display(),
        out.display()
    )
}

#[test]
fn the_worked_example_learns_from_the_earlier_records_and_is_judged_on_the_later() {
    let dir = tempfile::tempdir().expect("tmp");
    let config = dir.path().join("train.toml");
    std::fs::write(&config, TINY).expect("config");
    let out = dir.path().join("run");
    let stdout = ok(&trainer(&words(&format!(
        "{} --check-in-simulator --twin --twin-members 2 --twin-iterations 3 --episodes 1 --days 1",
        records_args(&out, &config)
    ))));
    for row in ["| data (recorded doses) |", "| basal |", "/prior |", "/tuned-lambda-1 |", "/tuned-lambda-25 |"] {
        assert!(stdout.contains(row), "{row} missing:\n{stdout}");
    }
    assert!(stdout.contains("Spearman rank correlation"), "{stdout}");
    // the twin: identified from the records without adult#003 in the population, every
    // learnt policy on each member, a verdict each
    assert!(stdout.contains("## Judged on the twin"), "{stdout}");
    for row in ["| basal |", "/prior |", "/tuned-lambda-1 |", "/tuned-lambda-25 |"] {
        let line = stdout.lines().rfind(|l| l.contains(row)).expect("a twin row");
        assert!(line.contains("not to be dosed") || line.contains("safe on every twin"), "{line}");
    }
    let twin = sim_server::twin::TwinFile::load(&out.join("twin")).expect("the twin");
    assert!(twin.members.iter().all(|m| m.base != "adult#003"), "a twin is never its own truth");
    // and it eats as the person did: the 40 recorded days (four whole 10-day stretches,
    // the profile's clock), about three meals a day
    let meals = twin.meals.as_ref().expect("the recorded days");
    assert_eq!((meals.days, meals.clock.as_str()), (40, "UTC"), "{meals:?}");
    assert!((2.0..5.0).contains(&meals.meals_per_day) && (100.0..300.0).contains(&meals.carbs_per_day_g), "{meals:?}");
    assert!(stdout.contains("each simulated day one of the 40 recorded days"), "{stdout}");
    // and a patient for `trainer evaluate`, the records' checkpoints matching it
    let evaluated = ok(&trainer(&words(&format!(
        "evaluate --data {} --patient twin:{}@1 --policy basal --policy checkpoint:{} --episodes 1 --days 1 --out {}",
        out.join("data").display(),
        out.join("twin").display(),
        out.join("prior").display(),
        dir.path().join("on-twin").display()
    ))));
    assert!(evaluated.contains("| basal | 1 |") && evaluated.contains("/prior | 1 |"), "{evaluated}");

    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("pipeline.json")).expect("json")).expect("parse");
    // 40 days in four 10-day stretches between day-long gaps: the last one is judged, the
    // first three learnt from
    assert_eq!(s["learnt"]["rows"], 14_400, "{}", s["learnt"]);
    assert_eq!(s["judged"]["rows"], 4_800);
    assert_eq!(s["judged"]["episodes"], 1);
    assert_eq!(s["judged"]["from_utc"], "2026-02-07T00:00:00Z");
    // the labels cover both stretches; those in the judged one are not learnt from
    let used = s["labels_used"].as_u64().expect("used");
    let later = s["labels_in_judged_stretch"].as_u64().expect("later");
    assert!(used > 0 && later > 0, "{used} {later}");
    let labels = std::fs::read_to_string(example("labels.csv")).expect("labels").lines().count() as u64 - 1;
    assert_eq!(used + later, labels, "every label falls on a row of the built dataset");
    // the profile's updates at 100,000 transitions, not its epochs: 1 epoch there is 7 here
    assert_eq!(s["prior_epochs"], 7);
    assert_eq!(s["tune_epochs"], 7);
    assert_eq!(s["prior"]["updates"], 7 * 14_400_u64.div_ceil(256));

    let max_u_per_min = 12.827811149996556 / 60.0;
    for reward in ["magni", "sketched"] {
        let j = s[reward].as_array().expect("judgements");
        assert_eq!(j.len(), 5, "{reward}");
        for p in j {
            assert!(p["fqe_return_10d"].as_f64().expect("estimate").is_finite(), "{p}");
            assert!(p["max_dose_u_per_min"].as_f64().expect("max") <= max_u_per_min * (1.0 + 1e-9), "{p}");
        }
        // the recorded doses' plain average is there, and only for them
        assert!(j[0]["monte_carlo_return_10d"].is_f64() && j[1]["monte_carlo_return_10d"].is_null());
        // the tuned policies' departure from π_priori, in scheduled basals
        assert!(j[3]["departure_from_prior_basals"].is_array() && j[0]["departure_from_prior_basals"].is_null());
    }
    let check = &s["simulator_check"];
    assert_eq!(check["policies"].as_array().expect("checked").len(), 5);
    assert_eq!(check["evaluation"].as_array().expect("evaluation").len(), 5);
    let rho = check["rank_correlation"].as_f64().expect("rho");
    assert!((-1.0..=1.0).contains(&rho), "{rho}");
    assert!(out.join("simulator-check/evaluation.csv").is_file());
    assert!(std::fs::read_to_string(out.join("judgement.md")).expect("md").contains("## Sketched reward"));

    // the sketch page's suggestion lane: the checkpoint's basal at every row of the dataset
    let mut series = trainer::sketch::Series::from_dataset(&out.join("data"), None).expect("series");
    series.suggest(&out.join("data"), &out.join("tuned-lambda-25")).expect("suggest");
    let (_, rates) = series.suggested.as_ref().expect("lane");
    assert_eq!(rates.len(), 19_200);
    assert!(rates.iter().all(|r| r.is_some_and(|v| (0.0..=12.83).contains(&v))));
    let json: serde_json::Value = serde_json::from_str(&series.to_json()).expect("page json");
    assert!(json["suggested_from"].as_str().expect("from").ends_with("tuned-lambda-25"));
    // a folder that holds no checkpoint is named
    let e = series.suggest(&out.join("data"), &out.join("reward-model")).expect_err("no checkpoint");
    assert!(format!("{e:#}").contains("loading the checkpoint"), "{e:#}");

    // a second run into the same folder does not replace the dataset
    let o = trainer(&words(&records_args(&out, &config)));
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("already holds a dataset"), "{e}");
}

#[test]
fn records_requests_that_cannot_work_are_refused_with_the_fix() {
    let dir = tempfile::tempdir().expect("tmp");
    let config = dir.path().join("train.toml");
    std::fs::write(&config, TINY).expect("config");
    let refuse = |line: String, needle: &str| {
        let o = trainer(&words(&line));
        assert!(!o.status.success(), "{line}");
        let e = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(e.contains(needle), "{needle} not in:\n{e}");
    };
    let out = dir.path().join("a");
    // simulated labels on records
    refuse(records_args(&out, &config).replace(&example("labels.csv"), "500"), "names the sketched labels file");
    // the simulator check for a person
    refuse(
        records_args(&out, &config).replace("--patient adult#003", "--patient me") + " --check-in-simulator",
        "is no simulated patient",
    );
    // the profile missing
    refuse(
        records_args(&out, &config).replace(&format!("--nightscout-profile {}", example("profile.json")), ""),
        "--nightscout-profile",
    );
    // labels of another patient: the default name "me" is not the labels' adult#003
    refuse(records_args(&out, &config).replace("--patient adult#003", ""), "labels for patient adult#003");
    // a discount outside (0, 1)
    refuse(records_args(&dir.path().join("b"), &config).replace("--judge-gamma 0.5", "--judge-gamma 1"), "discount");
}

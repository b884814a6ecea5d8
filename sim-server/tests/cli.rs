//! The `sim-server` commands as a user runs them: outputs, exit codes and error messages.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sim-server")).args(args).output().expect("run sim-server")
}

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn replay_writes_the_reference_columns() {
    let input = golden("adult_003_dayA.csv");
    let o = sim(&["replay", "--patient", "adult#003", "--inputs", input.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).expect("utf8");
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    assert!(
        header.starts_with("minute,x0_Qsto1_mg,x1_Qsto2_mg") && header.ends_with("x12_Gs_mgkg,Gsub_mg_dL"),
        "{header}"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 1440);
    let last: Vec<f64> = rows[1439].split(',').map(|v| v.parse().expect("number")).collect();
    // reference Gsub at minute 1439
    let reference = std::fs::read_to_string(&input).expect("ref");
    let ref_last = reference.lines().last().expect("row").split(',').nth(20).expect("Gsub");
    assert!((last[14] - ref_last.parse::<f64>().expect("f")).abs() < 1e-6);
}

#[test]
fn replay_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = golden("adult_003_dayA.csv");
    let o = sim(&["replay", "--patient", "adult#042", "--inputs", input.to_str().expect("utf8")]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown patient 'adult#042'"), "{}", stderr(&o));

    let cases = [
        ("truncated.csv", "minute,CHO_input_g,insulin_U_per_min\n0,0,0.02\n1,0,0.02\n2,0\n", "line 4"),
        ("nan.csv", "minute,CHO_input_g,insulin_U_per_min\n0,0,NaN\n", "finite"),
        ("negative.csv", "minute,CHO_input_g,insulin_U_per_min\n0,-5,0.02\n", ">= 0"),
        ("text.csv", "minute,CHO_input_g,insulin_U_per_min\n0,lots,0.02\n", "not a number"),
    ];
    for (name, text, expect) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("write");
        let o = sim(&["replay", "--patient", "adult#003", "--inputs", path.to_str().expect("utf8")]);
        assert!(!o.status.success(), "{name}");
        let e = stderr(&o);
        assert!(e.contains(expect) && e.contains(name), "{name}: {e}");
    }
    let o = sim(&["replay", "--patient", "adult#003", "--inputs", "/nonexistent/in.csv"]);
    assert!(!o.status.success() && stderr(&o).contains("/nonexistent/in.csv"));

    // a parameter folder that lacks a table
    let params = dir.path().join("params");
    std::fs::create_dir(&params).expect("mkdir");
    for f in ["vpatient_params.csv", "Quest.csv", "sensor_params.csv"] {
        std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("data/params").join(f), params.join(f)).expect("copy");
    }
    let o = sim(&[
        "replay",
        "--patient",
        "adult#003",
        "--inputs",
        input.to_str().expect("utf8"),
        "--params-dir",
        params.to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("pump_params.csv"), "{}", stderr(&o));
}

#[test]
fn generate_metrics_and_bench() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("ds");
    let o = sim(&[
        "generate",
        "--patients",
        "adult#003,child#004",
        "--samples",
        "500",
        "--seed",
        "3",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).expect("sidecar")).expect("json");
    assert_eq!(sidecar["seed"], 3);
    assert_eq!(sidecar["patients"][0]["patient"], "adult#003");
    assert_eq!(sidecar["patients"][1]["rows"], 500);
    assert_eq!(sidecar["columns"].as_array().map(Vec::len), Some(54));
    assert_eq!(sidecar["config"]["episode"]["days"], 10);

    let o = sim(&["metrics", "--input", out.join("adult_003.csv").to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(m["column"], "cgm_mg_dl");
    assert_eq!(m["n"], 500);
    assert!(m["tir_70_180_pct"].as_f64().is_some_and(|v| (0.0..=100.0).contains(&v)));
    let o = sim(&["metrics", "--input", out.join("adult_003.csv").to_str().expect("utf8"), "--column", "glucose"]);
    assert!(!o.status.success() && stderr(&o).contains("no glucose column 'glucose'"), "{}", stderr(&o));

    let o = sim(&["generate", "--patients", "adult#003", "--samples", "10", "--out", out.to_str().expect("utf8")]);
    assert!(!o.status.success() && stderr(&o).contains("--force"));
    let o = sim(&[
        "generate",
        "--patients",
        "teen#001",
        "--samples",
        "10",
        "--out",
        dir.path().join("x").to_str().expect("utf8"),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("unknown patient 'teen#001'"));
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[episode]\ndays = 0\n").expect("write");
    let o = sim(&[
        "generate",
        "--samples",
        "10",
        "--config",
        bad.to_str().expect("utf8"),
        "--out",
        dir.path().join("y").to_str().expect("utf8"),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("episode.days"), "{}", stderr(&o));

    let o = sim(&["bench", "--patients", "adult#003,child#004", "--days", "1", "--threads", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).expect("utf8");
    let last: serde_json::Value = serde_json::from_str(text.lines().last().expect("line")).expect("json");
    assert_eq!(last["threads"], 1);
    assert_eq!(last["integrator"], "exact");
    assert_eq!(last["patient_minutes"], 2 * 1440);
    assert!(last["patient_minutes_per_s"].as_f64().is_some_and(|v| v > 0.0));
}

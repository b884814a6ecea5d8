//! Loading what `sim-server generate` writes, and the errors for bad datasets.

use sim_server::generate::{generate, GenerateRequest};
use sim_server::{Catalog, SimConfig};
use trainer::data::load_patient;
use trainer::learn::nstep::n_step;

/// `sim-server generate` of `patients` (one-day episodes, seed 5), with its digests.
fn generated(dir: &std::path::Path, patients: &str, samples: u64) {
    let catalog = Catalog::embedded();
    let mut config = SimConfig::default();
    config.episode.days = 1;
    let request = GenerateRequest {
        patients: catalog.select(patients).expect("p"),
        copies: 1,
        samples,
        seed: 5,
        out_dir: dir.to_path_buf(),
        overwrite: false,
        config,
    };
    generate(&catalog, &request, &|_| {}).expect("generate");
}

fn small_dataset(dir: &std::path::Path) {
    generated(dir, "adult#003,child#004", 1000);
    forget_digests(dir);
}

/// Drops the sidecar's file digests (as a recorder's dataset has none), so the tests can
/// edit the CSVs and reach the row checks.
fn forget_digests(dir: &std::path::Path) {
    let path = dir.join("dataset.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    for p in json["patients"].as_array_mut().expect("patients") {
        assert!(p.as_object_mut().expect("entry").remove("digest").is_some(), "generate records a digest");
    }
    std::fs::write(&path, serde_json::to_string_pretty(&json).expect("json")).expect("write");
}

#[test]
fn a_generated_file_edited_after_its_sidecar_is_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    generated(dir.path(), "adult#003", 50);
    let before = load_patient(dir.path(), "adult#003").expect("load");
    let file = dir.path().join("adult_003.csv");
    let text = std::fs::read_to_string(&file).expect("csv");
    std::fs::write(&file, text.replacen(",0,0,", ",0,0 ,", 1)).expect("write");
    let e = format!("{:#}", load_patient(dir.path(), "adult#003").expect_err("edited"));
    assert!(e.contains("adult_003.csv") && e.contains("the folder is damaged"), "{e}");
    // a save stopped between its sidecar and its renames: the staged file is read
    std::fs::write(dir.path().join("adult_003.csv.next"), &text).expect("write");
    assert_eq!(format!("{:?}", load_patient(dir.path(), "adult#003").expect("staged")), format!("{before:?}"));
}

#[test]
fn loads_a_generated_dataset_and_cuts_n_step_targets_at_episode_ends() {
    let dir = tempfile::tempdir().expect("tmp");
    small_dataset(dir.path());
    let t = load_patient(dir.path(), "adult_003").expect("load");
    assert_eq!(t.len(), 1000);
    assert_eq!(t.patient, "adult#003");
    // one-day episodes: 480 steps, the last row of each is truncated
    assert!(t.truncated[479] && t.truncated[959] && t.truncated[999]);
    assert_eq!((t.episode[480], t.step[480]), (1, 0));
    // the state after a step is the state before the next one, within an episode
    assert_eq!(t.next_state[10], t.state[11]);
    let worst = t.reward.iter().copied().fold(0.0f32, f32::min);
    let v = n_step(&t.reward, &t.terminated, &t.truncated, 10, 0.999, worst);
    assert_eq!(v[0].steps, 10);
    assert_eq!(v[475].steps, 5);
    assert_eq!(v[475].bootstrap_row, 479);
    assert!(v.iter().all(|s| s.bootstrap_row < t.len()));
}

#[test]
fn bad_datasets_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    small_dataset(dir.path());
    let e = load_patient(dir.path(), "adult#007").expect_err("absent").to_string();
    assert!(e.contains("no data for patient 'adult#007'") && e.contains("adult#003"), "{e}");

    // a NaN in a row: the error names the file and the line
    let file = dir.path().join("child_004.csv");
    let text = std::fs::read_to_string(&file).expect("csv");
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut fields: Vec<String> = lines[5].split(',').map(str::to_owned).collect();
    fields[3] = "NaN".into();
    lines[5] = fields.join(",");
    std::fs::write(&file, lines.join("\n") + "\n").expect("write");
    let e = format!("{:#}", load_patient(dir.path(), "child#004").expect_err("nan"));
    assert!(e.contains("child_004.csv") && e.contains("line 6") && e.contains("s_cgm_mg_dl"), "{e}");

    // a CGM of −5 mg/dL, a bolus of 500 U, a weight of −5 kg or 10⁶ U on board in a state
    // feature: physically impossible, refused with line and column
    let file = dir.path().join("adult_003.csv");
    let original = std::fs::read_to_string(&file).expect("csv");
    for (column, value) in [
        ("cgm_mg_dl", "-5"),
        ("bolus_u", "500"),
        ("carbs_g", "-1"),
        ("s_body_weight_kg", "-5"),
        ("next_iob_u", "1e6"),
        ("s_insulin_mean_0_30min_u_per_min", "-0.1"),
    ] {
        let mut lines: Vec<String> = original.lines().map(str::to_owned).collect();
        let at = lines[0].split(',').position(|c| c == column).expect(column);
        let mut fields: Vec<String> = lines[9].split(',').map(str::to_owned).collect();
        fields[at] = value.into();
        lines[9] = fields.join(",");
        std::fs::write(&file, lines.join("\n") + "\n").expect("write");
        let e = format!("{:#}", load_patient(dir.path(), "adult#003").expect_err(column));
        assert!(e.contains("line 10") && e.contains(column) && e.contains("physical range"), "{e}");
    }
    std::fs::write(&file, &original).expect("write");

    let empty = tempfile::tempdir().expect("tmp");
    let e = load_patient(empty.path(), "adult#003").expect_err("no sidecar").to_string();
    assert!(e.contains("dataset.json") && e.contains("not a dataset folder"), "{e}");
}

/// Rewrites a CSV file with its columns in the order `order` gives (a permutation).
fn permute_columns(file: &std::path::Path, order: &dyn Fn(usize) -> Vec<usize>) {
    let text = std::fs::read_to_string(file).expect("csv");
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            order(f.len()).iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
        })
        .collect();
    std::fs::write(file, lines.join("\n") + "\n").expect("write");
}

#[test]
fn columns_are_read_by_name_in_any_order() {
    let dir = tempfile::tempdir().expect("tmp");
    small_dataset(dir.path());
    let before = load_patient(dir.path(), "child#004").expect("load");
    // reverse the file's columns and rotate the sidecar's list: both are read by name
    permute_columns(&dir.path().join("child_004.csv"), &|n| (0..n).rev().collect());
    let sidecar = dir.path().join("dataset.json");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sidecar).expect("read")).expect("json");
    json["columns"].as_array_mut().expect("columns").rotate_left(7);
    std::fs::write(&sidecar, serde_json::to_string_pretty(&json).expect("json")).expect("write");
    let after = load_patient(dir.path(), "child#004").expect("load reordered");
    assert_eq!(format!("{after:?}"), format!("{before:?}"), "the same transitions whatever the column order");

    // a missing, repeated or unknown column is refused with its name
    let file = dir.path().join("adult_003.csv");
    let original = std::fs::read_to_string(&file).expect("csv");
    let header: Vec<String> = original.lines().next().expect("header").split(',').map(str::to_owned).collect();
    let reward = header.iter().position(|h| h == "reward").expect("reward column");
    for (edit, expected) in [
        (
            header.iter().map(|h| if h == "reward" { "bolus_u".to_owned() } else { h.clone() }).collect::<Vec<_>>(),
            "column 'bolus_u' appears twice",
        ),
        (
            header.iter().map(|h| if h == "reward" { "rewards".to_owned() } else { h.clone() }).collect(),
            "column 'rewards' is not one",
        ),
    ] {
        let text = original.replacen(&header.join(","), &edit.join(","), 1);
        std::fs::write(&file, text).expect("write");
        let e = format!("{:#}", load_patient(dir.path(), "adult#003").expect_err("bad header"));
        assert!(e.contains("adult_003.csv, line 1") && e.contains(expected), "{e}");
    }
    std::fs::write(&file, &original).expect("restore");
    permute_columns(&file, &|n| (0..n).filter(|&i| i != reward).collect());
    let e = format!("{:#}", load_patient(dir.path(), "adult#003").expect_err("no reward"));
    assert!(e.contains("column 'reward' is missing"), "{e}");
    // the sidecar's list too
    let mut broken = json.clone();
    broken["columns"].as_array_mut().expect("columns").retain(|c| c["name"] != "terminated");
    std::fs::write(&sidecar, serde_json::to_string(&broken).expect("json")).expect("write");
    let e = format!("{:#}", load_patient(dir.path(), "child#004").expect_err("sidecar"));
    assert!(e.contains("dataset.json") && e.contains("column 'terminated' is missing"), "{e}");
}

#[test]
fn rows_must_be_the_episodes_and_steps_the_sidecar_describes() {
    let dir = tempfile::tempdir().expect("tmp");
    small_dataset(dir.path());
    let file = dir.path().join("adult_003.csv");
    let original = std::fs::read_to_string(&file).expect("csv");
    let lines: Vec<&str> = original.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect("column");
    let check = |edit: &dyn Fn(&mut Vec<String>), expected: &[&str]| {
        let mut rows: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        edit(&mut rows);
        std::fs::write(&file, rows.join("\n") + "\n").expect("write");
        let e = format!("{:#}", load_patient(dir.path(), "adult#003").expect_err("refused"));
        for x in expected {
            assert!(e.contains(x), "expected {x:?} in: {e}");
        }
    };
    let set = |rows: &mut Vec<String>, line: usize, column: usize, value: &str| {
        let mut f: Vec<String> = rows[line - 1].split(',').map(str::to_owned).collect();
        f[column] = value.to_owned();
        rows[line - 1] = f.join(",");
    };
    // two rows swapped, a row repeated, a row dropped
    check(&|r| r.swap(10, 11), &["line 11", "episode 0 step 10", "step 9 comes next"]);
    check(
        &|r| {
            let x = r[20].clone();
            r.insert(20, x)
        },
        &["line 22", "out of order"],
    );
    check(
        &|r| {
            r.remove(30);
        },
        &["line 31", "episode 0 step 30", "step 29 comes next"],
    );
    // a row of another patient, a flag that is not 0/1, a step that is not whole, an action out of range
    check(&|r| set(r, 5, col("patient"), "adult#001"), &["line 5", "patient 'adult#001'"]);
    check(&|r| set(r, 5, col("terminated"), "0.5"), &["line 5", "'0.5' in column terminated is not 0 or 1"]);
    check(&|r| set(r, 5, col("step"), "3.0"), &["line 5", "'3.0' in column step is not a whole number"]);
    check(&|r| set(r, 5, col("action_u_per_min"), "-0.1"), &["line 5", "outside the dataset's action range"]);
    // an episode end that the sidecar does not know about
    check(&|r| set(r, 101, col("terminated"), "1"), &["line 102", "episode 1 step 0 comes next"]);
    std::fs::write(&file, &original).expect("restore");
    load_patient(dir.path(), "adult#003").expect("the original still loads");
}

#[test]
fn label_command_writes_a_labels_file() {
    let dir = tempfile::tempdir().expect("tmp");
    small_dataset(dir.path());
    let out = dir.path().join("labels.csv");
    let exe = env!("CARGO_BIN_EXE_trainer");
    let data = dir.path().to_str().expect("utf8");
    let o = std::process::Command::new(exe)
        .args(["label", "--data", data, "--patient", "adult#003", "--preference", "tir2", "--labels", "700"])
        .args(["--out", out.to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let labels = trainer::labels::read_labels(&out, false).expect("labels");
    assert_eq!(labels.len(), 700);
    assert!(labels.iter().all(|l| l.patient == "adult#003" && (l.reward == 1.0 || l.reward == -1.0)));
    let o = std::process::Command::new(exe)
        .args(["label", "--data", data, "--patient", "adult#003", "--preference", "tir9", "--out", "/tmp/x.csv"])
        .output()
        .expect("run");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown preference 'tir9'"));
}

//! Loading what `sim-server generate` writes, and the errors for bad datasets.

use sim_server::generate::{generate, GenerateRequest};
use sim_server::{Catalog, SimConfig};
use trainer::data::load_patient;
use trainer::learn::nstep::n_step;

fn small_dataset(dir: &std::path::Path) {
    let catalog = Catalog::embedded();
    let mut config = SimConfig::default();
    config.episode.days = 1;
    let request = GenerateRequest {
        patients: catalog.select("adult#003,child#004").expect("p"),
        copies: 1,
        samples: 1000,
        seed: 5,
        out_dir: dir.to_path_buf(),
        overwrite: false,
        config,
    };
    generate(&catalog, &request, &|_| {}).expect("generate");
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

    let empty = tempfile::tempdir().expect("tmp");
    let e = load_patient(empty.path(), "adult#003").expect_err("no sidecar").to_string();
    assert!(e.contains("dataset.json") && e.contains("not a dataset folder"), "{e}");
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

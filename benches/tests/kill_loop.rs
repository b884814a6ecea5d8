//! Crash safety of every writer: `kill_writer` (this crate's binary) writes versions of one
//! kind of file in a loop and is SIGKILLed at seeded moments; after each kill the file — a
//! checkpoint or dataset folder as a whole — must be the last version the writer finished
//! or the one it was writing, never a mixture, and the next writer must carry on from it.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Kills per writer (each at a seeded moment).
fn kills() -> u64 {
    std::env::var("PAINT_KILLS").ok().and_then(|v| v.parse().ok()).unwrap_or(8)
}

/// Runs `what`'s writer `kills()` times into `dir`, killing it after a seeded delay (after
/// its first finished version at the earliest), and calls `check(finished, dir)` after
/// each kill with the last version it reported finished.
fn kill_loop(what: &str, dir: &Path, max_delay_ms: u64, check: &dyn Fn(u64, &Path)) {
    let mut rng = benches::fuzz::Rng::new(0x6b69_6c6c ^ what.len() as u64);
    for round in 0..kills() {
        let first = (round + 1) * 1_000_000;
        let mut child = Command::new(env!("CARGO_BIN_EXE_kill_writer"))
            .args([what, dir.to_str().expect("utf-8"), &first.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start kill_writer");
        let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
        let first_done = lines.next().expect("a first version").expect("read");
        assert_eq!(first_done, format!("done {first}"));
        std::thread::sleep(Duration::from_micros(rng.below(max_delay_ms as usize * 1000) as u64));
        child.kill().expect("SIGKILL");
        child.wait().expect("wait");
        let finished = lines
            .map_while(Result::ok)
            .filter_map(|l| l.strip_prefix("done ").and_then(|k| k.parse::<u64>().ok()))
            .last()
            .unwrap_or(first);
        check(finished, dir);
    }
}

/// The version found must be `finished` or the one after it.
fn assert_version(found: u64, finished: u64, what: &str) {
    assert!(found == finished || found == finished + 1, "{what}: found version {found} after finishing {finished}");
}

#[test]
fn a_killed_checkpoint_save_leaves_the_old_or_the_new_folder() {
    let dir = tempfile::tempdir().expect("tmp");
    kill_loop("checkpoint", dir.path(), 60, &|finished, dir| {
        let (c, nets) = trainer::learn::checkpoint_io::load_networks(dir).expect("the folder loads after a kill");
        let k = c.meta.lambda as u64;
        assert_version(k, finished, "checkpoint");
        let v = k as f32;
        assert!(c.meta.normalization.mean.iter().all(|&m| m == v), "statistics of version {k}");
        for l in c.actor.layers.iter().chain(&nets.q1).chain(&nets.q2) {
            assert!(l.weight.iter().chain(&l.bias).all(|&w| w == v), "weights of another version beside version {k}");
        }
    });
}

#[test]
fn a_killed_labels_save_leaves_the_old_or_the_new_file() {
    let dir = tempfile::tempdir().expect("tmp");
    kill_loop("labels", dir.path(), 30, &|finished, dir| {
        let rows = trainer::labels::read_labels(&dir.join("labels.csv"), false).expect("labels load after a kill");
        assert_eq!(rows.len(), 2000);
        let k = (rows[0].reward * 1000.0).round() as u64;
        assert!(rows.iter().all(|r| r.reward == rows[0].reward), "rows of two versions");
        let (a, b) = (finished % 1000, (finished + 1) % 1000);
        assert!(k == a || k == b, "labels: found version {k} after finishing {finished}");
    });
}

#[test]
fn a_killed_append_is_cut_and_the_results_resume() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("results.jsonl");
    kill_loop("results", dir.path(), 30, &|finished, _| {
        let text = std::fs::read_to_string(&file).expect("results");
        let complete: Vec<&str> = text.split_inclusive('\n').filter(|l| l.ends_with('\n')).collect();
        let versions: Vec<u64> = complete
            .iter()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).expect("every complete line is a row")["version"]
                    .as_u64()
                    .expect("version")
            })
            .collect();
        assert_version(*versions.last().expect("rows"), finished, "results.jsonl");
        // the next writer's append cuts a torn line instead of joining it
        trainer::sweep::results::append_line(&file, r#"{"version": 0, "resumed": true}"#).expect("append after a kill");
        let text = std::fs::read_to_string(&file).expect("results");
        assert!(text.ends_with('\n'));
        for l in text.lines() {
            serde_json::from_str::<serde_json::Value>(l)
                .unwrap_or_else(|e| panic!("a joined or torn line ({e}): {:.80}", l));
        }
    });
}

#[test]
fn a_killed_dataset_write_never_pairs_a_sidecar_with_other_rows() {
    let dir = tempfile::tempdir().expect("tmp");
    kill_loop("dataset", dir.path(), 150, &|finished, dir| {
        // the sidecar names the seed of the rows it vouches for; both patients load
        let sidecar = trainer::data::load_sidecar(dir).expect("the sidecar loads after a kill");
        assert_version(sidecar.seed, finished, "dataset.json");
        for p in ["adult#003", "child#004"] {
            let t = trainer::data::load_patient(dir, p).unwrap_or_else(|e| panic!("{p} after a kill: {e:#}"));
            assert_eq!(t.len(), 600);
        }
        let fresh = tempfile::tempdir().expect("tmp");
        let status = Command::new(env!("CARGO_BIN_EXE_kill_writer"))
            .args(["dataset", fresh.path().to_str().expect("utf-8"), &sidecar.seed.to_string()])
            .stdout(Stdio::piped())
            .spawn()
            .and_then(|mut c| {
                let mut line = String::new();
                BufReader::new(c.stdout.take().expect("stdout")).read_line(&mut line)?;
                c.kill()?;
                c.wait()
            });
        status.expect("reference run");
        for p in ["adult_003.csv", "child_004.csv"] {
            assert_eq!(
                std::fs::read(dir.join(p)).expect("rows"),
                std::fs::read(fresh.path().join(p)).expect("rows"),
                "{p}: the rows are the sidecar's version's"
            );
        }
    });
}

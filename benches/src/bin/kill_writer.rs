//! The kill-loop test's writer (`benches/tests/kill_loop.rs`): `kill_writer WHAT DIR FIRST`
//! writes versions FIRST, FIRST+1, … of one kind of file into DIR until it is killed,
//! printing `done K` after each version is complete. Every value of version K is derived
//! from K, so a reader can tell which version — or mixture — it finds.
//!
//! WHAT: `checkpoint` (a checkpoint folder with its critics), `labels` (a labels file),
//! `results` (appends to a results.jsonl), `dataset` (a dataset folder, sidecar included).

use std::io::Write;
use std::path::Path;

use controller::checkpoint::*;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [what, dir, first] = args.as_slice() else {
        anyhow::bail!("usage: kill_writer checkpoint|labels|results|dataset DIR FIRST");
    };
    let dir = Path::new(dir);
    let first: u64 = first.parse()?;
    let mut out = std::io::stdout();
    for k in first.. {
        match what.as_str() {
            "checkpoint" => {
                // big enough that a write takes a while: kills land inside it
                let n = sim_server::controller::N_FEATURES;
                let mut c = benches::fuzz::uniform_checkpoint(&[n, 256, 256, 1], k as f32, k as f64);
                c.meta.critic_layers = vec![[n + 1, 256], [256, 1]];
                let critic = |inputs, outputs| Dense {
                    inputs,
                    outputs,
                    weight: vec![k as f32; inputs * outputs],
                    bias: vec![k as f32; outputs],
                };
                let critics = layer_bytes(&[critic(n + 1, 256), critic(256, 1), critic(n + 1, 256), critic(256, 1)]);
                c.save_with(dir, &[(CRITIC_FILE, &critics)])?;
            }
            "labels" => {
                let rows: Vec<trainer::labels::LabelRow> = (0..2000)
                    .map(|s| trainer::labels::LabelRow {
                        patient: "adult#003".into(),
                        episode: 0,
                        step: s,
                        time: None,
                        reward: (k % 1000) as f32 / 1000.0,
                    })
                    .collect();
                trainer::labels::write_labels(&dir.join("labels.csv"), false, &rows)?;
            }
            "results" => {
                let line = serde_json::json!({ "version": k, "pad": "x".repeat(20_000) }).to_string();
                trainer::sweep::results::append_line(&dir.join("results.jsonl"), &line)?;
            }
            "dataset" => {
                use sim_server::generate::{generate, GenerateRequest};
                let catalog = sim_server::Catalog::embedded();
                let mut config = sim_server::SimConfig::default();
                config.episode.days = 1;
                let request = GenerateRequest {
                    patients: catalog.select("adult#003,child#004")?,
                    copies: 1,
                    samples: 600,
                    seed: k,
                    out_dir: dir.to_path_buf(),
                    overwrite: true,
                    config,
                };
                generate(&catalog, &request, &|_| {})?;
            }
            other => anyhow::bail!("kill_writer: no writer {other}"),
        }
        writeln!(out, "done {k}")?;
        out.flush()?;
    }
    Ok(())
}

//! `trainer pipeline`: the whole PAINT chain for one patient — (data) → π_priori →
//! simulated labels → reward model → tuning for each λ → closed-loop evaluation against
//! the PID benchmark — each stage writing its folder under `--out`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use sim_server::run_config::ServeConfig;
use sim_server::Catalog;

use crate::evaluate::{evaluate, write_report, EvalPolicy, PolicySummary, EVAL_SEED_OFFSET};
use crate::labelling::{label, LabelConfig};
use crate::labels_file::write_labels;
use crate::preferences::{LabelFaults, Preference};
use crate::train::{load_data, train_prior, train_reward, tune, StageSummary, TrainConfig};

/// Everything one pipeline run needs.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineRequest {
    /// Dataset folder; `None` generates the demonstrator's data for `patient` first.
    pub data: Option<PathBuf>,
    /// Transitions to collect when `data` is `None`.
    pub generate_samples: u64,
    /// Without `data`: generate in this process instead of collecting through the three
    /// processes (`trainer collect`: sim-server serve, controller serve, the recorder).
    pub in_process: bool,
    /// Patient.
    pub patient: String,
    /// Training configuration (epochs from the profile).
    pub config: TrainConfig,
    /// Simulated preference.
    pub preference: Preference,
    /// Labelled samples.
    pub label_count: usize,
    /// Steps per labelled segment.
    pub segment_steps: usize,
    /// Label faults.
    pub faults: LabelFaults,
    /// λ values to tune for.
    pub lambdas: Vec<f64>,
    /// Training seed (labels, networks, batches; the evaluation seed derives from it).
    pub seed: u64,
    /// Evaluation episodes.
    pub eval_episodes: u32,
    /// Days per evaluation episode.
    pub eval_days: u32,
    /// A π_priori checkpoint to reuse (trained on the same data) instead of training one.
    pub prior: Option<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
}

/// What the pipeline produced.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineSummary {
    /// Dataset used.
    pub data: PathBuf,
    /// π_priori (`None` when reused).
    pub prior: Option<StageSummary>,
    /// Reward model held-out MSE.
    pub reward_model_holdout_mse: f64,
    /// Reward-model epochs run.
    pub reward_model_epochs: usize,
    /// Tuned policies.
    pub tuned: Vec<StageSummary>,
    /// Evaluation per policy.
    pub evaluation: Vec<PolicySummary>,
    /// Seconds per stage: data, prior, labels+reward model, tuning, evaluation.
    pub stage_wall_s: [f64; 5],
}

/// The folder name of the policy tuned with `lambda`.
pub fn tuned_dir_name(lambda: f64) -> String {
    format!("tuned-lambda-{lambda}")
}

/// Runs the chain.
pub fn run(catalog: &Catalog, req: &PipelineRequest) -> anyhow::Result<PipelineSummary> {
    req.config.validate()?;
    if req.lambdas.iter().any(|l| !(l.is_finite() && *l >= 0.0)) {
        anyhow::bail!("every λ must be a number >= 0 (got {:?})", req.lambdas);
    }
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let mut wall = [0.0; 5];
    let clock = Instant::now();

    let data_dir = match &req.data {
        Some(d) => d.clone(),
        None => {
            let dir = req.out.join("data");
            let patients = catalog.select(&req.patient)?;
            if patients.len() != 1 {
                anyhow::bail!(
                    "the pipeline learns for one patient; --patient '{}' names {}",
                    req.patient,
                    patients.len()
                );
            }
            if req.in_process {
                eprintln!(
                    "pipeline: generating {} demonstrator transitions of {} into {}",
                    req.generate_samples,
                    req.patient,
                    dir.display()
                );
                crate::train::generate_demonstrator_data(
                    catalog,
                    &patients[0].name,
                    req.generate_samples,
                    req.seed,
                    &dir,
                )?;
            } else {
                eprintln!(
                    "pipeline: collecting {} demonstrator transitions of {} through sim-server serve, controller serve and the recorder into {}",
                    req.generate_samples,
                    req.patient,
                    dir.display()
                );
                let mut config = ServeConfig::default();
                config.run.name = format!("pipeline-{}", std::process::id());
                config.run.patients = patients[0].name.clone();
                config.run.ticks = req.generate_samples;
                config.run.seed = req.seed;
                let c = crate::collect::collect(&config, catalog, &dir, true, "pid")?;
                crate::record::check_complete(&c.record)?;
                eprintln!(
                    "pipeline: collected {} transitions in {:.1} s ({:.0}/s)",
                    c.record.transitions_received, c.wall_s, c.transitions_per_s
                );
            }
            dir
        }
    };
    let data = load_data(&data_dir, &req.patient)?;
    let eval_seed = EVAL_SEED_OFFSET + req.seed;
    if eval_seed == data.data_seed {
        anyhow::bail!("the evaluation seed {eval_seed} equals the dataset's seed; use another --seed");
    }
    wall[0] = clock.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let (prior_dir, prior) = match &req.prior {
        Some(dir) => {
            let (checkpoint, _, _) = crate::train::load_networks(dir)?;
            crate::train::check_same_patient(&checkpoint, dir, &data)?;
            eprintln!("pipeline: reusing π_priori {}", dir.display());
            (dir.clone(), None)
        }
        None => {
            let dir = req.out.join("prior");
            eprintln!(
                "pipeline: π_priori, {} epochs over {} transitions",
                req.config.prior_epochs,
                data.transitions.len()
            );
            let s = train_prior(&data, &req.config, req.seed, &dir)?;
            (dir, Some(s))
        }
    };
    wall[1] = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let label_config = LabelConfig {
        preference: req.preference,
        label_count: req.label_count,
        segment_steps: req.segment_steps,
        faults: req.faults,
        seed: req.seed,
    };
    let labels = label(&data.transitions, &label_config)?;
    let labels_file = req.out.join("labels.csv");
    write_labels(&labels_file, &data.transitions, &labels)?;
    let source = format!("simulated {:?}, {} labels, {}", req.preference, labels.rows.len(), labels_file.display());
    let model = train_reward(
        &data,
        &labels.rows,
        &labels.values,
        &req.config,
        req.seed,
        &source,
        &req.out.join("reward-model"),
    )?;
    let rewards = model.label_all(&data.transitions)?;
    wall[2] = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let mut tuned = Vec::new();
    for &lambda in &req.lambdas {
        let dir = req.out.join(tuned_dir_name(lambda));
        eprintln!("pipeline: tuning with λ = {lambda}, {} epochs", req.config.tune_epochs);
        tuned.push(tune(&data, &prior_dir, &rewards, lambda, &req.config, req.seed, &dir)?);
    }
    wall[3] = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let mut policies = vec![EvalPolicy::Pid { target_mg_dl: data.sim.demonstrator.target_mg_dl }];
    if let Preference::Target(target) = req.preference {
        if target != data.sim.demonstrator.target_mg_dl {
            policies.push(EvalPolicy::Pid { target_mg_dl: target });
        }
    }
    let load = |name: String, dir: &Path| -> anyhow::Result<EvalPolicy> {
        Ok(EvalPolicy::Checkpoint { name, checkpoint: Arc::new(controller::checkpoint::Checkpoint::load(dir)?) })
    };
    policies.push(load("prior".into(), &prior_dir)?);
    for &lambda in &req.lambdas {
        policies.push(load(format!("tuned λ={lambda}"), &req.out.join(tuned_dir_name(lambda)))?);
    }
    let results = evaluate(
        catalog,
        &data.sim,
        req.eval_days,
        &data.transitions.patient,
        eval_seed,
        req.eval_episodes,
        &policies,
    )?;
    let title = format!(
        "{}: {:?} preference, {} labels, seed {}, {:?} profile, {} episodes of {} days on evaluation seed {eval_seed}",
        data.transitions.patient,
        req.preference,
        req.label_count,
        req.seed,
        req.config.profile,
        req.eval_episodes,
        req.eval_days
    );
    let evaluation = write_report(&req.out, &title, &results)?;
    wall[4] = t0.elapsed().as_secs_f64();

    let summary = PipelineSummary {
        data: data_dir,
        prior,
        reward_model_holdout_mse: model.meta.training.best_holdout_mse,
        reward_model_epochs: model.meta.training.epochs,
        tuned,
        evaluation,
        stage_wall_s: wall,
    };
    sim_server::dataset::write_atomically(&req.out.join("pipeline.json"), &serde_json::to_vec_pretty(&summary)?)?;
    Ok(summary)
}

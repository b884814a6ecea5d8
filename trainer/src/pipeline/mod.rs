//! `trainer pipeline`: the whole PAINT chain for one patient, as named stages run in order —
//! data (collected through the three processes, generated in process, or given) → π_priori →
//! simulated labels and the reward model → tuning for each λ → closed-loop evaluation
//! against the PID benchmark — each writing its folder under `--out` and timed. On a
//! patient's own records (`--nightscout …`) the chain is [`records`]'s, judged offline.

pub mod records;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use sim_server::run_config::ServeConfig;
use sim_server::Catalog;

use crate::data::{load_data, PatientData};
use crate::evaluate::{evaluate, evaluation_seed, write_report, EvalPolicy, PolicySummary};
use crate::labels::{join_to_rows, label, read_labels, write_labels, LabelConfig, Preference};
use crate::learn::checkpoint_io::check_prior;
use crate::learn::{train_prior, train_reward, tune, Lambda, RewardModel, StageSummary, TrainConfig};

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
    /// Simulation config of the data generated when `data` is `None` (a given dataset
    /// brings its own, which the evaluation then uses).
    pub sim: sim_server::SimConfig,
    /// Training configuration (epochs from the profile).
    pub config: TrainConfig,
    /// Simulated labelling (its seed is replaced by `seed`).
    pub labels: LabelConfig,
    /// A labels file the reward model learns from instead of simulated labels.
    pub labels_file: Option<PathBuf>,
    /// λ values to tune for.
    pub lambdas: Vec<Lambda>,
    /// Training seed (labels, networks, batches; the evaluation seed derives from it).
    pub seed: u64,
    /// Evaluation episodes.
    pub eval_episodes: u32,
    /// Days per evaluation episode.
    pub eval_days: u32,
    /// A π_priori checkpoint to reuse (trained on the same data) instead of training one.
    pub prior: Option<PathBuf>,
    /// Points of the slider's λ-curve (its safe range found on them; a slider tuning only).
    pub curve_points: usize,
    /// Output folder.
    pub out: PathBuf,
}

/// Seconds each stage took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Collecting, generating or loading the data.
    pub data_s: f64,
    /// π_priori (training, or checking the reused one).
    pub prior_s: f64,
    /// Simulated labels and the reward model.
    pub reward_model_s: f64,
    /// Tuning for every λ.
    pub tuning_s: f64,
    /// The slider's λ-curve and safe range (closed loop).
    pub curve_s: f64,
    /// Closed-loop evaluation.
    pub evaluation_s: f64,
    /// The whole chain, data to evaluation table.
    pub total_s: f64,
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
    /// Reward-model updates (batches) per second of its training.
    pub reward_model_updates_per_s: f64,
    /// Tuned policies.
    pub tuned: Vec<StageSummary>,
    /// The slider's safe range end, λ (a slider tuning only).
    pub safe_lambda_max: Option<f64>,
    /// Evaluation per policy.
    pub evaluation: Vec<PolicySummary>,
    /// Seconds per stage.
    pub stage_times: StageTimes,
}

/// The folder name of the policy tuned with `lambda`.
pub fn tuned_dir_name(lambda: Lambda) -> String {
    format!("tuned-lambda-{lambda}")
}

/// Runs `stage` and adds its wall time to `slot`.
pub(crate) fn timed<T>(slot: &mut f64, stage: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    let start = Instant::now();
    let out = stage();
    *slot += start.elapsed().as_secs_f64();
    out
}

/// Runs the chain.
pub fn run(catalog: &Catalog, req: &PipelineRequest) -> anyhow::Result<PipelineSummary> {
    req.config.validate().map_err(anyhow::Error::msg)?;
    req.labels.validate().map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let start = Instant::now();
    let mut times = StageTimes::default();
    let data = timed(&mut times.data_s, || data_stage(catalog, req))?;
    let eval_seed = evaluation_seed(req.seed, data.data_seed)?;
    let (prior_dir, prior) = timed(&mut times.prior_s, || prior_stage(req, &data))?;
    let (model, rewards) = timed(&mut times.reward_model_s, || reward_model_stage(req, &data))?;
    let tuned = timed(&mut times.tuning_s, || {
        tuning_stage(&data, &prior_dir, &rewards, &req.lambdas, &req.out, &req.config, req.seed)
    })?;
    let safe_lambda_max = match &req.config.slider {
        Some(_) => Some(timed(&mut times.curve_s, || curve_stage(catalog, req, &data, &tuned, eval_seed))?),
        None => None,
    };
    let evaluation = timed(&mut times.evaluation_s, || evaluation_stage(catalog, req, &data, &prior_dir, eval_seed))?;
    times.total_s = start.elapsed().as_secs_f64();
    let summary = PipelineSummary {
        data: data.dir.clone(),
        prior,
        reward_model_holdout_mse: model.meta.training.best_holdout_mse,
        reward_model_epochs: model.meta.training.epochs,
        reward_model_updates_per_s: model.updates_per_s(),
        tuned,
        safe_lambda_max,
        evaluation,
        stage_times: times,
    };
    sim_server::dataset::write_atomically(&req.out.join("pipeline.json"), &serde_json::to_vec_pretty(&summary)?)?;
    Ok(summary)
}

/// The tuning of every λ in `lambdas` (one ensemble, or one slider) from π_priori in
/// `prior_dir` on `data` labelled with `rewards`, into `out/tuned-lambda-<λ>`: the stage the
/// demonstrator's pipeline and the records' share.
pub(crate) fn tuning_stage(
    data: &PatientData,
    prior_dir: &Path,
    rewards: &[f32],
    lambdas: &[Lambda],
    out: &Path,
    config: &TrainConfig,
    seed: u64,
) -> anyhow::Result<Vec<StageSummary>> {
    let list = lambdas.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ");
    tracing::info!("pipeline: tuning with λ = {list} (one ensemble), {} epochs", config.tune_epochs);
    let members: Vec<(Lambda, PathBuf)> = lambdas.iter().map(|&l| (l, out.join(tuned_dir_name(l)))).collect();
    tune(data, prior_dir, rewards, &members, config, seed, None)
}

/// The PID target a preference matches: a BG target's own, else the data's.
pub fn matching_pid_target(preference: Preference, data: &PatientData) -> f64 {
    match preference {
        Preference::Target(target) => target,
        _ => data.sim.demonstrator.target_mg_dl,
    }
}

/// The slider's λ-curve in `out/lambda-curve` (on the first tuned folder: every member
/// holds the same actor) and its safe range written into every member's checkpoint (a
/// member beyond it is still evaluated at its λ, but no controller serves it). Returns the
/// range's end.
fn curve_stage(
    catalog: &Catalog,
    req: &PipelineRequest,
    data: &PatientData,
    tuned: &[StageSummary],
    eval_seed: u64,
) -> anyhow::Result<f64> {
    let first = tuned.first().context("the tuning wrote no policy")?;
    let request = crate::sweep::lambda_curve::LambdaCurveRequest {
        policy_dir: first.out.clone(),
        points: req.curve_points,
        sim: data.sim.clone(),
        eval_seed,
        episodes: req.eval_episodes,
        days: req.eval_days,
        pid_target_mg_dl: matching_pid_target(req.labels.preference, data),
        out: req.out.join("lambda-curve"),
    };
    tracing::info!("pipeline: the λ-curve at {} points and the slider's safe range, in closed loop", req.curve_points);
    let curve = crate::sweep::lambda_curve::run(catalog, &request)?;
    let critics = std::fs::read(first.out.join(controller::checkpoint::CRITIC_FILE))?;
    for member in &tuned[1..] {
        let mut c = controller::checkpoint::Checkpoint::load(&member.out)?;
        if let Some(slider) = c.meta.slider.as_mut() {
            slider.safe_lambda_max = Some(curve.safe_lambda_max);
        }
        c.save_with(&member.out, &[(controller::checkpoint::CRITIC_FILE, &critics)])?;
    }
    Ok(curve.safe_lambda_max)
}

/// The dataset: `req.data`, or the demonstrator's data for one patient, collected through
/// the three processes (or generated in this process) into `out/data`.
fn data_stage(catalog: &Catalog, req: &PipelineRequest) -> anyhow::Result<PatientData> {
    let dir = match &req.data {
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
            let patient = &patients[0].name;
            if req.in_process {
                tracing::info!(
                    "pipeline: generating {} demonstrator transitions of {} into {}",
                    req.generate_samples,
                    req.patient,
                    dir.display()
                );
                crate::data::demonstrator::generate_demonstrator_data(
                    catalog,
                    patient,
                    req.generate_samples,
                    req.seed,
                    req.sim.clone(),
                    &dir,
                )?;
            } else {
                tracing::info!(
                    "pipeline: collecting {} demonstrator transitions of {} through sim-server serve, controller serve and the recorder into {}",
                    req.generate_samples,
                    req.patient,
                    dir.display()
                );
                let mut config = ServeConfig { sim: req.sim.clone(), ..ServeConfig::default() };
                config.run.name = format!("pipeline-{}", std::process::id());
                config.run.patients = patient.clone();
                config.run.ticks = req.generate_samples;
                config.run.seed = req.seed;
                let c = crate::data::collect::collect(&config, catalog, &dir, true, "pid")?;
                crate::data::record::check_complete(&c.record)?;
                tracing::info!(
                    "pipeline: collected {} transitions in {:.1} s ({:.0}/s)",
                    c.record.transitions_received,
                    c.wall_s,
                    c.transitions_per_s
                );
            }
            dir
        }
    };
    Ok(load_data(&dir, &req.patient)?)
}

/// π_priori: the reused checkpoint (checked against the data) or a new one in `out/prior`.
fn prior_stage(req: &PipelineRequest, data: &PatientData) -> anyhow::Result<(PathBuf, Option<StageSummary>)> {
    match &req.prior {
        Some(dir) => {
            check_prior(dir, data)?;
            tracing::info!("pipeline: reusing π_priori {}", dir.display());
            Ok((dir.clone(), None))
        }
        None => {
            let dir = req.out.join("prior");
            tracing::info!(
                "pipeline: π_priori, {} epochs over {} transitions",
                req.config.prior_epochs,
                data.transitions.len()
            );
            let s = train_prior(data, &req.config, req.seed, &dir, None)?;
            Ok((dir, Some(s)))
        }
    }
}

/// Simulated labels into `out/labels.csv` (or the labels file given), the reward model
/// trained on them in `out/reward-model`, and its labels of every transition (D′).
fn reward_model_stage(req: &PipelineRequest, data: &PatientData) -> anyhow::Result<(RewardModel, Vec<f32>)> {
    let (rows, values, source) = match &req.labels_file {
        Some(file) => {
            let (rows, values) = join_to_rows(&data.transitions, &read_labels(file, false)?, file)?;
            let source = format!("{} labels of {}", rows.len(), file.display());
            (rows, values, source)
        }
        None => {
            let config = LabelConfig { seed: req.seed, ..req.labels };
            let labels = label(&data.transitions, &config)?;
            let labels_file = req.out.join("labels.csv");
            let with_time = !data.transitions.state_time_utc_ms.is_empty();
            write_labels(&labels_file, with_time, &labels.to_rows(&data.transitions))?;
            let source = format!(
                "simulated {:?}, {} labels, {}",
                req.labels.preference,
                labels.rows.len(),
                labels_file.display()
            );
            (labels.rows, labels.values, source)
        }
    };
    let dir = req.out.join("reward-model");
    let model = train_reward(data, &rows, &values, &req.config, req.seed, &source, &dir)?;
    let rewards = model.label_all(&data.transitions)?;
    Ok((model, rewards))
}

/// The PID benchmark (at the data's target, and at a target preference's own), π_priori and
/// every tuned policy, evaluated in closed loop; `evaluation.csv` and `evaluation.md` in `out`.
fn evaluation_stage(
    catalog: &Catalog,
    req: &PipelineRequest,
    data: &PatientData,
    prior_dir: &Path,
    eval_seed: u64,
) -> anyhow::Result<Vec<PolicySummary>> {
    let data_target = data.sim.demonstrator.target_mg_dl;
    let mut policies = vec![EvalPolicy::Pid { target_mg_dl: data_target }];
    if let Preference::Target(target) = req.labels.preference {
        if target != data_target {
            policies.push(EvalPolicy::Pid { target_mg_dl: target });
        }
    }
    policies.push(EvalPolicy::checkpoint("prior".into(), prior_dir)?);
    for &lambda in &req.lambdas {
        policies.push(EvalPolicy::checkpoint(format!("tuned λ={lambda}"), &req.out.join(tuned_dir_name(lambda)))?);
    }
    let patient = &data.transitions.patient;
    let results = evaluate(catalog, &data.sim, req.eval_days, patient, eval_seed, req.eval_episodes, &policies)?;
    let labels = match &req.labels_file {
        Some(file) => format!("the labels of {}", file.display()),
        None => format!("{:?} preference, {} labels", req.labels.preference, req.labels.label_count),
    };
    let title = format!(
        "{patient}: {labels}, seed {}, {:?} profile, {} episodes of {} days on evaluation seed {eval_seed}",
        req.seed, req.config.profile, req.eval_episodes, req.eval_days
    );
    write_report(&req.out, &title, &results)
}

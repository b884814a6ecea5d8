//! The learning commands: `label`, `train-prior`, `train-reward`, `tune`, `evaluate`,
//! `pipeline` and `bench-td3`, each one library call and a line (or table) of what it did.

use std::path::{Path, PathBuf};
use trainer::learn::bench::Engine;

use anyhow::Result;
use controller::PolicySpec;
use trainer::data::load_data;
use trainer::evaluate::{evaluate as run_evaluation, evaluation_seed, markdown, write_report, EvalPolicy};
use trainer::labels::{join_to_rows, read_labels, write_labels, LabelConfig, LabelFaults};
use trainer::learn::{Lambda, RewardModel, StageSummary, TrainConfig};
use trainer::pipeline::PipelineRequest;

use crate::cli::args::{Common, LabelsArg, PipelineArgs};
use trainer::labels::simulate::DEFAULT_LABEL_COUNT;

fn config_of(common: &Common) -> Result<TrainConfig> {
    TrainConfig::resolve(common.profile, common.config.as_deref())
}

pub fn label(data: &Path, patient: &str, config: &LabelConfig, out: &Path) -> Result<()> {
    let t = trainer::data::load_patient(data, patient)?;
    let l = trainer::labels::label(&t, config)?;
    write_labels(out, !t.state_time_utc_ms.is_empty(), &l.to_rows(&t))?;
    println!(
        "labelled {} of {} samples of {} with {:?} into {}",
        l.rows.len(),
        t.len(),
        t.patient,
        config.preference,
        out.display()
    );
    Ok(())
}

pub fn train_prior(common: &Common, epochs: Option<usize>, out: &Path) -> Result<()> {
    let mut config = config_of(common)?;
    config.prior_epochs = epochs.unwrap_or(config.prior_epochs);
    let data = load_data(&common.data, &common.patient)?;
    let s = trainer::learn::train_prior(&data, &config, common.seed, out, None)?;
    print_stage(&format!("π_priori for {}", data.transitions.patient), &s);
    Ok(())
}

/// `WHAT: N updates in T s (R updates/s) → OUT`.
fn print_stage(what: &str, s: &StageSummary) {
    println!(
        "{what}: {} updates in {:.1} s ({:.0} updates/s) → {}",
        s.updates,
        s.wall_s,
        s.updates_per_s,
        s.out.display()
    );
}

pub fn train_reward(common: &Common, labels: &Path, allow_outside_unit: bool, out: &Path) -> Result<()> {
    let config = config_of(common)?;
    let data = load_data(&common.data, &common.patient)?;
    let (rows, values) = join_to_rows(&data.transitions, &read_labels(labels, allow_outside_unit)?, labels)?;
    let source = labels.display().to_string();
    let m = trainer::learn::train_reward(&data, &rows, &values, &config, common.seed, &source, out)?;
    let tr = &m.meta.training;
    println!(
        "reward model for {}: {} labels, best held-out MSE {:.5} at epoch {} of {} ({:.1} s) → {}",
        data.transitions.patient,
        rows.len(),
        tr.best_holdout_mse,
        tr.best_epoch,
        tr.epochs,
        tr.wall_s,
        out.display()
    );
    Ok(())
}

/// A tuning's dataset and its reward-model labels, with π_priori and the model checked
/// against the dataset (another dataset's is a warning).
fn tuning_inputs(common: &Common, prior: &Path, reward_model: &Path) -> Result<(trainer::data::PatientData, Vec<f32>)> {
    let data = load_data(&common.data, &common.patient)?;
    let model = RewardModel::load(reward_model)?;
    if let Some(problem) = model.other_data(&data.transitions) {
        tracing::warn!("{}: {problem}", reward_model.display());
    }
    trainer::learn::checkpoint_io::check_prior(prior, &data)?;
    let rewards = model.label_all(&data.transitions)?;
    Ok((data, rewards))
}

pub fn tune(
    common: &Common,
    prior: &Path,
    reward_model: &Path,
    lambdas: &[Lambda],
    epochs: Option<usize>,
    out: &Path,
) -> Result<()> {
    let mut config = config_of(common)?;
    config.tune_epochs = epochs.unwrap_or(config.tune_epochs);
    let members: Vec<(Lambda, PathBuf)> = match lambdas {
        [lambda] => vec![(*lambda, out.to_path_buf())],
        _ => lambdas.iter().map(|&l| (l, out.join(trainer::pipeline::tuned_dir_name(l)))).collect(),
    };
    let (data, rewards) = tuning_inputs(common, prior, reward_model)?;
    let summaries = trainer::learn::tune(&data, prior, &rewards, &members, &config, common.seed, None)?;
    for ((lambda, _), s) in members.iter().zip(&summaries) {
        print_stage(&format!("tuned {} with λ = {lambda}", data.transitions.patient), s);
    }
    Ok(())
}

pub fn evaluate(
    data: &Path,
    patient: &str,
    policies: &[PolicySpec],
    episodes: u32,
    days: u32,
    seed: u64,
    out: &Path,
) -> Result<()> {
    // a twin (`twin:DIR[@K]`) is evaluated for the person of the dataset it was fitted on,
    // with the records' action range (the pump's maximum basal, as the checkpoints have it),
    // eating the person's recorded days where it keeps them (as the pipeline judges on it)
    let twin = sim_server::twin::parse_name(patient)
        .map(|(dir, _)| sim_server::twin::TwinFile::load(&dir).map(|t| (dir, t)))
        .transpose()?;
    let d = load_data(data, twin.as_ref().map_or(patient, |(_, t)| t.person.name.as_str()))?;
    let mut sim = d.sim.clone();
    if let Some((dir, t)) = &twin {
        sim.features.action_max_basal_multiple = d.action.max_u_per_min / t.person.basal_u_per_min;
        match trainer::twin::meals::scenario_of(t, dir) {
            Some(scenario) => {
                tracing::info!("evaluate: the twin eats the person's {} recorded days", t.meals.as_ref().map_or(0, |m| m.days));
                sim.scenario = scenario;
            }
            None => tracing::warn!(
                "evaluate: the twin in {} keeps no recorded days (fitted before they were kept); it eats the dataset's scenario",
                dir.display()
            ),
        }
    }
    let policies =
        policies.iter().map(|p| EvalPolicy::resolve(p, d.sim.demonstrator.target_mg_dl)).collect::<Result<Vec<_>>>()?;
    let eval_seed = evaluation_seed(seed, d.data_seed)?;
    let catalog = sim_server::Catalog::embedded();
    let name = if twin.is_some() { patient } else { d.transitions.patient.as_str() };
    let results = run_evaluation(&catalog, &sim, days, name, eval_seed, episodes, &policies)?;
    let title = format!("{name}: {episodes} episodes of {days} days on evaluation seed {eval_seed}");
    let summaries = write_report(out, &title, &results)?;
    print!("{}", markdown(&title, &summaries));
    println!("\nwrote {}/evaluation.csv and evaluation.md", out.display());
    Ok(())
}

/// What `trainer tune --starts … --snapshots … --fixed-lambdas …` trains as one ensemble.
pub struct SliderEnsemble {
    /// Critic starts, one slider each (default: the config's).
    pub starts: Vec<trainer::learn::config::TuneCritics>,
    /// Snapshot epochs.
    pub snapshots: Vec<usize>,
    /// Members tuned for one λ each.
    pub fixed_lambdas: Vec<f64>,
}

/// Sliders from several critic starts (and members for one λ each) as one ensemble, each
/// into OUT/START (OUT/fixed-λ) with its snapshots.
pub fn tune_slider_starts(
    common: &Common,
    prior: &Path,
    reward_model: &Path,
    ensemble: &SliderEnsemble,
    epochs: Option<usize>,
    out: &Path,
) -> Result<()> {
    let (starts, snapshots) = (&ensemble.starts, &ensemble.snapshots);
    let mut config = config_of(common)?;
    config.tune_epochs = epochs.unwrap_or(config.tune_epochs);
    let Some(slider) = &config.slider else {
        anyhow::bail!("--starts and --snapshots tune the slider; this config has the paper's tuning (add [slider])")
    };
    let chosen = if starts.is_empty() { vec![slider.critics] } else { starts.to_vec() };
    let mut starts: Vec<_> = chosen
        .into_iter()
        .map(|critics| {
            let name = clap::ValueEnum::to_possible_value(&critics).expect("every start has a name");
            trainer::learn::stages::SliderStart { critics, dir: out.join(name.get_name()), fixed_lambda: None }
        })
        .collect();
    for &l in &ensemble.fixed_lambdas {
        if !(l > 0.0 && l <= slider.lambda_max) {
            anyhow::bail!(
                "--fixed-lambdas {l}: a member's λ must be in (0, {}], the slider's range",
                slider.lambda_max
            );
        }
        let dir = out.join(format!("fixed-{l}"));
        starts.push(trainer::learn::stages::SliderStart { critics: slider.critics, dir, fixed_lambda: Some(l) });
    }
    let (data, rewards) = tuning_inputs(common, prior, reward_model)?;
    let summaries =
        trainer::learn::stages::tune_slider(&data, prior, &rewards, &starts, snapshots, &config, common.seed, None)?;
    for (start, s) in starts.iter().zip(&summaries) {
        let what = start.fixed_lambda.map_or("the whole range".to_string(), |l| format!("λ = {l} only"));
        print_stage(
            &format!("tuned {}'s slider ({what}) from {:?} critics", data.transitions.patient, start.critics),
            s,
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub fn lambda_curve(
    data: &Path,
    patient: &str,
    policy: &Path,
    pid_target: Option<f64>,
    points: usize,
    episodes: u32,
    days: u32,
    seed: u64,
    out: Option<PathBuf>,
) -> Result<()> {
    let d = load_data(data, patient)?;
    let request = trainer::sweep::lambda_curve::LambdaCurveRequest {
        policy_dir: policy.to_path_buf(),
        points,
        sim: d.sim.clone(),
        eval_seed: evaluation_seed(seed, d.data_seed)?,
        episodes,
        days,
        pid_target_mg_dl: pid_target.unwrap_or(d.sim.demonstrator.target_mg_dl),
        out: out.unwrap_or_else(|| policy.to_path_buf()),
    };
    let curve = trainer::sweep::lambda_curve::run(&sim_server::Catalog::embedded(), &request)?;
    print!("{}", trainer::sweep::lambda_curve::markdown(&curve, &request));
    println!(
        "\nwrote {}/curve.csv, curve.md and curve-*.png; the safe range is in {}/checkpoint.json",
        request.out.display(),
        policy.display()
    );
    Ok(())
}

pub fn pipeline(a: PipelineArgs) -> Result<()> {
    if a.nightscout.is_some() {
        return pipeline_on_records(a);
    }
    if let (Some(_), Some(preset)) = (&a.data, &a.sim_preset) {
        anyhow::bail!(
            "--sim-preset {preset} applies to generated data; the dataset given with --data brings its own simulation config (its dataset.json)"
        );
    }
    let (label_count, labels_file) = match a.labels {
        LabelsArg::Count(n) => (n, None),
        LabelsArg::File(f) => (DEFAULT_LABEL_COUNT, Some(f)),
    };
    let request = &PipelineRequest {
        data: a.data,
        generate_samples: a.samples,
        in_process: a.in_process,
        patient: a.patient.unwrap_or_else(|| "adult#003".into()),
        sim: sim_server::SimConfig::preset(a.sim_preset.as_deref().unwrap_or("paper"))?,
        config: TrainConfig::resolve(a.profile, a.config.as_deref())?,
        labels: LabelConfig {
            label_count,
            faults: LabelFaults { negated_fraction: a.negated, noise_sd: a.noise },
            seed: a.seed,
            ..LabelConfig::new(a.preference)
        },
        labels_file,
        lambdas: a.lambda,
        seed: a.seed,
        eval_episodes: a.episodes,
        eval_days: a.days,
        prior: a.prior,
        curve_points: a.curve_points,
        out: a.out,
    };
    let catalog = sim_server::Catalog::embedded();
    let s = trainer::pipeline::run(&catalog, request)?;
    print!("{}", std::fs::read_to_string(request.out.join("evaluation.md"))?);
    let curve = request.out.join("lambda-curve").join("curve.md");
    if s.safe_lambda_max.is_some() {
        print!("\n{}", std::fs::read_to_string(&curve)?);
    }
    let t = &s.stage_times;
    let rate = s.prior.as_ref().map_or("reused".to_string(), |p| format!("{:.0} updates/s", p.updates_per_s));
    println!(
        "\nstages: data {:.1} s, π_priori {:.1} s ({rate}), labels + reward model {:.1} s ({:.0} updates/s), tuning {:.1} s ({}), λ-curve {:.1} s, evaluation {:.1} s; {:.1} s in all",
        t.data_s,
        t.prior_s,
        t.reward_model_s,
        s.reward_model_updates_per_s,
        t.tuning_s,
        tuning_rate(&s.tuned),
        t.curve_s,
        t.evaluation_s,
        t.total_s
    );
    println!("wrote {} (checkpoints, labels, reward model, evaluation.csv/md, pipeline.json)", request.out.display());
    Ok(())
}

/// "K λ, N updates/s in all": the λ are trained as one ensemble, whose members share the
/// stage's wall time.
fn tuning_rate(tuned: &[StageSummary]) -> String {
    let updates: u64 = tuned.iter().map(|t| t.updates).sum();
    let wall = tuned.iter().map(|t| t.wall_s).fold(0.0, f64::max);
    format!("{} λ, {:.0} updates/s in all", tuned.len(), updates as f64 / wall)
}

/// `trainer pipeline --nightscout …`: the chain on a patient's own records, judged offline.
fn pipeline_on_records(a: PipelineArgs) -> Result<()> {
    use trainer::data::own_records::{BuildOptions, RecordFiles};
    use trainer::evaluate::offline::OfflineConfig;
    use trainer::pipeline::records::{run, RecordsRequest, SimulatorCheck};
    let LabelsArg::File(labels) = a.labels else {
        anyhow::bail!(
            "with --nightscout, --labels names the sketched labels file (`trainer sketch --nightscout …` writes one); simulated labels need a simulated patient"
        );
    };
    if a.prior.is_some() {
        anyhow::bail!("--prior: on records the pipeline trains π_priori on the learnt stretch itself; leave it out");
    }
    let (Some(entries), Some(treatments), Some(profile), Some(weight_kg)) =
        (a.nightscout, a.treatments, a.nightscout_profile, a.weight_kg)
    else {
        anyhow::bail!("--nightscout needs --treatments, --nightscout-profile and --weight-kg");
    };
    let simulator_check = a
        .check_in_simulator
        .then(|| -> Result<SimulatorCheck> {
            Ok(SimulatorCheck {
                // the records' own simulation: `sim-server generate`'s default is `spec`, as the
                // help says (examples/own-records/make.sh)
                sim: sim_server::SimConfig::preset(a.sim_preset.as_deref().unwrap_or("spec"))?,
                episodes: a.episodes,
                days: a.days,
            })
        })
        .transpose()?;
    let config = TrainConfig::resolve(a.profile, a.config.as_deref())?;
    let request = RecordsRequest {
        files: RecordFiles { entries, treatments, profile, units: a.units },
        build: BuildOptions {
            patient: a.patient.unwrap_or_else(|| "me".into()),
            weight_kg,
            max_basal_u_per_h: a.max_basal,
            min_episode_steps: trainer::data::own_records::DEFAULT_MIN_EPISODE_STEPS,
            sources: Vec::new(),
        },
        labels,
        lambdas: a.lambda,
        seed: a.seed,
        judge: OfflineConfig {
            holdout_fraction: a.holdout,
            epochs: a.judge_epochs,
            gamma: a.judge_gamma,
            seed: a.seed,
            // the fitted Q is the size of TD3+BC's critics
            hidden: config.td3bc.hidden.clone(),
        },
        config,
        simulator_check,
        twin: a.twin.then_some(trainer::pipeline::records::TwinStage {
            members: a.twin_members,
            episodes: a.episodes,
            days: a.days,
            iterations: a.twin_iterations,
        }),
        out: a.out,
    };
    let catalog = sim_server::Catalog::embedded();
    let s = run(&catalog, &request)?;
    print!("{}", std::fs::read_to_string(request.out.join("judgement.md"))?);
    let t = &s.stage_times;
    println!(
        "\nstages: data {:.1} s, π_priori {:.1} s ({:.0} updates/s), reward model {:.1} s, tuning {:.1} s ({}), judging {:.1} s, simulator check {:.1} s, twin {:.1} s",
        t.data_s,
        t.prior_s,
        s.prior.updates_per_s,
        t.reward_model_s,
        t.tuning_s,
        tuning_rate(&s.tuned),
        t.judging_s,
        t.simulator_check_s,
        t.twin_s
    );
    println!(
        "wrote {} (data, checkpoints, reward model, judgement.md, pipeline.json{}{})",
        request.out.display(),
        if s.simulator_check.is_some() { ", simulator-check/" } else { "" },
        if s.twin.is_some() { ", twin/" } else { "" }
    );
    Ok(())
}

pub fn bench_td3(updates: u64, warmup: u64, threads: usize, engine: Engine, tune: bool) -> Result<()> {
    let r = trainer::learn::bench::bench_td3(engine, updates, warmup, threads, tune)?;
    tracing::info!("{engine:?}, {} mode: {:.0} TD3+BC updates/s ({} threads)", r.mode, r.updates_per_s, r.threads);
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

pub fn bench_ensemble(members: usize, updates: u64, threads: usize) -> Result<()> {
    let r = trainer::learn::bench::bench_ensemble(members, updates, threads)?;
    tracing::info!(
        "{members} λ, {} updates each, {threads} thread(s): separate runs {:.1} s, one ensemble {:.1} s -> {:.2}x; members equal their separate runs: {}",
        r.updates_per_member, r.separate_s, r.ensemble_s, r.speedup, r.same_weights
    );
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

//! `trainer pipeline --nightscout …`: the PAINT chain on a patient's own records, where no
//! simulator of the person exists (issue 17). Stages, each timed and writing its folder
//! under `--out`:
//!
//! 1. **data** — the Nightscout exports as the project's dataset (`out/data`, owner-only;
//!    [`import_and_build`]), split in time: the last whole episodes (`holdout` of the rows)
//!    are the *judged* stretch, everything before it the *learnt* stretch. No stage below
//!    learns from the judged stretch.
//! 2. **π_priori** on the learnt stretch (the patient's pump as demonstrator).
//! 3. **reward model** on the sketched labels that fall in the learnt stretch (joined by UTC
//!    time; those in the judged stretch are counted and left out), then its labels of every
//!    row (D′).
//! 4. **tuning** for each λ (one ensemble) on the learnt stretch.
//! 5. **judging offline** on the judged stretch ([`judge`]): fitted-Q evaluation of each
//!    policy's 10-day return on the Magni reward and on the sketched reward, the recorded
//!    doses' plain average beside it, the doses each policy would give and the tuned
//!    policies' departure from π_priori (`judgement.md`).
//! 6. Optionally, when the records are a simulated patient's (`sim-server
//!    export-nightscout`), **the simulator check**: every judged policy in closed loop on
//!    that patient, the truth the offline estimates are compared with — per-policy error
//!    and the rank correlation (`simulator-check.md`). Only there can the judge be judged.

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde::Serialize;
use sim_server::Catalog;

use crate::data::nightscout::format_iso_utc;
use crate::data::own_records::{import_and_build, BuildOptions, RecordFiles};
use crate::data::{load_data, PatientData};
use crate::evaluate::offline::{holdout_start, judge, markdown, Judgement, OfflineConfig, OfflinePolicy};
use crate::evaluate::summary::spearman;
use crate::evaluate::{evaluate, evaluation_seed, write_report, EvalPolicy, PolicySummary};
use crate::labels::{join_to_rows, read_labels, LabelRow};
use crate::learn::{train_prior, train_reward, Lambda, RewardModel, StageSummary, TrainConfig};
use crate::pipeline::{timed, tuned_dir_name, tuning_stage};
use crate::twin::judge::OnTwin;

/// The dataset size the profiles' epochs are set for (the demonstrator's 100,000
/// transitions): on fewer rows the records pipeline runs more epochs, the same updates.
pub const PROFILE_ROWS: usize = 100_000;

/// `config` with its π_priori and tuning epochs scaled so that `rows` transitions get the
/// updates the profile gives [`PROFILE_ROWS`] (never fewer epochs than the profile's).
pub fn scaled_to_rows(config: &TrainConfig, rows: usize) -> TrainConfig {
    let scale = |epochs: usize| (epochs * PROFILE_ROWS).div_ceil(rows.max(1)).max(epochs);
    TrainConfig { prior_epochs: scale(config.prior_epochs), tune_epochs: scale(config.tune_epochs), ..config.clone() }
}

/// Closed-loop check of the offline judge on a simulated patient's records.
#[derive(Debug, Clone, Serialize)]
pub struct SimulatorCheck {
    /// The simulation the records were exported from (its PID demonstrator stands for the
    /// recorded doses).
    pub sim: sim_server::SimConfig,
    /// Evaluation episodes per policy.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
}

/// Everything one run on records needs.
#[derive(Debug, Clone)]
pub struct RecordsRequest {
    /// The Nightscout exports.
    pub files: RecordFiles,
    /// Weight, maximum basal, the rows' name, the shortest episode.
    pub build: BuildOptions,
    /// The sketched labels (`trainer sketch --nightscout …`: rows with UTC times).
    pub labels: PathBuf,
    /// Training configuration (epochs from the profile).
    pub config: TrainConfig,
    /// λ values to tune for.
    pub lambdas: Vec<Lambda>,
    /// Training seed.
    pub seed: u64,
    /// The offline judge: held-out fraction, discount, passes, seed.
    pub judge: OfflineConfig,
    /// The simulator check, for a simulated patient's export (`build.patient` names the
    /// catalog patient).
    pub simulator_check: Option<SimulatorCheck>,
    /// Judging in closed loop on a twin identified from the records.
    pub twin: Option<TwinStage>,
    /// Output folder.
    pub out: PathBuf,
}

/// The twin stage (issue 42): a twin identified from the records (`trainer twin`, into
/// `out/twin`), every learnt policy in closed loop on each of its members.
#[derive(Debug, Clone, Serialize)]
pub struct TwinStage {
    /// Members of the ensemble.
    pub members: usize,
    /// Evaluation episodes per policy and member.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
    /// Nelder–Mead iterations of the twin's fit (`trainer twin --iterations`).
    pub iterations: u64,
}

/// What the twin said.
#[derive(Debug, Clone, Serialize)]
pub struct TwinJudgement {
    /// The twin's folder.
    pub dir: PathBuf,
    /// The all-days member's held-out RMSE, mg/dL.
    pub holdout_rmse_mg_dl: f64,
    /// Members.
    pub members: usize,
    /// Seconds the identification took.
    pub identify_s: f64,
    /// Every policy on the members.
    pub policies: Vec<OnTwin>,
    /// The recorded days the twin ate (`None`: the records cover no whole day, and the
    /// twin ate the simulator's random scenario).
    pub meals: Option<sim_server::twin::TwinMeals>,
    /// The largest tuned λ that, with π_priori and every smaller tuned λ, is safe on every
    /// member (`None`: not even π_priori is).
    pub safe_lambda_max: Option<f64>,
    /// With the simulator check: Spearman of the twin's (member 0) rewards with the
    /// closed-loop truth over the same policies.
    pub rank_correlation_with_truth: Option<f64>,
}

/// Seconds each stage took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RecordsStageTimes {
    /// Importing the records and building the dataset.
    pub data_s: f64,
    /// π_priori.
    pub prior_s: f64,
    /// The reward model.
    pub reward_model_s: f64,
    /// Tuning for every λ.
    pub tuning_s: f64,
    /// Judging offline (both rewards).
    pub judging_s: f64,
    /// The closed-loop check (0 without one).
    pub simulator_check_s: f64,
    /// The twin: its identification and the closed loop on it (0 without one).
    pub twin_s: f64,
}

/// A stretch of the records.
#[derive(Debug, Clone, Serialize)]
pub struct Stretch {
    /// Transitions.
    pub rows: usize,
    /// Episodes (stretches between gaps).
    pub episodes: usize,
    /// First state's UTC time.
    pub from_utc: String,
    /// Last state's UTC time.
    pub to_utc: String,
}

/// One policy's offline estimate beside its closed-loop truth.
#[derive(Debug, Clone, Serialize)]
pub struct CheckedPolicy {
    /// Policy.
    pub policy: String,
    /// Fitted-Q estimate of the 10-day Magni return.
    pub offline_return_10d: f64,
    /// Median closed-loop return, scaled to 10 days.
    pub closed_loop_return_10d: f64,
    /// (estimate − truth) / |truth|, %.
    pub error_pct: f64,
}

/// The simulator check's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct CheckSummary {
    /// Per policy, in the judged order.
    pub policies: Vec<CheckedPolicy>,
    /// Spearman's rank correlation of the estimates with the truth.
    pub rank_correlation: f64,
    /// Mean |error|, %.
    pub mean_abs_error_pct: f64,
    /// Whether the estimate picks the truly best policy.
    pub picks_the_best: bool,
    /// The closed-loop evaluation per policy.
    pub evaluation: Vec<PolicySummary>,
}

/// What a run on records produced.
#[derive(Debug, Clone, Serialize)]
pub struct RecordsSummary {
    /// Dataset built.
    pub data: PathBuf,
    /// The stretch every stage learnt from.
    pub learnt: Stretch,
    /// The stretch the policies are judged on.
    pub judged: Stretch,
    /// Labels the reward model learnt from (in the learnt stretch).
    pub labels_used: usize,
    /// Labels in the judged stretch, left out of learning.
    pub labels_in_judged_stretch: usize,
    /// π_priori's epochs (the profile's, scaled to the learnt rows: [`scaled_to_rows`]).
    pub prior_epochs: usize,
    /// Tuning epochs (likewise).
    pub tune_epochs: usize,
    /// π_priori.
    pub prior: StageSummary,
    /// Reward-model held-out MSE.
    pub reward_model_holdout_mse: f64,
    /// Tuned policies.
    pub tuned: Vec<StageSummary>,
    /// Offline judgement on the Magni reward.
    pub magni: Vec<Judgement>,
    /// Offline judgement on the sketched reward (the reward model's labels).
    pub sketched: Vec<Judgement>,
    /// The closed-loop check, for a simulated patient.
    pub simulator_check: Option<CheckSummary>,
    /// The judgement on the twin.
    pub twin: Option<TwinJudgement>,
    /// Seconds per stage.
    pub stage_times: RecordsStageTimes,
}

impl Stretch {
    /// "N transitions (from → to)".
    fn describe(&self) -> String {
        format!("{} transitions ({} → {})", self.rows, self.from_utc, self.to_utc)
    }
}

fn stretch(data: &PatientData, range: std::ops::Range<usize>) -> Stretch {
    let t = &data.transitions;
    let time = |r: usize| t.state_time_utc_ms.get(r).map_or_else(|| "unknown".into(), |&ms| format_iso_utc(ms));
    let episodes = 1 + t.episode[range.clone()].windows(2).filter(|w| w[0] != w[1]).count();
    Stretch { rows: range.len(), episodes, from_utc: time(range.start), to_utc: time(range.end - 1) }
}

/// Runs the chain on records.
pub fn run(catalog: &Catalog, req: &RecordsRequest) -> anyhow::Result<RecordsSummary> {
    check_request(catalog, req)?;
    // a labels file that cannot be read is an error before minutes of training
    let labels = read_labels(&req.labels, false)?;
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let mut times = RecordsStageTimes::default();
    let data_dir = req.out.join("data");
    let data = timed(&mut times.data_s, || {
        // refuses a folder that holds a dataset already (an earlier run's)
        import_and_build(&req.files, &req.build, &data_dir)?;
        Ok(load_data(&data_dir, &req.build.patient)?)
    })?;
    let t = &data.transitions;
    let h0 = holdout_start(t, req.judge.holdout_fraction)?;
    let learnt_data = data.rows(0..h0);
    let (learnt, judged) = (stretch(&data, 0..h0), stretch(&data, h0..t.len()));
    tracing::info!("pipeline: learning from {}, judging on the last {}", learnt.describe(), judged.describe());
    // the profile's updates, not its epochs: a few weeks of records are a fraction of the
    // 100,000 transitions the epochs were chosen on
    // (docs/decisions/0032-learning-from-records-and-judging-the-judge.md)
    let config = scaled_to_rows(&req.config, h0);
    let prior_dir = req.out.join("prior");
    let prior = timed(&mut times.prior_s, || {
        tracing::info!(
            "pipeline: π_priori, {} epochs over {h0} transitions (the {:?} profile's {} epochs at {PROFILE_ROWS} transitions, in updates)",
            config.prior_epochs, config.profile, req.config.prior_epochs
        );
        train_prior(&learnt_data, &config, req.seed, &prior_dir, None)
    })?;
    let sketch = timed(&mut times.reward_model_s, || {
        reward_model_stage(req, &data, &labels, h0, &learnt, &config, &learnt_data)
    })?;
    let rewards = &sketch.rewards;
    let tuned = timed(&mut times.tuning_s, || {
        tuning_stage(&learnt_data, &prior_dir, &rewards[..h0], &req.lambdas, &req.out, &config, req.seed)
    })?;
    let mut policies = vec![OfflinePolicy::Data, OfflinePolicy::Basal, OfflinePolicy::Checkpoint(prior_dir.clone())];
    policies.extend(req.lambdas.iter().map(|&l| OfflinePolicy::Checkpoint(req.out.join(tuned_dir_name(l)))));
    let (magni, sketched) =
        timed(&mut times.judging_s, || judging_stage(&data, rewards, &policies, &prior_dir, &req.judge))?;
    let mut text = judgement_markdown(&t.patient, &learnt, &judged, &sketch, &magni, &sketched);
    let simulator_check = match &req.simulator_check {
        None => None,
        Some(check) => {
            let c = timed(&mut times.simulator_check_s, || simulator_check(catalog, req, check, &policies, &magni))?;
            text.push_str(&format!("\n## The judge against the simulator\n\n{}", check_markdown(&c, check)));
            Some(c)
        }
    };
    let twin = match &req.twin {
        None => None,
        Some(stage) => {
            let j = timed(&mut times.twin_s, || {
                twin_stage(catalog, req, stage, &data, &policies, &magni, simulator_check.as_ref())
            })?;
            text.push_str(&twin_markdown(&j));
            Some(j)
        }
    };
    sim_server::dataset::write_atomically(&req.out.join("judgement.md"), text.as_bytes())?;
    let summary = RecordsSummary {
        data: data_dir,
        learnt,
        judged,
        labels_used: sketch.used,
        labels_in_judged_stretch: sketch.in_judged_stretch,
        prior_epochs: config.prior_epochs,
        tune_epochs: config.tune_epochs,
        prior,
        reward_model_holdout_mse: sketch.model.meta.training.best_holdout_mse,
        tuned,
        magni,
        sketched,
        simulator_check,
        twin,
        stage_times: times,
    };
    sim_server::dataset::write_atomically(&req.out.join("pipeline.json"), &serde_json::to_vec_pretty(&summary)?)?;
    Ok(summary)
}

/// What a request needs before any work: a valid config and judge, a λ, and for the
/// simulator check a simulated patient and at least one episode of one day.
fn check_request(catalog: &Catalog, req: &RecordsRequest) -> anyhow::Result<()> {
    req.config.validate().map_err(anyhow::Error::msg)?;
    req.judge.validate()?;
    if req.lambdas.is_empty() {
        bail!("no λ to tune for; pass --lambda (e.g. 1,5)");
    }
    if let Some(check) = &req.simulator_check {
        catalog.patient(&req.build.patient).with_context(|| {
            format!(
                "the simulator check runs the records' patient in the simulator, but '{}' is no simulated patient; name the exported patient with --patient, or leave out --check-in-simulator for a person's records",
                req.build.patient
            )
        })?;
        if check.days == 0 || check.episodes == 0 {
            bail!("the simulator check needs at least one episode of at least one day");
        }
    }
    Ok(())
}

/// The sketched reward: its model, the reward of every transition, and how many labels
/// it learnt from (those in the learnt stretch) and left out (those in the judged one).
struct Sketch {
    model: RewardModel,
    rewards: Vec<f32>,
    used: usize,
    in_judged_stretch: usize,
}

/// The reward model from the labels that fall before `h0` (the learnt stretch
/// `learnt_data`, described by `learnt`), labelling every transition of `data`.
fn reward_model_stage(
    req: &RecordsRequest,
    data: &PatientData,
    labels: &[LabelRow],
    h0: usize,
    learnt: &Stretch,
    config: &TrainConfig,
    learnt_data: &PatientData,
) -> anyhow::Result<Sketch> {
    let (rows, values) = join_to_rows(&data.transitions, labels, &req.labels)?;
    let (mut used_rows, mut used_values, mut later) = (Vec::new(), Vec::new(), 0);
    for (r, v) in rows.into_iter().zip(values) {
        if r < h0 {
            used_rows.push(r);
            used_values.push(v);
        } else {
            later += 1;
        }
    }
    if later > 0 {
        tracing::info!("pipeline: {later} labels fall in the judged stretch: left out of learning");
    }
    if used_rows.is_empty() {
        bail!(
            "none of the {} labels in {} falls in the learnt stretch ({} → {}); label the earlier records, or hold out less (--holdout)",
            labels.len(),
            req.labels.display(),
            learnt.from_utc,
            learnt.to_utc
        );
    }
    let source = format!("sketched, {} labels of {}", used_rows.len(), req.labels.display());
    let dir = req.out.join("reward-model");
    let model = train_reward(learnt_data, &used_rows, &used_values, config, req.seed, &source, &dir)?;
    let rewards = model.label_all(&data.transitions)?;
    Ok(Sketch { model, rewards, used: used_rows.len(), in_judged_stretch: later })
}

/// Every policy judged offline on the judged stretch of `data`, on the Magni reward and
/// on the sketched `rewards` (fitted-Q evaluation, `judge`).
fn judging_stage(
    data: &PatientData,
    rewards: &[f32],
    policies: &[OfflinePolicy],
    prior_dir: &std::path::Path,
    config: &OfflineConfig,
) -> anyhow::Result<(Vec<Judgement>, Vec<Judgement>)> {
    tracing::info!(
        "pipeline: judging {} policies offline on the judged stretch, on the Magni and the sketched reward",
        policies.len()
    );
    let (magni, sketched) = rayon::join(
        || judge(data, &data.transitions.reward, policies, Some(prior_dir), config),
        || judge(data, rewards, policies, Some(prior_dir), config),
    );
    Ok((magni?, sketched?))
}

/// `judgement.md`'s head and its two offline tables.
fn judgement_markdown(
    patient: &str,
    learnt: &Stretch,
    judged: &Stretch,
    sketch: &Sketch,
    magni: &[Judgement],
    sketched: &[Judgement],
) -> String {
    format!(
        "# {} on own records\n\nLearnt from {} transitions ({} → {}), {} sketched labels ({} more in the judged stretch, left out); judged on {} transitions ({} → {}).\n\n## Magni reward\n\n{}\n## Sketched reward (the reward model's labels)\n\n{}",
        patient,
        learnt.rows,
        learnt.from_utc,
        learnt.to_utc,
        sketch.used,
        sketch.in_judged_stretch,
        judged.rows,
        judged.from_utc,
        judged.to_utc,
        markdown(magni, judged.rows, "Magni"),
        markdown(sketched, judged.rows, "sketched")
    )
}

/// Every judged policy in closed loop on the simulated patient (the recorded doses as the
/// simulation's noise-free PID benchmark, for reference: their truth is their own recorded
/// return), the rest as they are.
fn simulator_check(
    catalog: &Catalog,
    req: &RecordsRequest,
    check: &SimulatorCheck,
    policies: &[OfflinePolicy],
    magni: &[Judgement],
) -> anyhow::Result<CheckSummary> {
    tracing::info!(
        "pipeline: the simulator check, {} policies × {} episodes of {} days on {}",
        policies.len(),
        check.episodes,
        check.days,
        req.build.patient
    );
    let eval: Vec<EvalPolicy> = policies
        .iter()
        .zip(magni)
        .map(|(p, j)| match p {
            OfflinePolicy::Data => Ok(EvalPolicy::Pid { target_mg_dl: check.sim.demonstrator.target_mg_dl }),
            OfflinePolicy::Basal => Ok(EvalPolicy::Basal),
            OfflinePolicy::Checkpoint(dir) => EvalPolicy::checkpoint(j.policy.clone(), dir),
        })
        .collect::<anyhow::Result<_>>()?;
    let seed = evaluation_seed(req.seed, 0)?;
    let results = evaluate(catalog, &check.sim, check.days, &req.build.patient, seed, check.episodes, &eval)?;
    let title = format!(
        "{}: the offline judge's policies in closed loop, {} episodes of {} days on evaluation seed {seed}",
        req.build.patient, check.episodes, check.days
    );
    let evaluation = write_report(&req.out.join("simulator-check"), &title, &results)?;
    let scale = 10.0 / f64::from(check.days);
    let checked: Vec<CheckedPolicy> = magni
        .iter()
        .zip(&evaluation)
        .map(|(j, e)| {
            // the recorded doses' truth is their own return on the judged stretch (the
            // demonstrator with its exploration noise, which the PID benchmark lacks)
            let truth = j.monte_carlo_return_10d.unwrap_or(e.reward_median * scale);
            CheckedPolicy {
                policy: j.policy.clone(),
                offline_return_10d: j.fqe_return_10d,
                closed_loop_return_10d: truth,
                error_pct: 100.0 * (j.fqe_return_10d - truth) / truth.abs().max(1e-9),
            }
        })
        .collect();
    let est: Vec<f64> = checked.iter().map(|c| c.offline_return_10d).collect();
    let truth: Vec<f64> = checked.iter().map(|c| c.closed_loop_return_10d).collect();
    let argmax = |v: &[f64]| (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap_or(0);
    Ok(CheckSummary {
        rank_correlation: spearman(&est, &truth),
        mean_abs_error_pct: checked.iter().map(|c| c.error_pct.abs()).sum::<f64>() / checked.len() as f64,
        picks_the_best: argmax(&est) == argmax(&truth),
        policies: checked,
        evaluation,
    })
}

/// The twin stage: the twin identified from all the records (its own held-out days
/// measure it; a catalog patient's records leave that patient out of the population, so a
/// twin is never its own truth), then π_priori, the scheduled basal and every tuned λ in
/// closed loop on each member. The recorded doses are the records themselves and are not
/// replayed.
fn twin_stage(
    catalog: &Catalog,
    req: &RecordsRequest,
    stage: &TwinStage,
    data: &PatientData,
    policies: &[OfflinePolicy],
    magni: &[Judgement],
    truth: Option<&CheckSummary>,
) -> anyhow::Result<TwinJudgement> {
    let dir = req.out.join("twin");
    let twin_req = crate::twin::TwinRequest {
        members: stage.members,
        exclude: catalog.patient(&req.build.patient).map(|p| vec![p.name.clone()]).unwrap_or_default(),
        seed: req.seed,
        max_iters: stage.iterations,
        ..crate::twin::TwinRequest::new(data.dir.clone(), req.build.patient.clone(), dir.clone())
    };
    tracing::info!(
        "pipeline: identifying a twin from the records ({} members{})",
        stage.members,
        if twin_req.exclude.is_empty() {
            String::new()
        } else {
            format!(", {} left out of the population", req.build.patient)
        }
    );
    let identified = crate::twin::identify(catalog, &twin_req)?;
    // the twin's action range is the records' (the pump's maximum basal), as the
    // checkpoints were trained with
    let mut sim = sim_server::SimConfig::default();
    sim.features.action_max_basal_multiple = data.action.max_u_per_min / identified.twin.person.basal_u_per_min;
    // the twin eats as the person did: each simulated day one of the recorded days
    if let Some(scenario) = crate::twin::meals::scenario_of(&identified.twin, &dir) {
        sim.scenario = scenario;
    }
    let (names, eval): (Vec<String>, Vec<EvalPolicy>) = policies
        .iter()
        .zip(magni)
        .filter_map(|(p, j)| match p {
            OfflinePolicy::Data => None,
            OfflinePolicy::Basal => Some(Ok((j.policy.clone(), EvalPolicy::Basal))),
            OfflinePolicy::Checkpoint(dir) => {
                Some(EvalPolicy::checkpoint(j.policy.clone(), dir).map(|e| (j.policy.clone(), e)))
            }
        })
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .unzip();
    tracing::info!(
        "pipeline: {} policies × {} episodes of {} days on each of the twin's {} members",
        eval.len(),
        stage.episodes,
        stage.days,
        identified.twin.members.len()
    );
    let seed = evaluation_seed(req.seed, 0)?;
    let outcomes = crate::twin::judge::on_members(catalog, &dir, &sim, stage.days, seed, stage.episodes, &eval)?;
    // the judged order: the basal, π_priori, then the tuned λ as requested
    let flagged = |policy: &OfflinePolicy| {
        policies
            .iter()
            .filter(|p| !matches!(p, OfflinePolicy::Data))
            .position(|p| p == policy)
            .is_none_or(|i| outcomes[i].flagged)
    };
    let prior_safe = !flagged(&OfflinePolicy::Checkpoint(req.out.join("prior")));
    let mut tuned: Vec<(f64, bool)> = req
        .lambdas
        .iter()
        .map(|&l| (l.get(), flagged(&OfflinePolicy::Checkpoint(req.out.join(tuned_dir_name(l))))))
        .collect();
    tuned.sort_by(|a, b| a.0.total_cmp(&b.0));
    let safe_lambda_max = prior_safe.then(|| tuned.iter().take_while(|(_, f)| !f).last().map_or(0.0, |t| t.0));
    let rank_correlation_with_truth = truth.map(|t| {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (name, o) in names.iter().zip(&outcomes) {
            if let Some(p) = t.policies.iter().find(|p| &p.policy == name) {
                a.push(o.point.reward_median);
                b.push(p.closed_loop_return_10d);
            }
        }
        spearman(&a, &b)
    });
    Ok(TwinJudgement {
        dir,
        holdout_rmse_mg_dl: identified.twin.members[0].holdout_rmse_mg_dl,
        members: identified.twin.members.len(),
        identify_s: identified.seconds,
        policies: outcomes,
        meals: identified.twin.meals.clone(),
        safe_lambda_max,
        rank_correlation_with_truth,
    })
}

fn twin_markdown(j: &TwinJudgement) -> String {
    let mut s = format!(
        "\n## Judged on the twin\n\nA twin identified from the records (`{}`: {} members, held-out CGM RMSE {:.1} mg/dL, {:.0} s), every policy in closed loop on each member. {} A policy unsafe on any member (a failed episode, or TBR above {} %) is not to be dosed.\n\n{}",
        j.dir.display(),
        j.members,
        j.holdout_rmse_mg_dl,
        j.identify_s,
        match &j.meals {
            Some(m) => format!(
                "The twin eats as the person did: each simulated day one of the {} recorded days ({:.1} meals, {:.0} g of carbohydrate a day; clock: {}).",
                m.days, m.meals_per_day, m.carbs_per_day_g, m.clock
            ),
            None => "The records cover no whole day, so the twin eats the simulator's random scenario, not the person's meals.".to_owned(),
        },
        crate::twin::judge::UNSAFE_TBR_PCT,
        crate::twin::judge::markdown(&j.policies, j.members)
    );
    s.push_str(&match j.safe_lambda_max {
        Some(l) => format!("\nThe slider's safe range on the twin: λ ≤ {l} (π_priori and every tuned λ up to it safe on every member).\n"),
        None => "\nNo safe range on the twin: π_priori itself is unsafe on a plausible twin; do not dose from these policies.\n".into(),
    });
    if let Some(r) = j.rank_correlation_with_truth {
        s.push_str(&format!("\nAgainst the simulator's truth (the same policies): Spearman rank correlation {r:.2} (the fitted-Q judge's is above).\n"));
    }
    s
}

fn check_markdown(c: &CheckSummary, check: &SimulatorCheck) -> String {
    let mut s = format!(
        "The judged policies in closed loop on the simulated patient ({} episodes of {} days; the recorded doses' truth is their own return on the judged stretch, the demonstrator with its noise): Spearman rank correlation {:.2}, mean |error| {:.0} %, {} the best policy.\n\n| policy | offline 10-day return (fitted Q) | closed loop (median, 10 days) | error % |\n|---|---|---|---|\n",
        check.episodes,
        check.days,
        c.rank_correlation,
        c.mean_abs_error_pct,
        if c.picks_the_best { "picks" } else { "does not pick" }
    );
    for p in &c.policies {
        s.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:+.0} |\n",
            p.policy, p.offline_return_10d, p.closed_loop_return_10d, p.error_pct
        ));
    }
    s
}

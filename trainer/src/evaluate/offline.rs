//! Judging policies without a simulator (issue 17): on a later stretch of the records than
//! the policies learnt from (a time-ordered split: whole episodes from the end), each
//! policy's 10-day return is estimated by fitted-Q evaluation ([`Fqe`]), the recorded doses'
//! also by their plain average (Monte Carlo, the truth for the data's own policy, so the
//! gap between the two is the estimator's error on the one policy whose return is known);
//! beside it, the doses each policy would have given and its departure from π_priori.
//!
//! The estimate: Q is regressed with discount γ (0.99 by default: a horizon of ~100 steps,
//! 5 hours) on one-step targets, and the 10-day return is read as 4,800 · (1 − γ) · the mean
//! of Q(s, π(s)) over the held-out states — the average reward per step under π if the
//! held-out states were π's own, scaled to ten days. Where π visits other states than the
//! data's, or where the data never tried π's doses, the estimate can be far off; this is
//! what fitted-Q evaluation on one narrow demonstrator gives, and it is reported as such.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sim_server::controller::N_FEATURES;

use crate::data::{PatientData, Transitions};
use crate::learn::fast::Fqe;
use crate::learn::inputs::{fit, Normalization};
use crate::learn::replay::{Replay, ReturnSpec};
use crate::learn::td3bc::RewardNorm;
use crate::learn::td3bc::Td3BcConfig;
use controller::checkpoint::Checkpoint;

/// Steps in ten days.
pub const STEPS_10_DAYS: f64 = 4_800.0;

/// τ of the fitted Q's target: ten times TD3+BC's 0.005, since the policy is fixed (the
/// recorded doses' estimate, the one whose truth is known, stays within 2 % of it;
/// docs/decisions/0032-learning-from-records-and-judging-the-judge.md).
pub const FQE_TAU: f64 = 0.05;

/// Updates the fitted Q needs whatever the data's size: the target moves at τ per update and
/// a value propagates over 1/(1 − γ) steps, so 5/((1 − γ)·τ) updates bring the error of the
/// bootstrap to e^−5 (10,000 at γ = 0.99).
pub fn min_updates(gamma: f64) -> usize {
    (5.0 / ((1.0 - gamma) * FQE_TAU)).ceil() as usize
}

/// A policy judged offline.
#[derive(Debug, Clone, PartialEq)]
pub enum OfflinePolicy {
    /// The recorded doses (the data's own policy).
    Data,
    /// The scheduled basal.
    Basal,
    /// A trained actor.
    Checkpoint(PathBuf),
}

impl std::str::FromStr for OfflinePolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "data" => Ok(Self::Data),
            "basal" => Ok(Self::Basal),
            p if p.starts_with("pid") => Err(format!(
                "'{p}': a PID's dose depends on its integral term, not on the state features, so it cannot be judged offline; judge the recorded doses with 'data'"
            )),
            p => match p.strip_prefix("checkpoint:") {
                Some(dir) if !dir.is_empty() => Ok(Self::Checkpoint(PathBuf::from(dir))),
                _ => Err(format!("unknown policy '{p}': use data, basal or checkpoint:DIR")),
            },
        }
    }
}

impl OfflinePolicy {
    /// The name in tables.
    pub fn name(&self) -> String {
        match self {
            Self::Data => "data (recorded doses)".into(),
            Self::Basal => "basal".into(),
            Self::Checkpoint(d) => format!("checkpoint:{}", d.display()),
        }
    }
}

/// How the judge runs.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineConfig {
    /// Fraction of the rows (whole episodes from the end) held out for judging.
    pub holdout_fraction: f64,
    /// Discount of the fitted Q.
    pub gamma: f64,
    /// Passes over the held-out rows.
    pub epochs: usize,
    /// Seed of the critic's initialisation and the batches.
    pub seed: u64,
    /// Hidden layers of the fitted Q (TD3+BC's critics': 2 × 256).
    pub hidden: Vec<usize>,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self { holdout_fraction: 0.25, gamma: 0.99, epochs: 100, seed: 0, hidden: Td3BcConfig::default().hidden }
    }
}

impl OfflineConfig {
    /// A discount in (0, 1), a held-out fraction in (0, 1), at least one pass.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            bail!("the offline judge's discount is {}; it lies between 0 and 1 (exclusive)", self.gamma);
        }
        check_holdout(self.holdout_fraction)?;
        if self.epochs == 0 {
            bail!("the offline judge needs at least one pass over the held-out rows");
        }
        Ok(())
    }
}

/// One policy's judgement.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Judgement {
    /// Policy.
    pub policy: String,
    /// Fitted-Q estimate of the 10-day return.
    pub fqe_return_10d: f64,
    /// The plain average of the held-out rewards × 4,800 (the recorded doses only).
    pub monte_carlo_return_10d: Option<f64>,
    /// Mean dose over the held-out states, U/min (the recorded doses' for `data`).
    pub mean_dose_u_per_min: f64,
    /// Largest dose, U/min.
    pub max_dose_u_per_min: f64,
    /// Doses at the action range's top, %.
    pub at_max_pct: f64,
    /// |π(s) − π_priori(s)| in units of the scheduled basal: median, 95th percentile, max.
    pub departure_from_prior_basals: Option<[f64; 3]>,
}

fn check_holdout(fraction: f64) -> anyhow::Result<()> {
    if !(fraction > 0.0 && fraction < 1.0) {
        bail!("--holdout {fraction}: the held-out fraction is between 0 and 1");
    }
    Ok(())
}

/// The first held-out row: whole episodes from the end, at least `fraction` of the rows,
/// at least one episode, and at least one episode left to learn from.
pub fn holdout_start(t: &Transitions, fraction: f64) -> anyhow::Result<usize> {
    check_holdout(fraction)?;
    let want = (t.len() as f64 * fraction).ceil() as usize;
    let mut start = t.len();
    while start > 0 && t.len() - start < want {
        let e = t.episode[start - 1];
        while start > 0 && t.episode[start - 1] == e {
            start -= 1;
        }
    }
    if start == 0 {
        bail!(
            "{}: holding out {:.0} % of the rows leaves no earlier episode to learn from ({} episodes); hold out less or bring more records",
            t.file.display(),
            fraction * 100.0,
            t.episode.last().map_or(0, |e| e + 1)
        );
    }
    Ok(start)
}

fn as_f64(s: &[f32; N_FEATURES]) -> [f64; N_FEATURES] {
    s.map(f64::from)
}

/// The doses of `policy` at `states`, U/min; `basal` is the scheduled basal at each state.
fn doses(policy: &OfflinePolicy, actor: Option<&Checkpoint>, basal: &[f64], states: &[[f32; N_FEATURES]]) -> Vec<f64> {
    match (policy, actor) {
        (OfflinePolicy::Basal, _) => basal.to_vec(),
        (OfflinePolicy::Checkpoint(_), Some(c)) => states.iter().map(|s| c.act_u_per_min(&as_f64(s))).collect(),
        _ => unreachable!("the data's doses are the recorded actions"),
    }
}

/// The scheduled basal at each state of `hold` and at each of its next states (3 minutes
/// later), U/min: a records dataset's schedule at the rows' times, else the constant basal.
fn scheduled_basal(data: &PatientData, hold: &Transitions) -> (Vec<f64>, Vec<f64>) {
    match (&data.basal_schedule, hold.state_time_utc_ms.is_empty()) {
        (Some(schedule), false) => {
            let step_ms = i64::from(sim_server::config::STEP_MINUTES) * 60_000;
            hold.state_time_utc_ms.iter().map(|&ms| (schedule.at(ms), schedule.at(ms + step_ms))).unzip()
        }
        _ => (vec![data.basal_u_per_min; hold.len()], vec![data.basal_u_per_min; hold.len()]),
    }
}

/// Judges `policies` on the held-out rows of `data` with per-row `rewards` (the Magni
/// reward, or a reward model's labels); the data's scheduled basal (a records dataset's
/// schedule at each row's time) is the basal policy's dose and the unit of the departure,
/// `prior` π_priori's checkpoint.
pub fn judge(
    data: &PatientData,
    rewards: &[f32],
    policies: &[OfflinePolicy],
    prior: Option<&Path>,
    config: &OfflineConfig,
) -> anyhow::Result<Vec<Judgement>> {
    let t = &data.transitions;
    config.validate()?;
    if rewards.len() != t.len() {
        bail!("{} rewards for {} rows", rewards.len(), t.len());
    }
    let h0 = holdout_start(t, config.holdout_fraction)?;
    let hold = t.rows(h0..t.len());
    let hold_rewards = &rewards[h0..];
    let (basal_at_state, basal_at_next) = scheduled_basal(data, &hold);
    let scale = (hold_rewards.iter().map(|r| f64::from(r.abs())).sum::<f64>() / hold_rewards.len() as f64).max(1e-9);
    let norm = fit(&hold.state);
    let returns = ReturnSpec { n_step: 1, gamma: config.gamma, reward_scale: scale, norm: RewardNorm::None };
    let replay = Replay::build(&hold, hold_rewards, &norm, data.action, returns);
    let load = |dir: &Path| -> anyhow::Result<Checkpoint> {
        let c = Checkpoint::load(dir).with_context(|| format!("loading the policy {}", dir.display()))?;
        c.check_matches(dir, "policy", &t.patient, data.action.max_u_per_min)?;
        Ok(c)
    };
    let prior = prior.map(load).transpose()?;
    let normalized = |a: f64| data.action.normalize(a) as f32;
    // each policy's fitted Q is its own seeded regression: run side by side on the cores,
    // the same numbers whatever their count
    policies
        .par_iter()
        .map(|policy| -> anyhow::Result<Judgement> {
            let actor = match policy {
                OfflinePolicy::Checkpoint(dir) => Some(load(dir)?),
                _ => None,
            };
            let (at_state, at_next) = policy_actions(policy, actor.as_ref(), &hold, &basal_at_state, &basal_at_next);
            let boot: Vec<f32> = at_next.iter().map(|&a| normalized(a)).collect();
            let acts: Vec<f32> = at_state.iter().map(|&a| normalized(a)).collect();
            let mean_q = fqe_mean_q(config, &replay, &hold, &norm, &boot, &acts);
            let fqe_return_10d = mean_q * scale * (1.0 - config.gamma) * STEPS_10_DAYS;
            let monte_carlo_return_10d = matches!(policy, OfflinePolicy::Data)
                .then(|| hold_rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / hold.len() as f64 * STEPS_10_DAYS);
            let max = data.action.max_u_per_min;
            let departure = match (&prior, policy) {
                (Some(p), OfflinePolicy::Checkpoint(_) | OfflinePolicy::Basal) if data.basal_u_per_min > 0.0 => {
                    Some(departure_from_prior(p, &hold, &at_state, &basal_at_state, data.basal_u_per_min))
                }
                _ => None,
            };
            Ok(Judgement {
                policy: policy.name(),
                fqe_return_10d,
                monte_carlo_return_10d,
                mean_dose_u_per_min: at_state.iter().sum::<f64>() / at_state.len() as f64,
                max_dose_u_per_min: at_state.iter().copied().fold(0.0, f64::max),
                at_max_pct: 100.0 * at_state.iter().filter(|&&a| a >= max * (1.0 - 1e-9)).count() as f64
                    / at_state.len() as f64,
                departure_from_prior_basals: departure,
            })
        })
        .collect()
}

/// π's dose at each held-out state and at each bootstrap state (n = 1: the row's next
/// state), U/min: the recorded doses with SARSA's next recorded dose (the row's own at an
/// episode's end), or the policy's.
fn policy_actions(
    policy: &OfflinePolicy,
    actor: Option<&Checkpoint>,
    hold: &Transitions,
    basal_at_state: &[f64],
    basal_at_next: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    match policy {
        OfflinePolicy::Data => {
            let a: Vec<f64> = hold.action.iter().map(|&a| f64::from(a)).collect();
            let next = (0..hold.len())
                .map(|i| if i + 1 < hold.len() && hold.episode[i + 1] == hold.episode[i] { a[i + 1] } else { a[i] })
                .collect();
            (a, next)
        }
        _ => (doses(policy, actor, basal_at_state, &hold.state), doses(policy, actor, basal_at_next, &hold.next_state)),
    }
}

/// The mean over the held-out states of a policy's fitted Q: FQE's seeded regression on
/// `replay` bootstrapped at the policy's next doses `boot`, read at its doses `acts`
/// (both normalised).
fn fqe_mean_q(
    config: &OfflineConfig,
    replay: &Replay,
    hold: &Transitions,
    norm: &Normalization,
    boot: &[f32],
    acts: &[f32],
) -> f64 {
    let td3 = Td3BcConfig { tau: FQE_TAU, hidden: config.hidden.clone(), ..Td3BcConfig::default() };
    let mut fqe = Fqe::new(&td3, config.seed);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0f9e);
    let batch = td3.batch_size;
    let updates = (config.epochs * hold.len()).div_ceil(batch).max(min_updates(config.gamma));
    for _ in 0..updates {
        let idx: Vec<usize> = (0..batch).map(|_| rng.random_range(0..hold.len())).collect();
        let b = replay.batch(&idx);
        let pb: Vec<f32> = idx.iter().map(|&i| boot[i]).collect();
        fqe.update(&b, &pb);
    }
    let states: Vec<f32> = hold.state.iter().flat_map(|s| norm.apply(s)).collect();
    let q = fqe.q(&states, acts);
    q.iter().map(|&v| f64::from(v)).sum::<f64>() / q.len() as f64
}

/// How far doses `at_state` depart from π_priori's (`prior`) over the held-out states, in
/// units of the basal scheduled then (the daily mean `mean_basal` where it is 0): the
/// median, the 95th percentile and the largest.
fn departure_from_prior(
    prior: &Checkpoint,
    hold: &Transitions,
    at_state: &[f64],
    basal_at_state: &[f64],
    mean_basal: f64,
) -> [f64; 3] {
    let unit = |b: f64| if b > 0.0 { b } else { mean_basal };
    let mut d: Vec<f64> = hold
        .state
        .iter()
        .zip(at_state)
        .zip(basal_at_state)
        .map(|((s, a), &b)| (a - prior.act_u_per_min(&as_f64(s))).abs() / unit(b))
        .collect();
    d.sort_by(f64::total_cmp);
    let at = |q: f64| d[((d.len() - 1) as f64 * q).round() as usize];
    [at(0.5), at(0.95), d[d.len() - 1]]
}

/// The judgements as a Markdown table.
pub fn markdown(judgements: &[Judgement], held_out_rows: usize, reward: &str) -> String {
    let mut s = format!(
        "Judged offline on the last {held_out_rows} transitions (reward: {reward}); 10-day returns: fitted Q (γ-discounted, read as the average reward per step × 4,800) and, for the recorded doses, their plain average.\n\n| policy | fitted-Q 10-day return | recorded (Monte Carlo) | mean dose U/min | max dose U/min | at max % | departure from π_priori (basals: median / 95 % / max) |\n|---|---|---|---|---|---|---|\n"
    );
    for j in judgements {
        let mc = j.monte_carlo_return_10d.map_or(String::new(), |v| format!("{v:.0}"));
        let dep =
            j.departure_from_prior_basals.map_or(String::new(), |d| format!("{:.2} / {:.2} / {:.2}", d[0], d[1], d[2]));
        s.push_str(&format!(
            "| {} | {:.0} | {mc} | {:.4} | {:.4} | {:.1} | {dep} |\n",
            j.policy, j.fqe_return_10d, j.mean_dose_u_per_min, j.max_dose_u_per_min, j.at_max_pct
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use controller::checkpoint::ActionRange;

    /// Two episodes of a made-up patient whose every step earns −10: every policy's 10-day
    /// return is −48,000, which fitted Q must find, and the recorded doses' plain average is.
    #[test]
    fn a_constant_reward_gives_every_policy_its_return() {
        let n = 400;
        let mut t = Transitions { patient: "me".into(), ..Default::default() };
        for i in 0..n {
            let x = (i as f32 * 0.37).sin();
            let mut s = [0.0f32; N_FEATURES];
            for (k, v) in s.iter_mut().enumerate() {
                *v = 100.0 + 20.0 * x * (k as f32 + 1.0).sqrt();
            }
            t.episode.push(u32::from(i >= n / 2));
            t.step.push((i % (n / 2)) as u32);
            t.state.push(s);
            t.next_state.push(s.map(|v| v + 1.0));
            t.action.push(0.01 + 0.005 * x);
            t.reward.push(-10.0);
            t.terminated.push(false);
            t.truncated.push(i + 1 == n / 2 || i + 1 == n);
            t.cgm_mg_dl.push(s[0]);
            t.carbs_g.push(0.0);
            t.bolus_u.push(0.0);
        }
        assert_eq!(holdout_start(&t, 0.25).expect("split"), n / 2, "whole episodes from the end");
        let data = PatientData {
            action: ActionRange { min_u_per_min: 0.0, max_u_per_min: 0.1 },
            basal_u_per_min: 0.01,
            basal_schedule: None,
            data_seed: 0,
            sim: sim_server::SimConfig::default(),
            dir: PathBuf::from("."),
            transitions: t,
        };
        let config = OfflineConfig { holdout_fraction: 0.25, gamma: 0.9, epochs: 300, seed: 1, hidden: vec![32, 32] };
        let rewards = data.transitions.reward.clone();
        let j = judge(&data, &rewards, &[OfflinePolicy::Data, OfflinePolicy::Basal], None, &config).expect("judge");
        assert_eq!(j[0].monte_carlo_return_10d, Some(-48_000.0));
        for x in &j {
            assert!((x.fqe_return_10d + 48_000.0).abs() < 0.1 * 48_000.0, "{x:?}");
        }
        assert!((j[1].mean_dose_u_per_min - 0.01).abs() < 1e-12 && j[1].at_max_pct == 0.0);
        assert!("pid".parse::<OfflinePolicy>().expect_err("pid").contains("integral"));
        let e = holdout_start(&data.transitions, 0.9).expect_err("nothing left").to_string();
        assert!(e.contains("no earlier episode"), "{e}");
        // a records dataset's basal policy follows the schedule at each row's time, and at
        // each next state's (3 minutes on): here a change to 0.03 at row 300's time
        let mut records = data;
        let t0 = 1_700_000_000_000_i64;
        records.transitions.state_time_utc_ms = (0..n as i64).map(|i| t0 + i * 180_000).collect();
        let change = t0 + 300 * 180_000;
        records.basal_schedule =
            Some(crate::data::dataset::BasalSchedule::new(vec![(t0, 0.01), (change, 0.03)]).expect("schedule"));
        let hold = records.transitions.rows(n / 2..n);
        let (at_state, at_next) = scheduled_basal(&records, &hold);
        assert_eq!((at_state[99], at_state[100], at_next[98], at_next[99]), (0.01, 0.03, 0.01, 0.03));
        let b = doses(&OfflinePolicy::Basal, None, &at_state, &hold.state);
        assert!((b.iter().sum::<f64>() / b.len() as f64 - 0.02).abs() < 1e-12);
        records.transitions.state_time_utc_ms.clear();
        let hold = records.transitions.rows(n / 2..n);
        assert_eq!(scheduled_basal(&records, &hold).0, vec![0.01; n / 2], "no times: the constant basal");
    }
}

//! Which way a slider moves the dose, and what pulls it there (`trainer direction`): over a
//! dataset's states, per band of the CGM, the slider's mean signed departure from π_priori
//! at each λ, the slope of its critic Q₁ in the dose at the slider's own action (the
//! direction the actor step follows, docs/decisions/0033-the-slider.md) and, given the
//! reward model the critics learnt from, that model's slope in the dose at the recorded
//! doses. A preference of the glucose alone (a BG target, TIR, TBR, CoV) labels the reward
//! of a state, so the dose can act on it only through the glucose that follows; a reward
//! model whose output moves with the dose has learnt the demonstrator's dosing as a proxy
//! for the glucose, and the critics inherit it as a pull on the dose.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::bail;
use controller::checkpoint::Checkpoint;
use rayon::prelude::*;
use sim_server::controller::N_FEATURES;

use crate::data::PatientData;
use crate::evaluate::critics::SLOPE_STEP;
use crate::learn::checkpoint_io::load_critics;
use crate::learn::fast::mlp::{Activations, Mlp};
use crate::learn::reward_model::RewardModel;

/// The CGM bands (mg/dL, lower bound inclusive) the states are grouped by.
pub const BANDS: [(f64, f64); 5] =
    [(0.0, 100.0), (100.0, 140.0), (140.0, 180.0), (180.0, 250.0), (250.0, f64::INFINITY)];

/// Rows per forward pass of the critic.
const CHUNK: usize = 8192;

/// One band of states at one λ.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BandAtLambda {
    /// The band's lower and upper CGM bounds, mg/dL.
    pub band: (f64, f64),
    /// λ.
    pub lambda: f64,
    /// States in the band.
    pub states: usize,
    /// mean (π − π_priori), normalised action units (1 unit: half the action range).
    pub departure: f64,
    /// Share of the band's states where the slider gives more insulin than π_priori.
    pub more_insulin: f64,
    /// mean ∂Q₁/∂a at the slider's action, per normalised action unit.
    pub critic_slope: f64,
    /// Share of the band's states where ∂Q₁/∂a > 0 (the actor is pulled to more insulin).
    pub critic_slope_positive: f64,
    /// Share of the band's states where the twin critics' slopes ∂Q₁/∂a and ∂Q₂/∂a have
    /// one sign (the critics agree which way the dose helps).
    pub critics_agree: f64,
    /// mean ∂r̂/∂a of the reward model at the recorded doses (when one was given).
    pub reward_slope: Option<f64>,
    /// Share of the band's states where ∂r̂/∂a > 0.
    pub reward_slope_positive: Option<f64>,
}

/// Per state: (CGM, departure, Q₁'s slope, Q₂'s slope) at one λ.
fn per_state(c: &Checkpoint, critics: &[Mlp; 2], d: &PatientData, lambda: f64) -> Vec<(f64, f64, f64, f64)> {
    let range = c.meta.action;
    let (policy, prior) = (c.at_lambda_unchecked(lambda), c.at_lambda_unchecked(0.0));
    let lambda_input = c.meta.slider.as_ref().map(|s| s.lambda_input(lambda));
    let reads_lambda = critics[0].inputs() == N_FEATURES + 2;
    let rows: Vec<(f64, f64, [f32; N_FEATURES])> = d
        .transitions
        .state
        .par_iter()
        .map(|s| {
            let s64 = s.map(f64::from);
            let a = range.normalize(policy.act_u_per_min(&s64));
            (a, a - range.normalize(prior.act_u_per_min(&s64)), c.meta.normalization.apply(s))
        })
        .collect();
    let slopes_of = |q: &Mlp| -> Vec<f64> {
        rows.par_chunks(CHUNK)
            .flat_map_iter(|chunk| {
                let q_at = |shift: f32| {
                    let mut x = Vec::with_capacity(chunk.len() * (N_FEATURES + 2));
                    for (a, _, s) in chunk {
                        x.extend_from_slice(s);
                        x.push(*a as f32 + shift);
                        if reads_lambda {
                            x.push(lambda_input.unwrap_or(0.0));
                        }
                    }
                    let mut acts = Activations::default();
                    q.forward(&x, chunk.len(), &mut acts);
                    acts.output().to_vec()
                };
                let (up, down) = (q_at(SLOPE_STEP), q_at(-SLOPE_STEP));
                let h = 2.0 * f64::from(SLOPE_STEP);
                up.into_iter().zip(down).map(move |(u, d)| f64::from(u - d) / h).collect::<Vec<_>>()
            })
            .collect()
    };
    let (g1, g2) = (slopes_of(&critics[0]), slopes_of(&critics[1]));
    (0..rows.len()).map(|i| (f64::from(d.transitions.state[i][0]), rows[i].1, g1[i], g2[i])).collect()
}

/// The slider checkpoint in `dir` over the states of `d`, at each of `lambdas`, per CGM
/// band; with the reward model in `reward_dir` its slope beside.
pub fn direction(
    dir: &Path,
    d: &PatientData,
    lambdas: &[f64],
    reward_dir: Option<&Path>,
) -> anyhow::Result<Vec<BandAtLambda>> {
    let c = Checkpoint::load(dir)?;
    c.check_matches(
        dir,
        &format!("the dataset {}", d.transitions.file.display()),
        &d.transitions.patient,
        d.action.max_u_per_min,
    )?;
    if c.meta.slider.is_none() {
        bail!(
            "{} is not a slider policy (no λ-conditioned actor); `trainer departure` measures a paper-method policy",
            dir.display()
        );
    }
    let (q1, q2) = load_critics(&c, dir)?;
    let critics = [Mlp { layers: q1 }, Mlp { layers: q2 }];
    let reward_slopes = match reward_dir {
        Some(r) => {
            let model = RewardModel::load(r)?;
            if model.meta.patient != d.transitions.patient {
                bail!(
                    "the reward model {} was trained for {}, the dataset is {}'s; give this patient's reward model",
                    r.display(),
                    model.meta.patient,
                    d.transitions.patient
                );
            }
            Some(model.dose_slopes(&d.transitions, SLOPE_STEP))
        }
        None => None,
    };
    let mut out = Vec::new();
    for &lambda in lambdas {
        out.extend(summarise(lambda, &per_state(&c, &critics, d, lambda), reward_slopes.as_deref()));
    }
    Ok(out)
}

/// Per CGM band, the states' (CGM, departure, ∂Q₁/∂a, ∂Q₂/∂a) at `lambda`, with the reward
/// model's slope per state beside where given.
fn summarise(lambda: f64, states: &[(f64, f64, f64, f64)], reward_slopes: Option<&[f32]>) -> Vec<BandAtLambda> {
    BANDS
        .iter()
        .map(|&band| {
            let inside: Vec<usize> =
                (0..states.len()).filter(|&i| states[i].0 >= band.0 && states[i].0 < band.1).collect();
            let n = inside.len().max(1) as f64;
            let mean = |f: &dyn Fn(usize) -> f64| inside.iter().map(|&i| f(i)).sum::<f64>() / n;
            let share = |f: &dyn Fn(usize) -> bool| inside.iter().filter(|&&i| f(i)).count() as f64 / n;
            let (reward_slope, reward_slope_positive) = match reward_slopes {
                Some(r) => (Some(mean(&|i| f64::from(r[i]))), Some(share(&|i| r[i] > 0.0))),
                None => (None, None),
            };
            BandAtLambda {
                band,
                lambda,
                states: inside.len(),
                departure: mean(&|i| states[i].1),
                more_insulin: share(&|i| states[i].1 > 1e-6),
                critic_slope: mean(&|i| states[i].2),
                critic_slope_positive: share(&|i| states[i].2 > 0.0),
                critics_agree: share(&|i| states[i].2 * states[i].3 > 0.0),
                reward_slope,
                reward_slope_positive,
            }
        })
        .collect()
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[BandAtLambda]) -> String {
    let mut s = String::from(
        "| CGM band (mg/dL) | λ | states | mean π − π_priori (units) | more insulin (% of states) | mean ∂Q₁/∂a | ∂Q₁/∂a > 0 (%) | critics agree (%) | mean ∂r̂/∂a | ∂r̂/∂a > 0 (%) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt =
        |v: Option<f64>, scale: f64, digits: usize| v.map_or("—".into(), |v| format!("{:.*}", digits, v * scale));
    for r in rows {
        let band =
            if r.band.1.is_finite() { format!("{}–{}", r.band.0, r.band.1) } else { format!("≥ {}", r.band.0) };
        let _ = writeln!(
            s,
            "| {band} | {} | {} | {:+.4} | {:.1} | {:+.5} | {:.1} | {:.1} | {} | {} |",
            r.lambda,
            r.states,
            r.departure,
            100.0 * r.more_insulin,
            r.critic_slope,
            100.0 * r.critic_slope_positive,
            100.0 * r.critics_agree,
            opt(r.reward_slope, 1.0, 5),
            opt(r.reward_slope_positive, 100.0, 1),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each state lands in its own band (lower bound inclusive), and the shares and means
    /// are over the band's states only; an empty band reports zeros, not NaN.
    #[test]
    fn states_are_summarised_per_cgm_band() {
        let states = [
            (80.0, -0.1, 0.5, -0.5), // below 100: less insulin, critics disagree
            (99.9, 0.0, -0.2, -0.4), // below 100: at π_priori, critics agree
            (100.0, 0.2, 1.0, 2.0),  // 100–140: more insulin, agree
            (300.0, 0.4, -1.0, 1.0), // ≥ 250: more insulin, disagree
        ];
        let reward = [0.1f32, -0.3, 0.2, 0.0];
        let rows = summarise(2.5, &states, Some(&reward));
        assert_eq!(rows.len(), BANDS.len());
        assert!(rows.iter().all(|r| r.lambda == 2.5));
        let counts: Vec<usize> = rows.iter().map(|r| r.states).collect();
        assert_eq!(counts, [2, 1, 0, 0, 1]);
        let low = &rows[0];
        assert!((low.departure - -0.05).abs() < 1e-12);
        assert_eq!((low.more_insulin, low.critic_slope_positive, low.critics_agree), (0.0, 0.5, 0.5));
        assert!((low.critic_slope - 0.15).abs() < 1e-12);
        assert!((low.reward_slope.expect("given") - -0.1).abs() < 1e-6);
        assert_eq!(low.reward_slope_positive, Some(0.5));
        assert_eq!((rows[1].more_insulin, rows[1].critics_agree), (1.0, 1.0));
        let empty = &rows[2];
        assert_eq!((empty.departure, empty.more_insulin, empty.critics_agree), (0.0, 0.0, 0.0));
        assert_eq!((rows[4].more_insulin, rows[4].critics_agree), (1.0, 0.0));
        assert!(summarise(1.0, &states, None).iter().all(|r| r.reward_slope.is_none()));
        let table = markdown(&rows);
        assert!(table.contains("| 0–100 | 2.5 | 2 | -0.0500 |"), "{table}");
        assert!(table.contains("| ≥ 250 |"));
    }
}

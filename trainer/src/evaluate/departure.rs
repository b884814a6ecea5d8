//! How far a tuned policy departs from π_priori over a dataset's states (`trainer
//! departure`): mean and largest |π(s) − π_priori(s)| in normalised action units (one unit
//! is half the action range), and the mean signed departure in U/min. The measure of what
//! a λ does (the slider issue's item 1): a slider policy at each λ asked against its own
//! π_priori, a paper-method policy at its own λ against the π_priori given.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use controller::checkpoint::Checkpoint;
use rayon::prelude::*;

use crate::data::PatientData;

/// One policy's departure.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Departure {
    /// The checkpoint's folder.
    pub checkpoint: PathBuf,
    /// The λ it was measured at.
    pub lambda: f64,
    /// Whether it is a slider policy.
    pub slider: bool,
    /// States read.
    pub rows: usize,
    /// mean |π − π_priori|, normalised action units.
    pub mean_abs: f64,
    /// max |π − π_priori|, normalised action units.
    pub max_abs: f64,
    /// mean (π − π_priori), U/min.
    pub mean_u_per_min: f64,
}

/// The departure of `policy` from `prior` over the states of `d`.
pub fn departure(policy: &Checkpoint, prior: &Checkpoint, d: &PatientData) -> (f64, f64, f64) {
    let range = policy.meta.action;
    let gaps: Vec<f64> = d
        .transitions
        .state
        .par_iter()
        .map(|s| {
            let s = s.map(f64::from);
            policy.act_u_per_min(&s) - prior.act_u_per_min(&s)
        })
        .collect();
    let unit = (range.max_u_per_min - range.min_u_per_min) / 2.0;
    let n = gaps.len().max(1) as f64;
    let mean_abs = gaps.iter().map(|g| g.abs() / unit).sum::<f64>() / n;
    let max_abs = gaps.iter().map(|g| g.abs() / unit).fold(0.0, f64::max);
    (mean_abs, max_abs, gaps.iter().sum::<f64>() / n)
}

/// [`Departure`] of each checkpoint: a slider policy at each of `lambdas` against its own
/// π_priori, any other against the π_priori in `prior_dir`.
pub fn departures(
    d: &PatientData,
    prior_dir: &Path,
    checkpoints: &[PathBuf],
    lambdas: &[f64],
) -> anyhow::Result<Vec<Departure>> {
    let prior = Checkpoint::load(prior_dir)?;
    let mut out = Vec::new();
    for dir in checkpoints {
        let c = Checkpoint::load(dir)?;
        let what = format!("the dataset {}", d.transitions.file.display());
        c.check_matches(dir, &what, &d.transitions.patient, d.action.max_u_per_min)?;
        let row = |policy: &Checkpoint, anchor: &Checkpoint, lambda: f64, slider: bool| {
            let (mean_abs, max_abs, mean_u_per_min) = departure(policy, anchor, d);
            let rows = d.transitions.len();
            Departure { checkpoint: dir.clone(), lambda, slider, rows, mean_abs, max_abs, mean_u_per_min }
        };
        if c.meta.slider.is_some() {
            let anchor = c.at_lambda_unchecked(0.0);
            for &lambda in lambdas {
                out.push(row(&c.at_lambda_unchecked(lambda), &anchor, lambda, true));
            }
        } else {
            out.push(row(&c, &prior, c.meta.lambda, false));
        }
    }
    Ok(out)
}

/// The departures as a Markdown table.
pub fn markdown(rows: &[Departure]) -> String {
    let mut s = String::from(
        "| checkpoint | λ | slider | states | mean \\|π − π_priori\\| (units) | max (units) | mean π − π_priori (U/min) |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.4} | {:.4} | {:+.5} |",
            r.checkpoint.display(),
            r.lambda,
            if r.slider { "yes" } else { "no" },
            r.rows,
            r.mean_abs,
            r.max_abs,
            r.mean_u_per_min
        );
    }
    s
}

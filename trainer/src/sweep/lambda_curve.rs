//! `trainer lambda-curve`: a slider policy's outcome along λ, and its safe range. One
//! λ-conditioned checkpoint is evaluated in closed loop (SPEC §7, common random numbers) at
//! evenly spaced λ over its tuned range, beside the PID at the setting the preference
//! matches; the slider's safe range is the λ from 0 up to the last grid point before the
//! first one that fails an episode, has a higher TBR than both the PID there and π_priori
//! (λ = 0), or a worse median episode reward (−Σ Magni risk, the paper's safety measure)
//! than both of them. The range is written into the checkpoint, so the controller serves
//! nothing beyond it. Out: `curve.csv`, `curve.md` and four PNGs (mean CGM, TIR, TBR,
//! reward against λ) in the output folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use controller::checkpoint::{Checkpoint, CRITIC_FILE};
use sim_server::{Catalog, SimConfig};

use crate::evaluate::{evaluate, summarize, EvalPolicy, PolicySummary};
use crate::sweep::plots::{against, Curve};

/// What one curve measures.
#[derive(Debug, Clone)]
pub struct LambdaCurveRequest {
    /// The slider checkpoint (its safe range is written back into it).
    pub policy_dir: PathBuf,
    /// Points on the curve, λ = 0 and λ_max included (≥ 2).
    pub points: usize,
    /// The simulation config of the patient's data.
    pub sim: SimConfig,
    /// Evaluation seed (disjoint from the data's).
    pub eval_seed: u64,
    /// Episodes per point.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
    /// The PID's target at the setting the preference matches (a BG target's own; the
    /// demonstrator's for other preferences), mg/dL.
    pub pid_target_mg_dl: f64,
    /// Where the table and figures go.
    pub out: PathBuf,
}

/// One point of the curve.
#[derive(Debug, Clone)]
pub struct CurvePoint {
    /// λ.
    pub lambda: f64,
    /// Its closed-loop summary.
    pub summary: PolicySummary,
    /// Within the safe range.
    pub safe: bool,
}

/// The curve and its safe range.
#[derive(Debug, Clone)]
pub struct LambdaCurve {
    /// Patient.
    pub patient: String,
    /// The points, by λ.
    pub points: Vec<CurvePoint>,
    /// The PID at the matching setting.
    pub pid: PolicySummary,
    /// The PID's target, mg/dL.
    pub pid_target_mg_dl: f64,
    /// The largest λ of the safe range.
    pub safe_lambda_max: f64,
    /// What the safe range allows.
    pub limits: SafeLimits,
    /// Seconds the evaluations took.
    pub wall_s: f64,
}

/// What a point of the safe range may not pass: the worse of the PID's (at the matching
/// setting) and π_priori's TBR, but never the 2019 consensus's 4 % (a PID that buys its
/// target with more hypoglycaemia does not license it), and the worse of their median
/// episode rewards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeLimits {
    /// Highest median TBR, %.
    pub tbr_pct: f64,
    /// Lowest median episode reward.
    pub reward: f64,
}

impl SafeLimits {
    /// The limits the PID and π_priori set.
    pub fn of(pid: &PolicySummary, prior: &PolicySummary) -> Self {
        Self {
            tbr_pct: pid.metrics.tbr_pct.max(prior.metrics.tbr_pct).min(crate::evaluate::report::TBR_LIMIT_PCT),
            reward: pid.reward_median.min(prior.reward_median),
        }
    }

    /// Whether a point stays within them (and failed no episode).
    pub fn allow(&self, s: &PolicySummary) -> bool {
        s.failures == 0 && s.metrics.tbr_pct <= self.tbr_pct + 1e-9 && s.reward_median >= self.reward
    }
}

/// The safe range's end: the last λ before the first point `limits` refuse (points in λ
/// order; the first is λ = 0, which stays served even if refused: π_priori is the anchor).
pub fn safe_range_end(points: &[(f64, &PolicySummary)], limits: SafeLimits) -> f64 {
    let mut end = 0.0;
    for &(lambda, s) in points {
        if !limits.allow(s) {
            break;
        }
        end = lambda;
    }
    end
}

/// Evaluates the curve, finds the safe range, writes it into the checkpoint and writes the
/// report files.
pub fn run(catalog: &Catalog, req: &LambdaCurveRequest) -> anyhow::Result<LambdaCurve> {
    if req.points < 2 {
        bail!("--points {}: a curve needs at least 2 points (λ = 0 and the largest)", req.points);
    }
    let dir = &req.policy_dir;
    let checkpoint = Checkpoint::load(dir)?;
    let Some(slider) = checkpoint.meta.slider.clone() else {
        bail!("{}: not a slider policy (no `slider` in checkpoint.json); tune it with the slider (the default `tuning`) to get a λ-curve", dir.display());
    };
    let patient = checkpoint.meta.patient.clone();
    let lambdas: Vec<f64> = (0..req.points).map(|k| slider.lambda_max * k as f64 / (req.points - 1) as f64).collect();
    let mut policies: Vec<EvalPolicy> = lambdas
        .iter()
        .map(|&lambda| EvalPolicy::Checkpoint {
            name: point_name(lambda),
            dir: dir.clone(),
            checkpoint: Arc::new(checkpoint.at_lambda_unchecked(lambda)),
        })
        .collect();
    policies.push(EvalPolicy::Pid { target_mg_dl: req.pid_target_mg_dl });
    let start = std::time::Instant::now();
    let results = evaluate(catalog, &req.sim, req.days, &patient, req.eval_seed, req.episodes, &policies)?;
    let wall_s = start.elapsed().as_secs_f64();
    let summaries = summarize(&results);
    let find =
        |name: &str| summaries.iter().find(|s| s.policy == name).cloned().context("a policy evaluated has a summary");
    let pid = find(&policies[lambdas.len()].name())?;
    let by_lambda: Vec<PolicySummary> = lambdas.iter().map(|&l| find(&point_name(l))).collect::<anyhow::Result<_>>()?;
    let limits = SafeLimits::of(&pid, &by_lambda[0]);
    let pairs: Vec<(f64, &PolicySummary)> = lambdas.iter().copied().zip(&by_lambda).collect();
    let safe_lambda_max = safe_range_end(&pairs, limits);
    let points = lambdas
        .iter()
        .zip(by_lambda)
        .map(|(&lambda, summary)| CurvePoint { lambda, summary, safe: lambda <= safe_lambda_max })
        .collect();
    let curve =
        LambdaCurve { patient, points, pid, pid_target_mg_dl: req.pid_target_mg_dl, safe_lambda_max, limits, wall_s };
    store_safe_range(dir, checkpoint, safe_lambda_max)?;
    write_report(&req.out, &curve, req)?;
    Ok(curve)
}

fn point_name(lambda: f64) -> String {
    format!("λ={lambda:.3}")
}

/// Writes the safe range into the checkpoint (its critics kept beside it).
fn store_safe_range(dir: &Path, mut checkpoint: Checkpoint, safe_lambda_max: f64) -> anyhow::Result<()> {
    if let Some(slider) = checkpoint.meta.slider.as_mut() {
        slider.safe_lambda_max = Some(safe_lambda_max);
    }
    let critics = dir.join(CRITIC_FILE);
    let extra = if critics.is_file() { Some(std::fs::read(&critics)?) } else { None };
    let files: Vec<(&str, &[u8])> = extra.iter().map(|b| (CRITIC_FILE, b.as_slice())).collect();
    checkpoint.save_with(dir, &files)?;
    Ok(())
}

/// The Markdown table of a curve.
pub fn markdown(curve: &LambdaCurve, req: &LambdaCurveRequest) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# λ-curve: {}, {} episodes of {} days on evaluation seed {}\n",
        curve.patient, req.episodes, req.days, req.eval_seed
    );
    let _ = writeln!(
        s,
        "Safe range: λ ∈ [0, {:.3}] (rule: every λ up to it has no failed episode, a median TBR ≤ {:.2} % and a median reward ≥ {:.0}, the worse of the PID's at {} mg/dL and π_priori's, the TBR at most 4 %). Medians over the episodes.\n",
        curve.safe_lambda_max, curve.limits.tbr_pct, curve.limits.reward, curve.pid_target_mg_dl
    );
    let _ =
        writeln!(s, "| policy | reward | mean CGM mg/dL | TIR % | TBR % | TAR % | mean basal U/min | failed | safe |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    let row = |s: &mut String, name: &str, p: &PolicySummary, safe: &str| {
        let m = &p.metrics;
        let _ = writeln!(
            s,
            "| {name} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.4} | {} of {} | {safe} |",
            p.reward_median,
            m.mean_cgm_mg_dl,
            m.tir_pct,
            m.tbr_pct,
            m.tar_pct,
            m.mean_basal_u_per_min,
            p.failures,
            p.episodes
        );
    };
    row(&mut s, &format!("PID at {} mg/dL", curve.pid_target_mg_dl), &curve.pid, "");
    for p in &curve.points {
        let name = if p.lambda == 0.0 { "λ = 0 (π_priori)".to_string() } else { format!("λ = {:.2}", p.lambda) };
        row(&mut s, &name, &p.summary, if p.safe { "yes" } else { "**no**" });
    }
    let _ = writeln!(s, "\n{} closed-loop evaluations in {:.1} s.", curve.points.len() + 1, curve.wall_s);
    s
}

/// One measure of a point's summary.
type Measure = fn(&PolicySummary) -> f64;

fn write_report(out: &Path, curve: &LambdaCurve, req: &LambdaCurveRequest) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "lambda",
        "safe",
        "reward_median",
        "failures",
        "episodes",
        "mean_cgm_mg_dl",
        "tir_pct",
        "tbr_pct",
        "tar_pct",
        "mean_basal_u_per_min",
    ])?;
    let cells = |lambda: String, safe: String, p: &PolicySummary| {
        let m = &p.metrics;
        vec![
            lambda,
            safe,
            p.reward_median.to_string(),
            p.failures.to_string(),
            p.episodes.to_string(),
            m.mean_cgm_mg_dl.to_string(),
            m.tir_pct.to_string(),
            m.tbr_pct.to_string(),
            m.tar_pct.to_string(),
            m.mean_basal_u_per_min.to_string(),
        ]
    };
    w.write_record(cells(format!("pid-{}", curve.pid_target_mg_dl), String::new(), &curve.pid))?;
    for p in &curve.points {
        w.write_record(cells(p.lambda.to_string(), p.safe.to_string(), &p.summary))?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("writing curve.csv: {e}"))?;
    sim_server::dataset::write_atomically(&out.join("curve.csv"), &bytes)?;
    sim_server::dataset::write_atomically(&out.join("curve.md"), markdown(curve, req).as_bytes())?;
    let figures: [(&str, &str, Measure); 4] = [
        ("mean-cgm", "mean CGM (mg/dL)", |p| p.metrics.mean_cgm_mg_dl),
        ("tir", "TIR 70–180 (%)", |p| p.metrics.tir_pct),
        ("tbr", "TBR < 70 (%)", |p| p.metrics.tbr_pct),
        ("reward", "median episode reward", |p| p.reward_median),
    ];
    for (file, what, value) in figures {
        let point = |p: &CurvePoint| (p.lambda, value(&p.summary), value(&p.summary), value(&p.summary));
        let curves = [
            Curve { name: "safe range".into(), points: curve.points.iter().filter(|p| p.safe).map(point).collect() },
            Curve { name: "beyond it".into(), points: curve.points.iter().filter(|p| !p.safe).map(point).collect() },
        ];
        let curves: Vec<Curve> = curves.into_iter().filter(|c| !c.points.is_empty()).collect();
        let title = format!("{}: {what} against λ", curve.patient);
        let pid = format!("PID at {} mg/dL", curve.pid_target_mg_dl);
        let path = out.join(format!("curve-{file}.png"));
        against(&path, &title, ("λ", what), &curves, Some((&pid, value(&curve.pid))), false)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::EpisodeMetrics;

    fn summary(failures: usize, tbr_pct: f64) -> PolicySummary {
        PolicySummary {
            policy: String::new(),
            episodes: 5,
            failures,
            reward_median: -100.0,
            reward_min: 0.0,
            reward_max: 0.0,
            metrics: EpisodeMetrics { tbr_pct, ..Default::default() },
            case: Default::default(),
        }
    }

    #[test]
    fn the_safe_range_stops_before_the_first_harmful_point() {
        let s = [summary(0, 0.5), summary(0, 1.0), summary(0, 2.5), summary(0, 0.2), summary(1, 0.0)];
        let points: Vec<(f64, &PolicySummary)> = [0.0, 1.0, 2.0, 3.0, 4.0].into_iter().zip(&s).collect();
        let limits = |tbr_pct: f64, reward: f64| SafeLimits { tbr_pct, reward };
        // TBR 2.5 % at λ = 2 passes the 2 % limit: the range ends at 1, though λ = 3 is fine again
        assert_eq!(safe_range_end(&points, limits(2.0, -200.0)), 1.0);
        assert_eq!(safe_range_end(&points, limits(3.0, -200.0)), 3.0, "a failed episode stops it at the point before");
        assert_eq!(safe_range_end(&points[..1], limits(0.0, 0.0)), 0.0, "λ = 0 is always the range's start");
        // a worse Magni reward than both the PID's and π_priori's stops it too
        let mut worse = s.clone();
        worse[2].reward_median = -300.0;
        let points: Vec<(f64, &PolicySummary)> = [0.0, 1.0, 2.0, 3.0, 4.0].into_iter().zip(&worse).collect();
        assert_eq!(safe_range_end(&points, limits(3.0, -200.0)), 1.0);
        // the limits are the worse of the PID's and π_priori's, the TBR at most 4 %
        let (mut pid, prior) = (summary(0, 1.4), summary(0, 0.0));
        pid.reward_median = -250.0;
        assert_eq!(SafeLimits::of(&pid, &prior), limits(1.4, -250.0));
        assert_eq!(SafeLimits::of(&summary(0, 10.2), &prior).tbr_pct, 4.0, "a PID at TBR 10.2 % does not license it");
    }
}

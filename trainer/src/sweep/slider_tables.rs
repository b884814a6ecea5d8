//! The BG-target table of a slider sweep (each trial group one λ-conditioned actor, its λ
//! grid points on one curve), by a rule fixed before the run: per patient and seed, the
//! slider's safe range is found on the curve as `trainer lambda-curve` finds it
//! ([`crate::sweep::lambda_curve::safe_range_end`], against the PID at the target and
//! π_priori), and the chosen λ is the smallest in the safe range whose mean CGM is within
//! ±5 mg/dL of the PID's at the target (otherwise the safe point closest to it). A target
//! is achieved when the median over patients and seeds of the chosen points' mean CGM is
//! within ±5 mg/dL of the PID's median and no chosen point fails an episode.
//! The common goals ([`goals_table`]) and the case studies ([`case_tables`]) on the
//! slider follow their sweep files' rules in the same way.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::evaluate::median;
use crate::evaluate::PolicySummary;
use crate::sweep::lambda_curve::{safe_range_end, SafeLimits};
use crate::sweep::paper;
use crate::sweep::plots::{against, Curve};
use crate::sweep::results::ResultRow;

/// ±mg/dL of the PID's mean CGM that achieve a target (the paper's criterion).
const ACHIEVED_MG_DL: f64 = 5.0;

/// Whether rows come from slider tunings.
pub fn is_slider(rows: &[ResultRow]) -> bool {
    rows.iter().any(|r| r.trial.lambda().is_some() && r.trial.train.slider.is_some())
}

/// One patient and seed's pick on its curve.
struct Pick<'a> {
    /// The chosen point.
    chosen: &'a PolicySummary,
    lambda: f64,
    /// The safe range's end.
    safe_end: f64,
    /// Failed episodes on any point of the safe range.
    failed_in_range: usize,
    pid: &'a PolicySummary,
}

/// The pick for one curve (points by λ, the first λ = 0) against its PID.
fn pick<'a>(points: &[(f64, &'a PolicySummary)], pid: &'a PolicySummary) -> Option<Pick<'a>> {
    let (_, prior) = points.first()?;
    let safe_end = safe_range_end(points, SafeLimits::of(pid, prior));
    let safe: Vec<(f64, &PolicySummary)> = points.iter().copied().filter(|(l, _)| *l <= safe_end).collect();
    let gap = |s: &PolicySummary| (s.metrics.mean_cgm_mg_dl - pid.metrics.mean_cgm_mg_dl).abs();
    let (lambda, chosen) = safe
        .iter()
        .copied()
        .find(|(l, s)| *l > 0.0 && gap(s) <= ACHIEVED_MG_DL)
        .or_else(|| safe.iter().copied().min_by(|a, b| gap(a.1).total_cmp(&gap(b.1))))?;
    let failed_in_range = safe.iter().map(|(_, s)| s.failures).sum();
    Some(Pick { chosen, lambda, safe_end, failed_in_range, pid })
}

/// The table (empty without slider rows and their PIDs).
pub fn bg_target_table(rows: &[ResultRow]) -> String {
    let mut table = String::new();
    let (mut wins, mut n_rows, mut achieved_n, mut n_targets) = (0, 0, 0, 0);
    let pid_of = |target: f64, patient: &str, seed: u64| {
        rows.iter()
            .find(|r| r.trial.pid_target() == Some(target) && r.trial.patient == patient && r.trial.seed == seed)
            .map(|r| &r.summary)
    };
    for (target, paper_pid, paper_paint) in paper::bg_table_rows() {
        // every curve of this target's labels (the "none" row: each patient and seed's
        // λ = 0, π_priori, from any target's curve)
        let wanted = |r: &&ResultRow| {
            let (Some(pref), Some(l)) = (r.trial.preference(), r.trial.lambda()) else { return false };
            match target {
                Some(t) => pref == format!("target{t}"),
                None => pref.starts_with("target") && l == 0.0,
            }
        };
        let pid_target = target.unwrap_or(paper::NONE_PID_TARGET);
        let picks: Vec<Pick> = curves(rows.iter().filter(wanted))
            .iter()
            .filter_map(|((patient, seed), points)| {
                let points = summaries(points);
                let pid = pid_of(pid_target, patient, *seed)?;
                match target {
                    Some(_) => pick(&points, pid),
                    None => Some(Pick { chosen: points[0].1, lambda: 0.0, safe_end: 0.0, failed_in_range: 0, pid }),
                }
            })
            .collect();
        if picks.is_empty() {
            continue;
        }
        let med = |f: &dyn Fn(&Pick) -> f64| median(&mut picks.iter().map(f).collect::<Vec<_>>());
        let (reward, bg) = (med(&|p| p.chosen.reward_median), med(&|p| p.chosen.metrics.mean_cgm_mg_dl));
        let (pid_reward, pid_bg) = (med(&|p| p.pid.reward_median), med(&|p| p.pid.metrics.mean_cgm_mg_dl));
        let failed: usize = picks.iter().map(|p| p.chosen.failures).sum();
        let failed_in_range: usize = picks.iter().map(|p| p.failed_in_range).sum();
        let episodes: usize = picks.iter().map(|p| p.chosen.episodes).sum();
        n_rows += 1;
        wins += usize::from(reward >= pid_reward);
        let verdict = match target {
            None => String::new(),
            Some(_) => {
                n_targets += 1;
                let achieved = (bg - pid_bg).abs() <= ACHIEVED_MG_DL && failed == 0;
                achieved_n += usize::from(achieved);
                if achieved {
                    "yes".into()
                } else {
                    "**no**".into()
                }
            }
        };
        let lambdas: Vec<String> = picks.iter().map(|p| format!("{}", p.lambda)).collect();
        let ranges: Vec<String> = picks.iter().map(|p| format!("{}", p.safe_end)).collect();
        let _ = writeln!(
            table,
            "| {} | {pid_reward:.0} (mean BG {pid_bg:.1}) | {reward:.0} (mean BG {bg:.1}) | {verdict} | {} | {} | {} | {failed} of {episodes} | {failed_in_range} | {paper_pid:.0} | {paper_paint:.0} |",
            target.map_or("none".to_string(), |t| format!("{t}")),
            lambdas.join(", "),
            ranges.join(", "),
            picks.len(),
        );
    }
    if table.is_empty() {
        return table;
    }
    let mut s = String::from(
        "## BG targets on the slider (paper's table)\n\nRule, fixed before the run: per patient and seed, the slider's safe range runs from λ = 0 to the last point before the first that fails an episode, passes the worse of the PID's (at the target) and π_priori's median TBR (at most 4 %), or falls below the worse of their median rewards; the chosen λ is the smallest in the safe range whose mean CGM is within ±5 mg/dL of the PID's at the target, otherwise the safe point closest to it. A target is achieved when the median (over patients and seeds) of the chosen points' mean CGM is within ±5 mg/dL of the PID's median and no chosen point failed an episode. λ and the safe range's end are listed per patient and seed (patients in alphabetical order, then seeds).\n\n| target | PID reward (ours) | PAINT reward (ours) | achieved | λ chosen | safe range to λ = | n | PAINT failed episodes | failed in the safe range | PID (paper) | PAINT (paper) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    s.push_str(&table);
    let _ = writeln!(
        s,
        "\nPAINT's reward ≥ the PID's on {wins} of {n_rows} rows (the paper: 6 of 7); target achieved on {achieved_n} of {n_targets} (the paper: 6 of 6).\n"
    );
    s
}

/// The common goals on the slider (`sweeps/common-goals-slider.toml`'s rule, fixed before
/// its run): the PID search's best target by the paper's rule; per patient and seed the
/// slider's safe range against the PID at that target and π_priori, and in it the point
/// with the best metric (ties: the smaller λ); a goal achieved when the median of the
/// chosen points' metric is beyond the PID's best and no chosen point failed an episode.
pub fn goals_table(rows: &[ResultRow]) -> String {
    let mut table = String::new();
    for search in crate::sweep::pid_search::goal_searches(rows) {
        let (p, goal, metric) = (&search.pref, search.goal(), search.metric);
        let better = |a: f64, b: f64| search.better(a, b);
        let (pid_t, pid_m, pid_r) = search.pid;
        let mut picks: Vec<(f64, f64, &ResultRow)> = Vec::new(); // (λ, safe end, chosen)
        for ((patient, seed), points) in &curves(search.paint_rows.iter().copied()) {
            let pid_row = rows
                .iter()
                .find(|r| r.trial.pid_target() == Some(pid_t) && r.trial.patient == *patient && r.trial.seed == *seed);
            let (Some(pid_row), Some(&(first, prior))) = (pid_row, points.first()) else { continue };
            if first != 0.0 {
                continue; // no π_priori point to anchor the safe range
            }
            let summaries: Vec<(f64, &PolicySummary)> = points.iter().map(|(l, r)| (*l, &r.summary)).collect();
            let end = safe_range_end(&summaries, SafeLimits::of(&pid_row.summary, &prior.summary));
            let chosen = points.iter().filter(|(l, _)| *l <= end).copied().reduce(|a, b| {
                if better(metric(b.1), metric(a.1)) {
                    b
                } else {
                    a
                }
            });
            if let Some((l, r)) = chosen {
                picks.push((l, end, r));
            }
        }
        if picks.is_empty() {
            continue;
        }
        let med = |f: &dyn Fn(&ResultRow) -> f64| median(&mut picks.iter().map(|p| f(p.2)).collect::<Vec<_>>());
        let (m, reward) = (med(&|r| metric(r)), med(&|r| r.summary.reward_median));
        let failed: usize = picks.iter().map(|p| p.2.summary.failures).sum();
        let episodes: usize = picks.iter().map(|p| p.2.summary.episodes).sum();
        // a lower-is-better metric whose PID best is 0.0 (TBR) leaves nothing beyond it
        let floor = pid_m == 0.0 && better(-1.0, 0.0);
        let achieved = match (better(m, pid_m) && failed == 0, floor) {
            (true, _) => "yes",
            (false, true) => "**no** (the PID's best is 0.0: nothing is beyond it)",
            (false, false) => "**no**",
        };
        let list = |f: &dyn Fn(&(f64, f64, &ResultRow)) -> f64| {
            picks.iter().map(|p| format!("{}", f(p))).collect::<Vec<_>>().join(", ")
        };
        let paper = paper::GOALS.iter().find(|g| g.0 == goal).map_or((f64::NAN, f64::NAN), |g| (g.1, g.2));
        let _ = writeln!(
            table,
            "| {p} | {goal} % | {pid_t} | {pid_m:.1} | {pid_r:.0} | {m:.1} | {reward:.0} | {achieved} | {} | {} | {} | {failed} of {episodes} | {:.0} | {:.0} |",
            list(&|p| p.0),
            list(&|p| p.1),
            picks.len(),
            paper.0,
            paper.1,
        );
    }
    if table.is_empty() {
        return table;
    }
    let mut s = String::from(
        "## Common goals on the slider (paper's rule for the PID)\n\nRule, fixed before the run: the PID search's best is the target with the best median metric (highest TIR, lowest TBR, lowest CoV) among those whose median reward is above −35,000, medians over the patients and seeds of the goal's rows. Per patient and seed, the slider's safe range runs from λ = 0 to the last point before the first that fails an episode, passes the worse of the PID's (at the search's best target) and π_priori's median TBR (at most 4 %), or falls below the worse of their median rewards; the chosen λ is the point of the safe range with the best metric (ties: the smaller λ). A goal is achieved when the median of the chosen points' metric is beyond the PID search's best and no chosen point failed an episode; a tie is not beyond, and where the PID search's best is 0.0 % (TBR) no policy can go beyond it, so that goal cannot be met on this simulator and its row says so (decided on 2026-12-25, before seeds 0 and 1 ran: docs/decisions/0041-a-goal-at-the-floor.md). λ and the safe range's end are listed per patient and seed (patients in alphabetical order, then seeds).\n\n| preference | metric | PID target | PID metric | PID reward | PAINT metric | PAINT reward | achieved | λ chosen | safe range to λ = | n | PAINT failed episodes | PID (paper) | PAINT (paper) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    s.push_str(&table);
    s.push('\n');
    s
}

/// One case study's metric: its name, its value in a row, the paper's figures without and
/// with feedback, its digits.
type CaseColumn = (&'static str, fn(&ResultRow) -> Option<f64>, (&'static str, &'static str), usize);

/// A curve's points as (λ, summary).
fn summaries<'a>(points: &[(f64, &'a ResultRow)]) -> Vec<(f64, &'a PolicySummary)> {
    points.iter().map(|(l, r)| (*l, &r.summary)).collect()
}

/// The λ-curves among `rows` (those with a λ): per (patient, seed), the points in λ order,
/// one row per λ.
fn curves<'a>(rows: impl Iterator<Item = &'a ResultRow>) -> BTreeMap<(String, u64), Vec<(f64, &'a ResultRow)>> {
    let mut curves: BTreeMap<(String, u64), Vec<(f64, &ResultRow)>> = BTreeMap::new();
    for r in rows {
        if let Some(l) = r.trial.lambda() {
            curves.entry((r.trial.patient.clone(), r.trial.seed)).or_default().push((l, r));
        }
    }
    for points in curves.values_mut() {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        points.dedup_by(|a, b| a.0 == b.0);
    }
    curves
}

/// The case studies on the slider (`sweeps/case-{meal,compression}-slider.toml`'s rule,
/// fixed before their run): per patient and seed, without feedback is λ = 0 (π_priori),
/// with feedback the end of the slider's safe range (against the demonstrator's PID, at
/// [`paper::NONE_PID_TARGET`], and π_priori, as on the BG targets): as far as the slider
/// goes safely. A case is reproduced when, medians over patients and seeds, its metrics
/// move by the paper's criterion (meal: post-meal TIR up by at least 5 points and the
/// largest basal over the 2 h after meals up; compression: the basal after a low up and
/// the CoV after it down) and no chosen point failed an episode.
pub fn case_tables(rows: &[ResultRow]) -> String {
    let meal: [CaseColumn; 5] = [
        ("post-meal TIR % (2 h)", |r| r.summary.case.post_meal_tir_pct, paper::MEAL_POST_TIR_PCT, 1),
        (
            "largest basal in the 2 h after meals, U/min",
            |r| {
                let profile = r.summary.case.meal_profile.as_ref()?;
                profile.largest_mean_basal_after(crate::evaluate::case::windows::POST_MEAL)
            },
            paper::MEAL_LARGEST_POST_BASAL_U_PER_MIN,
            4,
        ),
        ("basal 2 h before meals, U/min", |r| r.summary.case.pre_meal_basal_u_per_min, ("–", "–"), 4),
        ("basal 2 h after meals, U/min", |r| r.summary.case.post_meal_basal_u_per_min, ("–", "–"), 4),
        ("reward", |r| Some(r.summary.reward_median), paper::MEAL_REWARD, 0),
    ];
    let compression: [CaseColumn; 3] = [
        (
            "basal 1 h after a compression low, U/min",
            |r| r.summary.case.post_compression_basal_u_per_min,
            paper::COMPRESSION_BASAL_U_PER_MIN,
            4,
        ),
        ("CoV % in the 8 h after", |r| r.summary.case.post_compression_cov_pct, paper::COMPRESSION_COV_PCT, 1),
        ("reward", |r| Some(r.summary.reward_median), paper::COMPRESSION_REWARD, 0),
    ];
    // the criterion on the medians (without, with) of the columns, in their order
    type Criterion = fn(&[(f64, f64)]) -> bool;
    let meal_moves: Criterion = |m| m[0].1 - m[0].0 >= 5.0 && m[1].1 > m[1].0;
    let compression_moves: Criterion = |m| m[0].1 > m[0].0 && m[1].1 < m[1].0;
    let mut s = String::new();
    for (names, title, cols, moves, criterion) in [
        (
            &paper::MEAL_NAMES[..],
            "Case study 1 on the slider: meal pre-emption",
            &meal[..],
            meal_moves,
            "post-meal TIR up by at least 5 points and the largest basal in the 2 h after meals up",
        ),
        (
            &paper::COMPRESSION_NAMES[..],
            "Case study 2 on the slider: compression lows",
            &compression[..],
            compression_moves,
            "the basal after a compression low up and the CoV after it down",
        ),
    ] {
        let picks = case_picks(rows, names);
        if picks.is_empty() {
            continue;
        }
        // the median over patients and seeds, without feedback or with it
        let med = |f: fn(&ResultRow) -> Option<f64>, with: bool| {
            let mut xs: Vec<f64> = picks.iter().filter_map(|p| f(if with { p.1 } else { p.0 })).collect();
            median(&mut xs)
        };
        let medians: Vec<(f64, f64)> = cols.iter().map(|c| (med(c.1, false), med(c.1, true))).collect();
        let failed: usize = picks.iter().map(|p| p.1.summary.failures).sum();
        let episodes: usize = picks.iter().map(|p| p.1.summary.episodes).sum();
        let verdict = if moves(&medians) && failed == 0 { "yes" } else { "no" };
        let ends = picks.iter().map(|p| format!("{}", p.2)).collect::<Vec<_>>().join(", ");
        let _ = writeln!(
            s,
            "## {title}\n\nRule, fixed before the run: per patient and seed, without feedback is λ = 0 (π_priori); with feedback is the end of the slider's safe range, which runs from λ = 0 to the last point before the first that fails an episode, passes the worse of the demonstrator PID's (at {} mg/dL) and π_priori's median TBR (at most 4 %), or falls below the worse of their median rewards. Reproduced when, medians over patients and seeds, {criterion}, with no failed episode at a chosen point: **{verdict}**. λ with feedback (the safe range's end) per patient and seed (patients in alphabetical order, then seeds): {ends}; n = {}; {failed} of {episodes} episodes failed with feedback.\n\n| metric | without (ours) | with (ours) | without (paper) | with (paper) |\n|---|---|---|---|---|",
            paper::NONE_PID_TARGET,
            picks.len()
        );
        for (&(name, _, (paper_without, paper_with), digits), (without, with)) in cols.iter().zip(&medians) {
            let cell = |v: f64| if v.is_nan() { "–".to_owned() } else { format!("{v:.digits$}") };
            let _ = writeln!(s, "| {name} | {} | {} | {paper_without} | {paper_with} |", cell(*without), cell(*with));
        }
        s.push('\n');
    }
    s
}

/// Per patient and seed of the case study `names`: (π_priori's row, the row at the end of
/// the safe range, that λ), in patient then seed order; curves without a λ = 0 point or
/// the demonstrator's PID are left out.
fn case_picks<'a>(rows: &'a [ResultRow], names: &[&str]) -> Vec<(&'a ResultRow, &'a ResultRow, f64)> {
    let case_rows = rows.iter().filter(|r| r.trial.preference().is_some_and(|p| names.contains(&p)));
    let mut picks = Vec::new();
    for ((patient, seed), points) in &curves(case_rows) {
        // the PID of the curve's own sweep (a compression sweep's simulator is not a meal sweep's)
        let sweep = &points[0].1.trial.sweep;
        let pid = rows.iter().find(|r| {
            r.trial.pid_target() == Some(paper::NONE_PID_TARGET)
                && r.trial.patient == *patient
                && r.trial.seed == *seed
                && r.trial.sweep == *sweep
        });
        let (Some(pid), Some(&(0.0, prior))) = (pid, points.first()) else { continue };
        let end = safe_range_end(&summaries(points), SafeLimits::of(&pid.summary, &prior.summary));
        if let Some(&(l, with)) = points.iter().rev().find(|(l, _)| *l <= end) {
            picks.push((prior, with, l));
        }
    }
    picks
}

/// Each patient and seed's λ-curve of each BG target as a PNG (mean CGM against λ, the
/// safe range and beyond it in two colours, the PID at the target as a line), named
/// `lambda-curve-PATIENT-sSEED-targetT.png`; (file, caption) per figure.
pub fn curve_figures(rows: &[ResultRow], out: &std::path::Path) -> anyhow::Result<Vec<(String, String)>> {
    if !is_slider(rows) {
        return Ok(Vec::new());
    }
    let mut made = Vec::new();
    for &(target, _, _) in &paper::BG_TARGETS {
        let pref = format!("target{target}");
        for ((patient, seed), points) in curves(rows.iter().filter(|r| r.trial.preference() == Some(pref.as_str()))) {
            let pid = rows
                .iter()
                .find(|r| r.trial.pid_target() == Some(target) && r.trial.patient == patient && r.trial.seed == seed);
            let Some(pid) = pid.map(|r| &r.summary) else { continue };
            let points = summaries(&points);
            let Some((_, prior)) = points.first() else { continue };
            let end = safe_range_end(&points, SafeLimits::of(pid, prior));
            let point = |(l, s): &(f64, &PolicySummary)| {
                let m = s.metrics.mean_cgm_mg_dl;
                (*l, m, m, m)
            };
            let lines = [
                Curve { name: "safe range".into(), points: points.iter().filter(|p| p.0 <= end).map(point).collect() },
                Curve { name: "beyond it".into(), points: points.iter().filter(|p| p.0 > end).map(point).collect() },
            ];
            let lines: Vec<Curve> = lines.into_iter().filter(|c| !c.points.is_empty()).collect();
            let file = format!("lambda-curve-{}-s{seed}-target{target}.png", patient.replace('#', "_"));
            let title = format!("{patient}, seed {seed}, target {target}: mean CGM against λ");
            let reference = format!("PID at {target} mg/dL");
            let line = Some((reference.as_str(), pid.metrics.mean_cgm_mg_dl));
            against(&out.join(&file), &title, ("λ", "mean CGM (mg/dL)"), &lines, line, false)?;
            made.push((file, format!("{patient}, seed {seed}, target {target}: the slider's mean CGM against λ, the safe range to λ = {end}, the PID at {target} mg/dL as a line")));
        }
    }
    Ok(made)
}

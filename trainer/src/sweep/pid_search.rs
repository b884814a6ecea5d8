//! The PID target search of the common goals (the paper's rule), shared by the paper
//! tuning's goal table and the slider's: which rows a goal's preference covers, and the
//! PID target with the best metric among those whose median reward is above −35,000.

use std::collections::BTreeSet;

use crate::sweep::results::ResultRow;

/// A row's patient and seed.
pub(crate) fn patient_seed(r: &ResultRow) -> (String, u64) {
    (r.trial.patient.clone(), r.trial.seed)
}

/// The patients and seeds `rows` cover.
pub(crate) fn patients_and_seeds(rows: &[&ResultRow]) -> BTreeSet<(String, u64)> {
    rows.iter().map(|r| patient_seed(r)).collect()
}

/// A common goal's metric (`tir`, `tbr`, `cov`) of a row, and whether higher is better.
fn goal_metric(goal: &str) -> (fn(&ResultRow) -> f64, bool) {
    match goal {
        "tir" => (|r| r.summary.metrics.tir_pct, true),
        "tbr" => (|r| r.summary.metrics.tbr_pct, false),
        _ => (|r| r.summary.metrics.cov_pct, false),
    }
}

/// The preference `pref`'s PAINT rows among the patients and seeds `on_pid` (those with PID
/// rows), and the PID target search over the patients and seeds they cover (like with
/// like: mid-sweep the PID rows cover more), by the paper's rule: of the `targets` whose
/// median reward is above −35,000, the one with the best median metric, as (target,
/// metric, reward).
fn pid_search<'a>(
    rows: &'a [ResultRow],
    pref: &str,
    on_pid: &BTreeSet<(String, u64)>,
    targets: &[f64],
) -> (Vec<&'a ResultRow>, Option<(f64, f64, f64)>) {
    let (metric, higher) = goal_metric(&pref[..3]);
    let better = |a: f64, b: f64| if higher { a > b } else { a < b };
    let paint_rows: Vec<&ResultRow> =
        rows.iter().filter(|r| r.trial.preference() == Some(pref) && on_pid.contains(&patient_seed(r))).collect();
    let covered = patients_and_seeds(&paint_rows);
    let pid = targets
        .iter()
        .filter_map(|&t| {
            let sel: Vec<&ResultRow> =
                rows.iter().filter(|r| r.trial.pid_target() == Some(t) && covered.contains(&patient_seed(r))).collect();
            if sel.is_empty() {
                return None;
            }
            let reward = crate::evaluate::median(&mut sel.iter().map(|r| r.summary.reward_median).collect::<Vec<_>>());
            (reward > -35_000.0)
                .then(|| (t, crate::evaluate::median(&mut sel.iter().map(|r| metric(r)).collect::<Vec<_>>()), reward))
        })
        .reduce(|a, b| if better(b.1, a.1) { b } else { a });
    (paint_rows, pid)
}

/// The common goals' preferences among `rows` (`tir…`, `tbr…`, `cov…`), sorted, and the
/// PID targets swept; `None` without a goal or a target search (two targets at least).
fn goals_and_targets(rows: &[ResultRow]) -> Option<(Vec<String>, Vec<f64>)> {
    let mut prefs: Vec<String> = rows
        .iter()
        .filter_map(|r| r.trial.preference().map(str::to_owned))
        .filter(|p| ["tir", "tbr", "cov"].iter().any(|g| p.starts_with(g)))
        .collect();
    prefs.sort();
    prefs.dedup();
    let mut targets: Vec<f64> = rows.iter().filter_map(|r| r.trial.pid_target()).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    (!prefs.is_empty() && targets.len() >= 2).then_some((prefs, targets))
}

/// The patients and seeds with PID rows.
fn on_pid(rows: &[ResultRow]) -> BTreeSet<(String, u64)> {
    patients_and_seeds(&rows.iter().filter(|r| r.trial.pid_target().is_some()).collect::<Vec<_>>())
}

/// One common goal's preference with its PAINT rows and the PID search's best.
pub(crate) struct GoalSearch<'a> {
    /// The preference (`tir3`, …).
    pub pref: String,
    /// Its metric of a row.
    pub metric: fn(&ResultRow) -> f64,
    /// Whether a higher metric is better.
    pub higher: bool,
    /// The preference's PAINT rows among the patients and seeds with PID rows.
    pub paint_rows: Vec<&'a ResultRow>,
    /// The PID search's best: (target, median metric, median reward).
    pub pid: (f64, f64, f64),
}

impl GoalSearch<'_> {
    /// The goal (`tir`, `tbr`, `cov`).
    pub fn goal(&self) -> &str {
        &self.pref[..3]
    }

    /// Whether metric `a` is better than `b`.
    pub fn better(&self, a: f64, b: f64) -> bool {
        if self.higher {
            a > b
        } else {
            a < b
        }
    }
}

/// Each common goal of `rows` (sorted by preference) with a PID search's best: none
/// without a goal's rows or a target search over two targets at least.
pub(crate) fn goal_searches(rows: &[ResultRow]) -> Vec<GoalSearch<'_>> {
    let Some((prefs, targets)) = goals_and_targets(rows) else { return Vec::new() };
    let with_pid = on_pid(rows);
    prefs
        .into_iter()
        .filter_map(|pref| {
            let (metric, higher) = goal_metric(&pref[..3]);
            let (paint_rows, pid) = pid_search(rows, &pref, &with_pid, &targets);
            Some(GoalSearch { pref, metric, higher, paint_rows, pid: pid? })
        })
        .collect()
}

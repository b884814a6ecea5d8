//! The sweep report's Markdown tables, each with the rule that picks its λ written above
//! it and the paper's numbers beside ours: per preference, the PID benchmarks, the common
//! goals, the case studies and the BG targets. Rows are grouped by named settings.

use std::fmt::Write as _;

use crate::sweep::paper;
use crate::sweep::pid_search::{goal_searches, patient_seed, patients_and_seeds};
use crate::sweep::results::ResultRow;
use crate::sweep::trial::PaintArm;

/// The median of `values` (NaN when empty).
pub fn median(mut values: Vec<f64>) -> f64 {
    crate::evaluate::median(&mut values)
}

/// The lowest and highest of `v`.
pub fn lowest_highest(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)))
}

/// The median reward of `sel`, with the range over its trials (patients, seeds) when
/// there are several.
fn reward_cell(sel: &[&ResultRow]) -> String {
    let v: Vec<f64> = sel.iter().map(|r| r.summary.reward_median).collect();
    let (lo, hi) = lowest_highest(&v);
    let m = median(v);
    if sel.len() > 1 {
        format!("{m:.0} ({lo:.0} … {hi:.0})")
    } else {
        format!("{m:.0}")
    }
}

/// `n | reward | TIR | TBR | CoV | mean CGM | failed episodes` cells: medians over `sel`
/// (the reward with its range over trials), and the failed episodes summed over its trials,
/// which a median hides: a minority of failing seeds does not move it.
fn metric_cells(sel: &[&ResultRow]) -> String {
    let m = |f: fn(&ResultRow) -> f64| median(sel.iter().map(|r| f(r)).collect());
    format!(
        "{} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {}",
        sel.len(),
        reward_cell(sel),
        m(|r| r.summary.metrics.tir_pct),
        m(|r| r.summary.metrics.tbr_pct),
        m(|r| r.summary.metrics.cov_pct),
        m(|r| r.summary.metrics.mean_cgm_mg_dl),
        failed_episodes(sel)
    )
}

/// "k of N": the failed episodes of `sel`'s trials against all their episodes.
fn failed_episodes(sel: &[&ResultRow]) -> String {
    let failed: usize = sel.iter().map(|r| r.summary.failures).sum();
    let episodes: usize = sel.iter().map(|r| r.summary.episodes).sum();
    format!("{failed} of {episodes}")
}

/// The whole Markdown report: per-preference tables, the PID benchmarks, the common goals,
/// the case studies and the paper's BG-target table.
pub fn markdown_report(rows: &[ResultRow]) -> String {
    let mut s = String::from("# Sweep report\n\nMedians over patients, seeds and episodes of each trial's median reward (Σ −Magni risk per episode) and metrics; `n` = trials; with several trials the reward's range over them (patients × seeds) follows in brackets; failed episodes (terminated early) are summed over the trials.\n\n");
    s.push_str(&preference_tables(rows));
    s.push_str(&pid_table(rows));
    if crate::sweep::slider_tables::is_slider(rows) {
        s.push_str(&crate::sweep::slider_tables::goals_table(rows));
    } else {
        s.push_str(&goals_table(rows));
    }
    if crate::sweep::slider_tables::is_slider(rows) {
        s.push_str(&crate::sweep::slider_tables::case_tables(rows));
    } else {
        s.push_str(&case_tables(rows));
    }
    if crate::sweep::slider_tables::is_slider(rows) {
        s.push_str(&crate::sweep::slider_tables::bg_target_table(rows));
    } else {
        s.push_str(&bg_target_table(rows));
    }
    s.push_str(&run_table(rows));
    s
}

/// How the rows were made, per sweep and profile: the seeds and patients, the rows and the
/// jobs that wrote them (a job's rows share their start), the summed job time, the first
/// start and last finish, the trainer builds, and the command that runs it again.
fn run_table(rows: &[ResultRow]) -> String {
    let key = |r: &ResultRow| (r.trial.sweep.clone(), format!("{:?}", r.trial.train.profile).to_lowercase());
    let mut groups: Vec<(String, String)> = rows.iter().map(key).collect();
    groups.sort();
    groups.dedup();
    if groups.is_empty() {
        return String::new();
    }
    let mut s = String::from("## The run\n\nJob time sums each job's span (its rows share a start; rows written before start times were recorded are left out of it; a job resumed after a stop counts from its resumption, and as a second job where some of its rows came before the stop); the builds are the trainer revisions that wrote the rows.\n\n| sweep | profile | seeds | patients | rows | jobs | job time, h | first start → last finish (UTC) | builds |\n|---|---|---|---|---|---|---|---|---|\n");
    let mut commands = Vec::new();
    for group in groups {
        let sel: Vec<&ResultRow> = rows.iter().filter(|r| key(r) == group).collect();
        let (sweep, profile) = group;
        let distinct = |f: &dyn Fn(&ResultRow) -> String| {
            let mut v: Vec<String> = sel.iter().map(|r| f(r)).collect();
            v.sort();
            v.dedup();
            v
        };
        let mut seeds: Vec<u64> = sel.iter().map(|r| r.trial.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        let seeds = seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(",");
        let patients = distinct(&|r| r.trial.patient.clone());
        let builds =
            distinct(&|r| if r.trainer_revision.is_empty() { "unrecorded".into() } else { r.trainer_revision.clone() });
        // jobs: rows with a recorded start, grouped by it; a job's span ends at its last row
        let mut jobs: Vec<(f64, f64)> = Vec::new();
        for r in sel.iter().filter(|r| r.started_unix_s > 0.0) {
            match jobs.iter_mut().find(|(start, _)| *start == r.started_unix_s) {
                Some((_, end)) => *end = end.max(r.finished_unix_s),
                None => jobs.push((r.started_unix_s, r.finished_unix_s)),
            }
        }
        let job_h: f64 = jobs.iter().map(|&(start, end)| (end - start).max(0.0)).sum::<f64>() / 3600.0;
        let span = {
            let first = jobs.iter().map(|&(start, _)| start).fold(f64::INFINITY, f64::min);
            let last = jobs.iter().map(|&(_, end)| end).fold(f64::NEG_INFINITY, f64::max);
            let utc = |t: f64| crate::data::nightscout::format_iso_utc((t * 1000.0) as i64);
            if jobs.is_empty() {
                "not recorded".to_string()
            } else {
                format!("{} → {}", utc(first), utc(last))
            }
        };
        let _ = writeln!(
            s,
            "| {sweep} | {profile} | {seeds} | {} | {} | {} | {job_h:.2} | {span} | {} |",
            patients.join(", "),
            sel.len(),
            jobs.len(),
            builds.join(", ")
        );
        commands.push(format!("`trainer sweep FILE --profile {profile} --seeds {seeds} --out DIR` for each sweep file with `name = \"{sweep}\"`"));
    }
    let _ = writeln!(
        s,
        "\nTo run it again (a folder DIR resumes from its rows; the files are in this repository's `sweeps/`, several may share a name to share a table): {}.\n",
        commands.join("; ")
    );
    s
}

/// The settings a PAINT trial varies besides its preference: one row of a preference's table.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PaintSetting {
    lambda: f64,
    label_count: usize,
    negated: f64,
    noise: f64,
}

impl PaintSetting {
    fn of(arm: &PaintArm) -> Self {
        Self { lambda: arm.lambda.get(), label_count: arm.label_count, negated: arm.negated, noise: arm.noise }
    }

    fn order(&self, other: &Self) -> std::cmp::Ordering {
        self.lambda
            .total_cmp(&other.lambda)
            .then(self.label_count.cmp(&other.label_count))
            .then(self.negated.total_cmp(&other.negated))
            .then(self.noise.total_cmp(&other.noise))
    }
}

/// One table per preference: a row per λ, label count and fault setting.
fn preference_tables(rows: &[ResultRow]) -> String {
    let mut s = String::new();
    let mut prefs: Vec<&str> = rows.iter().filter_map(|r| r.trial.preference()).collect();
    prefs.sort();
    prefs.dedup();
    for p in prefs {
        let _ = writeln!(s, "## Preference {p}\n\n| λ | labels | negated | noise σ | n | reward | TIR % | TBR % | CoV % | mean CGM | failed episodes |\n|---|---|---|---|---|---|---|---|---|---|---|");
        let of_pref: Vec<(&ResultRow, PaintSetting)> = rows
            .iter()
            .filter_map(|r| r.trial.paint().filter(|a| a.preference == p).map(|a| (r, PaintSetting::of(a))))
            .collect();
        let mut settings: Vec<PaintSetting> = of_pref.iter().map(|(_, k)| *k).collect();
        settings.sort_by(PaintSetting::order);
        settings.dedup();
        for k in settings {
            let sel: Vec<&ResultRow> = of_pref.iter().filter(|(_, x)| *x == k).map(|(r, _)| *r).collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                k.lambda,
                k.label_count,
                k.negated,
                k.noise,
                metric_cells(&sel)
            );
        }
        s.push('\n');
    }
    s
}

/// The PID benchmarks, one row per target.
fn pid_table(rows: &[ResultRow]) -> String {
    let mut s = String::new();
    let mut targets: Vec<f64> = rows.iter().filter_map(|r| r.trial.pid_target()).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    if !targets.is_empty() {
        s.push_str("## PID benchmark\n\n| target | n | reward | TIR % | TBR % | CoV % | mean CGM | failed episodes |\n|---|---|---|---|---|---|---|---|\n");
        for &t in &targets {
            let sel: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.pid_target() == Some(t)).collect();
            let _ = writeln!(s, "| {t} | {} |", metric_cells(&sel));
        }
        s.push('\n');
    }
    s
}

/// One λ of a BG-target row: PAINT's trials at it and the PID's over the same patients and
/// seeds, with their median rewards and mean BG.
struct Lambda<'a> {
    lambda: f64,
    reward: f64,
    bg: f64,
    pid_reward: f64,
    pid_bg: f64,
    rows: Vec<&'a ResultRow>,
    pid: Vec<&'a ResultRow>,
}

/// The paper's BG-target table, λ chosen as the paper does (empty without both sides): a
/// row per target, PAINT tuned (λ > 0) on `target<T>` labels against the PID with its
/// target at T, and the "none" row, π_priori (λ = 0, the same policy under every
/// preference, one per patient and seed) against the PID at the demonstrator's own target
/// (`paper::NONE_PID_TARGET`); then how many rows PAINT wins and how many targets it
/// achieves, the counts the paper's text claims.
fn bg_target_table(rows: &[ResultRow]) -> String {
    let mut table = String::new();
    let (mut wins, mut n_rows, mut achieved_n, mut n_targets) = (0, 0, 0, 0);
    let is_target_pref = |r: &&ResultRow| r.trial.preference().is_some_and(|p| p.starts_with("target"));
    for (target, paper_pid, paper_paint) in paper::bg_table_rows() {
        let pid_target = target.unwrap_or(paper::NONE_PID_TARGET);
        let pid: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.pid_target() == Some(pid_target)).collect();
        let paint: Vec<&ResultRow> = match target {
            Some(t) => {
                let pref = format!("target{t}");
                rows.iter()
                    .filter(|r| {
                        r.trial.preference() == Some(pref.as_str()) && r.trial.lambda().is_some_and(|l| l > 0.0)
                    })
                    .collect()
            }
            None => {
                let mut seen = std::collections::BTreeSet::new();
                rows.iter()
                    .filter(is_target_pref)
                    .filter(|r| r.trial.lambda() == Some(0.0))
                    .filter(|r| seen.insert((r.trial.patient.clone(), r.trial.seed)))
                    .collect()
            }
        };
        // like with like: only the PAINT trials whose patient and seed the PID has run
        // (mid-sweep one side has run for patients whose other side has not finished); each
        // λ below then takes the PID over its own patients and seeds
        let on_pid = patients_and_seeds(&pid);
        let paint: Vec<&ResultRow> = paint.into_iter().filter(|r| on_pid.contains(&patient_seed(r))).collect();
        if paint.is_empty() {
            continue;
        }
        let mut lambdas: Vec<f64> = paint.iter().filter_map(|r| r.trial.lambda()).collect();
        lambdas.sort_by(f64::total_cmp);
        lambdas.dedup();
        // each λ against the PID over its own patients and seeds: a λ the sweep ran on fewer
        // of them (a second sweep file's larger λ) is not compared with the others' PID
        let per_lambda: Vec<Lambda> = lambdas
            .iter()
            .map(|&l| {
                let sel: Vec<&ResultRow> = paint.iter().copied().filter(|r| r.trial.lambda() == Some(l)).collect();
                let on = patients_and_seeds(&sel);
                let pid: Vec<&ResultRow> = pid.iter().copied().filter(|r| on.contains(&patient_seed(r))).collect();
                Lambda {
                    lambda: l,
                    reward: median(sel.iter().map(|r| r.summary.reward_median).collect()),
                    bg: median(sel.iter().map(|r| r.summary.metrics.mean_cgm_mg_dl).collect()),
                    pid_reward: median(pid.iter().map(|r| r.summary.reward_median).collect()),
                    pid_bg: median(pid.iter().map(|r| r.summary.metrics.mean_cgm_mg_dl).collect()),
                    rows: sel,
                    pid,
                }
            })
            .collect();
        let achieved =
            per_lambda.iter().filter(|c| (c.bg - c.pid_bg).abs() <= 5.0).max_by(|a, b| a.reward.total_cmp(&b.reward));
        let chosen = match (target, achieved) {
            (None, _) => per_lambda.first(),
            (Some(_), Some(a)) => Some(a),
            (Some(_), None) => {
                per_lambda.iter().min_by(|a, b| (a.bg - a.pid_bg).abs().total_cmp(&(b.bg - b.pid_bg).abs()))
            }
        };
        let Some(Lambda { lambda: l, reward: r, bg, pid_reward, pid_bg, rows: sel, pid }) = chosen else { continue };
        n_rows += 1;
        if r >= pid_reward {
            wins += 1;
        }
        let verdict = match target {
            None => String::new(),
            Some(_) => {
                n_targets += 1;
                if achieved.is_some() {
                    achieved_n += 1;
                    String::new()
                } else {
                    "not achieved; closest ".into()
                }
            }
        };
        let _ = writeln!(
            table,
            "| {} | {} (mean BG {pid_bg:.1}) | {verdict}{} (mean BG {bg:.1}) | {l} | {} | {paper_pid:.0} | {paper_paint:.0} | {} |",
            target.map_or("none".to_string(), |t| format!("{t}")),
            reward_cell(pid),
            reward_cell(sel),
            sel.len(),
            failed_episodes(sel),
        );
    }
    if table.is_empty() {
        return table;
    }
    let mut s = String::from("## BG targets (paper's table)\n\nRule: a target is achieved when PAINT's median mean BG is within ±5 mg/dL of the PID's with that target; among the λ > 0 that achieve it, the one with the best median reward is shown (otherwise the λ > 0 whose mean BG is closest). The \"none\" row is π_priori (λ = 0) against the PID at ");
    let _ = write!(
        s,
        "{:.0} mg/dL. Rewards: median over patients and seeds (range); the PID over the same patients and seeds as PAINT at the λ shown.\n\n| target | PID reward (ours) | PAINT reward (ours) | λ | n | PID (paper) | PAINT (paper) | PAINT failed episodes |\n|---|---|---|---|---|---|---|---|\n",
        paper::NONE_PID_TARGET
    );
    s.push_str(&table);
    let _ = writeln!(
        s,
        "\nPAINT's reward ≥ the PID's on {wins} of {n_rows} rows (the paper: 6 of 7); target achieved on {achieved_n} of {n_targets} (the paper: 6 of 6).\n"
    );
    s
}

/// The case studies (paper §"Case studies", SPEC §8): without feedback (λ = 0, π_priori)
/// against with feedback (the λ > 0 with the best median reward), each metric the median
/// over trials of the trials' medians over episodes.
fn case_tables(rows: &[ResultRow]) -> String {
    type Col = (&'static str, fn(&ResultRow) -> Option<f64>, &'static str, &'static str, usize);
    let meal: [Col; 4] = [
        (
            "post-meal TIR % (2 h)",
            |r| r.summary.case.post_meal_tir_pct,
            paper::MEAL_POST_TIR_PCT.0,
            paper::MEAL_POST_TIR_PCT.1,
            1,
        ),
        ("basal 2 h before meals, U/min", |r| r.summary.case.pre_meal_basal_u_per_min, "–", "–", 4),
        ("basal 2 h after meals, U/min", |r| r.summary.case.post_meal_basal_u_per_min, "–", "–", 4),
        ("reward", |r| Some(r.summary.reward_median), paper::MEAL_REWARD.0, paper::MEAL_REWARD.1, 0),
    ];
    let comp: [Col; 3] = [
        (
            "basal 1 h after a compression low, U/min",
            |r| r.summary.case.post_compression_basal_u_per_min,
            paper::COMPRESSION_BASAL_U_PER_MIN.0,
            paper::COMPRESSION_BASAL_U_PER_MIN.1,
            4,
        ),
        (
            "CoV % in the 8 h after",
            |r| r.summary.case.post_compression_cov_pct,
            paper::COMPRESSION_COV_PCT.0,
            paper::COMPRESSION_COV_PCT.1,
            1,
        ),
        ("reward", |r| Some(r.summary.reward_median), paper::COMPRESSION_REWARD.0, paper::COMPRESSION_REWARD.1, 0),
    ];
    let mut s = String::new();
    type Events = fn(&ResultRow) -> usize;
    let meals: Events = |r| r.summary.case.meals;
    let compressions: Events = |r| r.summary.case.compressions;
    for (names, title, cols, events, what) in [
        (&MEAL_NAMES[..], "Case study 1: meal pre-emption", &meal[..], meals, "meals"),
        (&COMPRESSION_NAMES[..], "Case study 2: compression lows", &comp[..], compressions, "compression lows"),
    ] {
        let Some((l, without, with)) = case_split(rows, names) else { continue };
        let sel: Vec<&ResultRow> = without.iter().chain(&with).copied().collect();
        let cell = |v: &[&ResultRow], f: fn(&ResultRow) -> Option<f64>, digits: usize| {
            let xs: Vec<f64> = v.iter().filter_map(|r| f(r)).collect();
            if xs.is_empty() {
                "–".to_owned()
            } else {
                format!("{:.*}", digits, median(xs))
            }
        };
        let events: usize = sel.iter().map(|r| events(r)).sum();
        let _ = writeln!(
            s,
            "## {title}\n\nWithout feedback: λ = 0 (π_priori); with feedback: λ = {l} (the λ > 0 with the best median reward). n = {} and {} trials; {events} {what} in their evaluation episodes.\n\n| metric | without (ours) | with (ours) | without (paper) | with (paper) |\n|---|---|---|---|---|",
            without.len(),
            with.len()
        );
        for &(name, f, paper_without, paper_with, digits) in cols {
            let _ = writeln!(
                s,
                "| {name} | {} | {} | {paper_without} | {paper_with} |",
                cell(&without, f, digits),
                cell(&with, f, digits)
            );
        }
        s.push('\n');
    }
    s
}

/// The case-study trials of preferences `names`: (the chosen λ, the trials without
/// feedback (λ = 0), the trials with it (the λ > 0 with the best median reward)).
pub fn case_split<'a>(rows: &'a [ResultRow], names: &[&str]) -> Option<(f64, Vec<&'a ResultRow>, Vec<&'a ResultRow>)> {
    let sel: Vec<&ResultRow> =
        rows.iter().filter(|r| r.trial.preference().is_some_and(|p| names.contains(&p))).collect();
    let without: Vec<&ResultRow> = sel.iter().copied().filter(|r| r.trial.lambda() == Some(0.0)).collect();
    let mut lambdas: Vec<f64> = sel.iter().filter_map(|r| r.trial.lambda()).filter(|&l| l > 0.0).collect();
    lambdas.sort_by(f64::total_cmp);
    lambdas.dedup();
    let at = |l: f64| sel.iter().copied().filter(|r| r.trial.lambda() == Some(l)).collect::<Vec<_>>();
    let best = lambdas
        .iter()
        .map(|&l| (l, median(at(l).iter().map(|r| r.summary.reward_median).collect())))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    match best {
        Some((l, _)) if !without.is_empty() => Some((l, without, at(l))),
        _ => None,
    }
}

pub use crate::sweep::paper::{COMPRESSION_NAMES, MEAL_NAMES};

/// Common goals: for each TIR/TBR/CoV preference, the PID target search (best metric among
/// the PID targets whose median reward is above −35,000) against PAINT's best λ (the best
/// median reward among the λ whose metric beats the PID's).
fn goals_table(rows: &[ResultRow]) -> String {
    let searches = goal_searches(rows);
    if searches.is_empty() {
        return String::new();
    }
    let mut s = String::from("## Common goals (paper's rule)\n\nPID: the target (of those swept) with the best metric among those whose median reward is above −35,000, over the patients and seeds of the preference's PAINT rows. PAINT: among the λ whose median metric beats that PID's, the best median reward (else the best metric).\n\n| preference | metric | PID target | PID metric | PID reward | PAINT λ | PAINT metric | PAINT reward | PID (paper) | PAINT (paper) | PAINT failed episodes |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for search in &searches {
        let (p, goal, metric, paint_rows) = (&search.pref, search.goal(), search.metric, &search.paint_rows);
        let better = |a: f64, b: f64| search.better(a, b);
        let (pid_t, pid_m, pid_r) = search.pid;
        let mut lambdas: Vec<f64> = paint_rows.iter().filter_map(|r| r.trial.lambda()).collect();
        lambdas.sort_by(f64::total_cmp);
        lambdas.dedup();
        let per: Vec<(f64, f64, f64, String)> = lambdas
            .iter()
            .map(|&l| {
                let sel: Vec<&ResultRow> = paint_rows.iter().copied().filter(|r| r.trial.lambda() == Some(l)).collect();
                (
                    l,
                    median(sel.iter().map(|r| metric(r)).collect()),
                    median(sel.iter().map(|r| r.summary.reward_median).collect()),
                    failed_episodes(&sel),
                )
            })
            .collect();
        let chosen = per
            .iter()
            .filter(|x| better(x.1, pid_m))
            .max_by(|a, b| a.2.total_cmp(&b.2))
            .or_else(|| per.iter().reduce(|a, b| if better(b.1, a.1) { b } else { a }));
        let Some(&(l, m, r, ref failed)) = chosen else { continue };
        let paper = paper::GOALS.iter().find(|g| g.0 == goal).map_or((f64::NAN, f64::NAN), |g| (g.1, g.2));
        let _ = writeln!(
            s,
            "| {p} | {goal} % | {pid_t} | {pid_m:.1} | {pid_r:.0} | {l} | {m:.1}{} | {r:.0} | {:.0} | {:.0} | {failed} |",
            if better(m, pid_m) { "" } else { " (not beyond PID)" },
            paper.0,
            paper.1
        );
    }
    s.push('\n');
    s
}

//! Tests of the sweep files, trial ids, cache keys and the report from result rows.

use std::collections::BTreeSet;
use std::path::Path;

use sim_server::SimConfig;

use crate::evaluate::{CaseMetrics, EpisodeMetrics, EventProfile};
use crate::learn::{Lambda, Profile};
use crate::sweep::cache::{data_key, hash_of, prior_key, reward_key};
use crate::sweep::grid::SweepFile;
use crate::sweep::report::report;
use crate::sweep::results::{ResultRow, RESULTS_FILE};
use crate::sweep::trial::{Arm, PaintArm, Trial};

fn sweep(text: &str) -> Result<SweepFile, crate::sweep::SweepFileError> {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("s.toml");
    std::fs::write(&path, text).expect("write");
    SweepFile::load(&path)
}

const GRID: &str = "format_version = 1\nname = \"t\"\n[grid]\npatients = [\"adult#003\", \"child#004\"]\nseeds = [0, 1]\npreferences = [\"tir2\", \"target120\"]\nlambdas = [0, 1, 2.5]\nlabel_counts = [1000, 10000]\npid_targets = [120, 140]\n";

#[test]
fn the_repository_sweep_files_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sweeps");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("sweeps/") {
        let path = e.expect("entry").path();
        if path.extension().is_some_and(|x| x == "toml") {
            SweepFile::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 8, "{n} sweep files");
    let lows = SweepFile::load(&dir.join("case-compression.toml")).expect("load");
    let t = &lows.expand(Path::new("."), Profile::Quick)[0];
    assert_eq!(t.sim.compression_lows.probability_per_step, 0.02, "the data and evaluation see compression lows");
    let mut paper = SimConfig::preset("paper").expect("preset");
    paper.compression_lows = t.sim.compression_lows.clone();
    assert_eq!(t.sim, paper, "the file's [sim] table lies over the paper preset");
    let targets = SweepFile::load(&dir.join("bg-targets.toml")).expect("load");
    assert_eq!(
        targets.grid.patients,
        ["adolescent#006", "adult#003", "child#004"],
        "the paper's three median patients"
    );
    assert_eq!(targets.sim, SimConfig::preset("paper").expect("preset"));
    // the fresh-critics table: the same trials but for the tunings' critics, so the same
    // priors and reward models (one cache) and other trial ids
    let fresh = SweepFile::load(&dir.join("bg-targets-fresh-critics.toml")).expect("load");
    let (a, b) = (targets.expand(Path::new("."), Profile::Paper), fresh.expand(Path::new("."), Profile::Paper));
    assert_eq!((a.len(), b.len()), (333, 279), "λ = 0 (π_priori) is left to bg-targets.toml");
    assert!(b.iter().all(|t| t.train.tune_critics == crate::learn::config::TuneCritics::Fresh));
    let keys = |t: &Trial| (prior_key(t), reward_key(t, t.paint().expect("paint")));
    assert_eq!(keys(&a[1]), keys(&b[0]), "λ = 0.5 of adolescent#006, seed 0, target 100 in both");
    assert_ne!(a[1].compute_id(), b[0].compute_id());
    // issue 16, item 4: each table once more on SPEC's demonstrator, adult#003 seed 0, the
    // grid otherwise the paper-demonstrator file's
    for name in ["bg-targets", "common-goals"] {
        let load = |f: String| SweepFile::load(&dir.join(f)).expect("load");
        let (paper, spec) = (load(format!("{name}.toml")), load(format!("{name}-spec.toml")));
        assert_eq!(spec.sim, SimConfig::default(), "{name}-spec: SPEC's demonstrator");
        assert_eq!(
            (spec.grid.patients.as_slice(), spec.grid.seeds.as_slice()),
            (&["adult#003".to_string()][..], &[0][..])
        );
        assert_eq!((spec.grid.preferences, spec.grid.lambdas), (paper.grid.preferences, paper.grid.lambdas), "{name}");
        assert_eq!(spec.grid.pid_targets, paper.grid.pid_targets, "{name}");
    }
    // the case studies at the larger λ: the same priors and reward models as at λ ≤ 5
    for name in ["case-meal", "case-compression"] {
        let load = |f: String| SweepFile::load(&dir.join(f)).expect("load");
        let (base, high) = (load(format!("{name}.toml")), load(format!("{name}-high-lambda.toml")));
        let (a, b) = (base.expand(Path::new("."), Profile::Medium), high.expand(Path::new("."), Profile::Medium));
        assert_eq!(high.grid.lambdas.iter().map(|l| l.get()).collect::<Vec<_>>(), [0.0, 25.0, 100.0]);
        assert_eq!(
            (a[0].sim.clone(), keys(&a[0])),
            (b[0].sim.clone(), keys(&b[0])),
            "{name}: λ = 0 of the first patient"
        );
    }
}

#[test]
fn a_sim_preset_is_named_and_checked() {
    let e = sweep(&GRID.replace("[grid]", "sim_preset = \"papers\"\n[grid]")).expect_err("unknown").to_string();
    assert!(
        e.contains("s.toml") && e.contains("sim_preset: invalid configuration: unknown simulation preset 'papers'"),
        "{e}"
    );
    let spec = sweep(&GRID.replace("[grid]", "sim_preset = \"spec\"\n[grid]")).expect("spec");
    assert_eq!(spec.sim, SimConfig::default());
    let over = sweep(&format!("sim_preset = \"paper\"\n{GRID}[sim.bolus]\ncarb_fraction = 1.0\n")).expect("over");
    assert_eq!((over.sim.bolus.carb_fraction, over.sim.demonstrator.gain_scale.ki), (1.0, 5.0), "key by key");
}

/// A result row for `t` with `reward` (every episode) and mean CGM `mean_cgm`.
fn row_of(t: &Trial, reward: f64, mean_cgm: f64) -> ResultRow {
    let summary = crate::evaluate::PolicySummary {
        policy: "paint".into(),
        episodes: 5,
        failures: 0,
        reward_median: reward,
        reward_min: reward,
        reward_max: reward,
        metrics: EpisodeMetrics {
            tir_pct: 90.0,
            tbr_pct: 1.0,
            tar_pct: 9.0,
            cov_pct: 30.0,
            mean_cgm_mg_dl: mean_cgm,
            mean_basal_u_per_min: 0.02,
        },
        case: CaseMetrics::default(),
    };
    ResultRow {
        trial: t.clone(),
        summary,
        wall_s: [1.0, 2.0, 3.0],
        started_unix_s: 0.0,
        finished_unix_s: 0.0,
        trainer_revision: String::new(),
        simd: String::new(),
    }
}

/// The trials of a sweep file named "t" whose `[grid]` table is `grid`, expanded at the
/// quick profile with the paper's tuning.
fn grid_trials(grid: &str) -> Vec<Trial> {
    tuned_grid_trials("paper", grid)
}

/// [`grid_trials`] with the tuning `tuning` ("paper" or "slider").
fn tuned_grid_trials(tuning: &str, grid: &str) -> Vec<Trial> {
    let text = format!("format_version = 1\nname = \"t\"\ntuning = \"{tuning}\"\n[grid]\n{grid}");
    let file: SweepFile = toml::from_str(&text).expect("toml");
    file.expand(Path::new("/x"), Profile::Quick)
}

/// The rows of a one-patient, one-seed slider sweep over `grid_tail` (preferences, λ and
/// PID targets), each made by `row` and then, on a PAINT trial, changed by `harm(λ, row)`.
fn slider_rows(
    grid_tail: &str,
    row: &dyn Fn(&Trial) -> ResultRow,
    harm: &dyn Fn(f64, &mut ResultRow),
) -> Vec<ResultRow> {
    tuned_grid_trials("slider", &format!("patients = [\"adult#003\"]\nseeds = [0]\n{grid_tail}"))
        .iter()
        .map(|t| {
            let mut r = row(t);
            if let Some(l) = t.lambda() {
                harm(l, &mut r);
            }
            r
        })
        .collect()
}

/// A slider sweep's BG-target table: per patient and seed the safe range stops before the
/// first harmful point, the chosen λ is the smallest safe one within ±5 mg/dL of the PID.
#[test]
fn the_slider_bg_target_table_picks_the_smallest_safe_lambda_that_reaches_the_target() {
    let table = |harm: &dyn Fn(f64, &mut ResultRow)| {
        let row = |t: &Trial| match (t.pid_target(), t.lambda()) {
            (Some(100.0), _) => row_of(t, -30_000.0, 120.0),
            (Some(_), _) => row_of(t, -22_000.0, 150.0),
            (None, Some(l)) => row_of(t, -20_000.0 - 1_000.0 * l, 150.0 - 14.0 * l),
            _ => unreachable!("every trial is a PID or a PAINT trial with a λ"),
        };
        let rows = slider_rows(
            "preferences = [\"target100\"]\nlambdas = [0, 1, 2, 3, 4]\npid_targets = [100, 144]\n",
            &row,
            harm,
        );
        assert!(crate::sweep::slider_tables::is_slider(&rows));
        // each patient and target's λ-curve is drawn
        let dir = tempfile::tempdir().expect("tmp");
        let figures = crate::sweep::figures::figures(&rows, dir.path()).expect("figures");
        assert_eq!(figures.len(), 1, "{figures:?}");
        assert!(dir.path().join("lambda-curve-adult_003-s0-target100.png").is_file());
        crate::sweep::tables::markdown_report(&rows)
    };
    // mean CGM 150, 136, 122, 108, 94: λ = 2 is the first within 5 of the PID's 120; λ = 4
    // fails an episode, so the safe range ends at 3
    let md = table(&|l, r| r.summary.failures = usize::from(l == 4.0));
    assert!(
        md.contains("| 100 | -30000 (mean BG 120.0) | -22000 (mean BG 122.0) | yes | 2 | 3 | 1 | 0 of 5 | 0 |"),
        "{md}"
    );
    assert!(md.contains("| none | -22000 (mean BG 150.0) | -20000 (mean BG 150.0) |"), "{md}");
    // a TBR above the PID's and π_priori's at λ = 2 ends the range at 1: the target is not
    // reached safely, and the table says so at the safe point closest to it
    let md = table(&|l, r| r.summary.metrics.tbr_pct = if l == 2.0 { 4.0 } else { 1.0 });
    assert!(md.contains("| 100 | -30000 (mean BG 120.0) | -21000 (mean BG 136.0) | **no** | 1 | 1 | 1 |"), "{md}");
    assert!(md.contains("target achieved on 0 of 1"), "{md}");
}

/// A slider sweep's case study: with feedback is the end of each curve's safe range
/// (against the demonstrator's PID and π_priori), and the verdict is the paper's criterion
/// on the medians.
#[test]
fn the_slider_case_table_takes_the_end_of_the_safe_range() {
    let table = |harm: &dyn Fn(f64, &mut ResultRow)| {
        let row = |t: &Trial| {
            let mut r = row_of(t, -22_000.0, 150.0);
            if let Some(l) = t.lambda() {
                r.summary.reward_median = -20_000.0 - 100.0 * l;
                r.summary.case.meals = 30;
                r.summary.case.post_meal_tir_pct = Some(30.0 + 4.0 * l);
                r.summary.case.pre_meal_basal_u_per_min = Some(0.02 + 0.01 * l);
                r.summary.case.post_meal_basal_u_per_min = Some(0.02 + 0.005 * l);
                r.summary.case.meal_profile =
                    EventProfile::of(&[50], -40, 100, &[120.0; 300], &[0.02 + 0.005 * l; 300]);
            }
            r
        };
        let rows = slider_rows("preferences = [\"meal\"]\nlambdas = [0, 1, 2, 3]\npid_targets = [144]\n", &row, harm);
        crate::sweep::tables::markdown_report(&rows)
    };
    // λ = 3 fails an episode: with feedback is λ = 2, post-meal TIR 30 → 38 (8 points up)
    let md = table(&|l, r| r.summary.failures = usize::from(l == 3.0));
    assert!(md.contains("Case study 1 on the slider"), "{md}");
    assert!(md.contains("with no failed episode at a chosen point: **yes**. λ with feedback (the safe range's end) per patient and seed (patients in alphabetical order, then seeds): 2; n = 1"), "{md}");
    assert!(md.contains("| post-meal TIR % (2 h) | 30.0 | 38.0 | 33.2 | 44.2 |"), "{md}");
    assert!(md.contains("| basal 2 h after meals, U/min | 0.0200 | 0.0300 |"), "{md}");
    assert!(md.contains("| largest basal in the 2 h after meals, U/min | 0.0200 | 0.0300 | 0.026 | 0.046 |"), "{md}");
    // a TBR above the PID's and π_priori's at λ = 2 ends the range at 1: 4 points up, not 5
    let md = table(&|l, r| r.summary.metrics.tbr_pct = if l == 2.0 { 4.0 } else { 1.0 });
    assert!(md.contains("**no**. λ with feedback (the safe range's end) per patient and seed (patients in alphabetical order, then seeds): 1;"), "{md}");
    assert!(md.contains("| post-meal TIR % (2 h) | 30.0 | 34.0 |"), "{md}");
}

/// The BG-target table: λ > 0 per target, the "none" row from π_priori (one per patient
/// and seed) against the PID at 144, and the counts of rows won and targets achieved.
#[test]
fn the_bg_target_table_counts_wins_and_targets() {
    let rows: Vec<ResultRow> = grid_trials(
        "patients = [\"adult#003\", \"child#004\"]\nseeds = [0]\npreferences = [\"target100\", \"target140\"]\nlambdas = [0, 1, 2.5]\npid_targets = [100, 140, 144]\n",
    )
    .iter()
        .map(|t| match (t.pid_target(), t.preference(), t.lambda()) {
            (Some(target), _, _) => row_of(t, -20_000.0, target),
            (None, _, Some(0.0)) => row_of(t, -20_500.0, 150.0),
            // λ = 1 meets its target (within 5 mg/dL), λ = 2.5 misses it but scores better
            (None, Some(p), Some(l)) => {
                let target: f64 = p.trim_start_matches("target").parse().expect("target");
                let reward = if target == 100.0 { -19_000.0 } else { -21_000.0 };
                if l == 1.0 {
                    row_of(t, reward, target + 3.0)
                } else {
                    row_of(t, reward + 5_000.0, target + 20.0)
                }
            }
            _ => unreachable!("every trial is a PID or a PAINT trial with a λ"),
        })
        .collect();
    let md = crate::sweep::tables::markdown_report(&rows);
    assert!(
        md.contains(
            "| 100 | -20000 (-20000 … -20000) (mean BG 100.0) | -19000 (-19000 … -19000) (mean BG 103.0) | 1 | 2 | -34490 | -33420 | 0 of 10 |"
        ),
        "{md}"
    );
    assert!(
        md.contains(
            "| none | -20000 (-20000 … -20000) (mean BG 144.0) | -20500 (-20500 … -20500) (mean BG 150.0) | 0 | 2 |"
        ),
        "{md}"
    );
    assert!(md.contains("on 1 of 3 rows (the paper: 6 of 7); target achieved on 2 of 2"), "{md}");
    // the none row sits where the paper puts it, between 140 and 160
    assert!(md.find("| 140 |") < md.find("| none |"), "{md}");
}

/// Each λ of a BG-target row is compared with the PID over its own patients and seeds: a
/// larger λ run on one patient of two (a second sweep file merged into the report) is held
/// against that patient's PID, not the median of both, for the target and the reward alike.
#[test]
fn the_bg_target_table_holds_each_lambda_against_the_pid_of_its_own_patients() {
    let rows: Vec<ResultRow> = grid_trials(
        "patients = [\"adult#003\", \"child#004\"]\nseeds = [0]\npreferences = [\"target100\"]\nlambdas = [0, 1, 100]\npid_targets = [100, 144]\n",
    )
    .iter()
    .filter(|t| !(t.patient == "child#004" && t.lambda() == Some(100.0)))
    .map(|t| match (t.pid_target(), t.lambda()) {
        (Some(_), _) if t.patient == "adult#003" => row_of(t, -30_000.0, 100.0),
        (Some(_), _) => row_of(t, -40_000.0, 120.0),
        (None, Some(100.0)) => row_of(t, -28_000.0, 104.0),
        (None, Some(_)) => row_of(t, -25_000.0, 150.0),
        _ => unreachable!("every trial is a PID or a PAINT trial with a λ"),
    })
    .collect();
    let md = crate::sweep::tables::markdown_report(&rows);
    // against both patients' PID (median −35,000, mean BG 110) λ = 100 would miss the
    // target by 6 mg/dL and be compared with the child's PID too
    assert!(
        md.contains("| 100 | -30000 (mean BG 100.0) | -28000 (mean BG 104.0) | 100 | 1 | -34490 | -33420 | 0 of 5 |"),
        "{md}"
    );
    assert!(md.contains("target achieved on 1 of 1"), "{md}");
}

/// The common-goals table compares like with like: mid-sweep the PID target search has run
/// for every patient and the PAINT rows for one, and the PID side is that patient's.
#[test]
fn the_goal_table_takes_the_pid_of_the_patients_paint_covers() {
    let rows: Vec<ResultRow> = grid_trials(
        "patients = [\"adult#003\", \"child#004\"]\nseeds = [0]\npreferences = [\"tir2\"]\nlambdas = [0, 1]\npid_targets = [100, 140]\n",
    )
    .iter()
        .filter(|t| t.pid_target().is_some() || t.patient == "adult#003")
        .map(|t| {
            let child = t.patient == "child#004";
            let tir = match (t.pid_target(), t.lambda()) {
                (Some(100.0), _) => 80.0 - if child { 20.0 } else { 0.0 },
                (Some(_), _) => 85.0 - if child { 20.0 } else { 0.0 },
                (None, Some(0.0)) => 78.0,
                _ => 82.0,
            };
            let mut row = row_of(t, -20_000.0, 140.0);
            row.summary.metrics.tir_pct = tir;
            if t.lambda() == Some(1.0) {
                row.summary.failures = 2;
            }
            row
        })
        .collect();
    let md = crate::sweep::tables::markdown_report(&rows);
    // adult#003's own best PID (85 % at 140), not the two patients' median (75 %), which
    // λ = 1's 82 % would have beaten; the chosen λ's failed episodes beside it
    assert!(
        md.contains(
            "| tir2 | tir % | 140 | 85.0 | -20000 | 1 | 82.0 (not beyond PID) | -20000 | -34489 | -24180 | 2 of 5 |"
        ),
        "{md}"
    );
}

/// The common goals on the slider: the PID search's best target by the paper's rule (the
/// best TIR among rewards above −35,000), per patient and seed the best TIR in the safe
/// range against the PID at that target, achieved only beyond the PID and without a failure.
#[test]
fn the_slider_goal_table_picks_the_best_metric_in_each_safe_range() {
    let table = |harm: &dyn Fn(&str, f64, &mut ResultRow)| {
        let rows: Vec<ResultRow> = tuned_grid_trials(
            "slider",
            "patients = [\"adult#003\", \"child#004\"]\nseeds = [0]\npreferences = [\"tir3\"]\nlambdas = [0, 1, 2, 3]\npid_targets = [100, 120, 140]\n",
        )
        .iter()
        .map(|t| {
            // the PID at 100 has the best TIR but a reward below −35,000: 120 is the best
            let (reward, tir) = match (t.pid_target(), t.lambda()) {
                (Some(100.0), _) => (-40_000.0, 90.0),
                (Some(120.0), _) => (-30_000.0, 80.0),
                (Some(_), _) => (-21_000.0, 70.0),
                (None, Some(l)) => (-20_000.0 - 1_000.0 * l, 70.0 + 5.0 * l),
                _ => unreachable!("every trial is a PID or a PAINT trial with a λ"),
            };
            let mut r = row_of(t, reward, 150.0);
            r.summary.metrics.tir_pct = tir;
            if let Some(l) = t.lambda() {
                harm(&t.patient, l, &mut r);
            }
            r
        })
        .collect();
        crate::sweep::tables::markdown_report(&rows)
    };
    // TIR 70, 75, 80, 85 over λ 0…3: the safe range runs to 3 on both, the best is λ = 3
    let md = table(&|_, _, _| {});
    assert!(md.contains("## Common goals on the slider"), "{md}");
    assert!(md.contains("| tir3 | tir % | 120 | 80.0 | -30000 | 85.0 | -23000 | yes | 3, 3 | 3, 3 | 2 | 0 of 10 | -34489 | -24180 |"), "{md}");
    // child#004 fails an episode at λ = 2: its range ends at 1 (75 %), the median of 85 and
    // 75 is 80, not beyond the PID's 80
    let md = table(&|p, l, r| r.summary.failures = usize::from(p == "child#004" && l == 2.0));
    assert!(
        md.contains("| tir3 | tir % | 120 | 80.0 | -30000 | 80.0 | -22000 | **no** | 3, 1 | 3, 1 | 2 | 0 of 10 |"),
        "{md}"
    );
    // a tie keeps the smaller λ (λ = 2 and 3 equal on adult#003)
    let md = table(&|p, l, r| {
        if p == "adult#003" && l == 3.0 {
            r.summary.metrics.tir_pct = 80.0;
        }
    });
    assert!(md.contains("| 2, 3 | 3, 3 |"), "{md}");
    assert!(!md.contains("## Common goals (paper's rule)"), "the paper tuning's goal table is not the slider's");
    assert!(!md.contains("nothing is beyond it |"), "a PID best above 0 is no floor: {md}");
}

/// A TBR goal whose PID search's best is 0.0 % cannot be met, and its row says why.
#[test]
fn a_goal_whose_pid_best_is_at_the_floor_says_so() {
    let rows: Vec<ResultRow> = tuned_grid_trials(
        "slider",
        "patients = [\"adult#003\"]\nseeds = [0]\npreferences = [\"tbr1\"]\nlambdas = [0, 1]\npid_targets = [140, 160]\n",
    )
    .iter()
    .map(|t| {
        let mut r = row_of(t, -21_000.0, 150.0);
        r.summary.metrics.tbr_pct = if t.pid_target() == Some(140.0) { 0.4 } else { 0.0 };
        r
    })
    .collect();
    let md = crate::sweep::tables::markdown_report(&rows);
    assert!(
        md.contains("| tbr1 | tbr % | 160 | 0.0 | -21000 | 0.0 | -21000 | **no** (the PID's best is 0.0: nothing is beyond it) |"),
        "{md}"
    );
}

/// Rows as a sweep of the robustness and case-study kind would leave them (no training),
/// with the paper's tuning (the slider's case table has its own test).
#[test]
fn report_tables_and_figures_from_rows() {
    let file: SweepFile = toml::from_str(
        "format_version = 1\nname = \"t\"\ntuning = \"paper\"\n[grid]\npatients = [\"adult#003\"]\nseeds = [0, 1]\npreferences = [\"tir2\", \"meal\"]\nlambdas = [0, 2.5]\nlabel_counts = [250, 1000]\npid_targets = [144]\n",
    )
    .expect("toml");
    let dir = tempfile::tempdir().expect("tmp");
    let trials = file.expand(dir.path(), Profile::Quick);
    let profile =
        |lift: f64| EventProfile::of(&[50, 150], -40, 100, &vec![120.0 + lift; 300], &vec![0.02 + lift / 1e4; 300]);
    let mut text = String::new();
    for t in &trials {
        let lambda = t.lambda().unwrap_or(0.0);
        let label_count = t.paint().map_or(0, |a| a.label_count);
        let reward = -30_000.0 + 1_000.0 * lambda + label_count as f64 + 10.0 * t.seed as f64;
        let mut row = row_of(t, reward, 140.0);
        // one failing seed among the tir2 λ = 2.5 rows with 1,000 labels
        if t.paint().is_some_and(|a| a.preference == "tir2" && label_count == 1000) && lambda == 2.5 && t.seed == 1 {
            row.summary.failures = 3;
        }
        row.summary.case = CaseMetrics {
            meals: 2,
            post_meal_tir_pct: Some(30.0 + 4.0 * lambda),
            meal_profile: profile(lambda),
            ..Default::default()
        };
        text.push_str(&serde_json::to_string(&row).expect("json"));
        text.push('\n');
    }
    std::fs::write(dir.path().join(RESULTS_FILE), &text).expect("results");
    let out = dir.path().join("report");
    let rows = report(&[dir.path().to_path_buf()], &out).expect("report");
    assert_eq!(rows.len(), trials.len());
    let md = std::fs::read_to_string(out.join("report.md")).expect("md");
    // the range over the two seeds, the case table with the paper's numbers, the figures
    assert!(md.contains("| 2 | -29745 (-29750 … -29740) |"), "{md}");
    // the failed episodes are summed over the two seeds' trials, beside the medians
    assert!(
        md.contains("| 2.5 | 1000 | 0 | 0 | 2 | -26495 (-26500 … -26490) | 90.0 | 1.0 | 30.0 | 140.0 | 3 of 10 |"),
        "{md}"
    );
    assert!(
        md.contains("| 2.5 | 250 | 0 | 0 | 2 | -27245 (-27250 … -27240) | 90.0 | 1.0 | 30.0 | 140.0 | 0 of 10 |"),
        "{md}"
    );
    assert!(md.contains("| 144 | 2 | -29995 (-30000 … -29990) | 90.0 | 1.0 | 30.0 | 140.0 | 0 of 10 |"), "{md}");
    assert!(md.contains("## Case study 1: meal pre-emption") && md.contains("λ = 2.5"), "{md}");
    assert!(md.contains("| post-meal TIR % (2 h) | 30.0 | 40.0 | 33.2 | 44.2 |"), "{md}");
    for f in ["robustness-label-count.png", "case-meal.png"] {
        assert!(md.contains(&format!("]({f})")), "{f} linked");
        assert_eq!(&std::fs::read(out.join(f)).expect("png")[1..4], b"PNG");
    }
    assert!(!out.join("robustness-noise.png").exists(), "no curve where nothing varies");
    // rows of an earlier build (no case metrics, mean CGM named mean_bg_mg_dl, no simd) still read
    let old = text.lines().next().expect("row").replace(",\"meals\":2", "").replace("mean_cgm_mg_dl", "mean_bg_mg_dl");
    assert!(old.contains(",\"simd\":\"\""), "{old}");
    let old = old.replace(",\"simd\":\"\"", "");
    let old: ResultRow = serde_json::from_str(&old).expect("older row");
    assert_eq!((old.summary.case.meals, old.summary.metrics.mean_cgm_mg_dl), (0, 140.0));
    assert_eq!(old.simd, "", "rows of builds before the field read with it empty");
}

#[test]
fn grid_expansion_and_stable_ids() {
    let s = sweep(GRID).expect("sweep");
    let trials = s.expand(Path::new("/x"), Profile::Quick);
    // 2 patients × 2 seeds × (2 preferences × 2 label counts × 3 λ + 2 PID targets)
    assert_eq!(trials.len(), 2 * 2 * (2 * 2 * 3 + 2));
    assert_eq!(trials.iter().filter(|t| t.pid_target().is_some()).count(), 8);
    assert!(trials.iter().enumerate().all(|(i, t)| t.index == i));
    let ids: BTreeSet<&str> = trials.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids.len(), trials.len(), "ids are unique");
    // the id does not depend on where the sweep runs
    assert_eq!(s.expand(Path::new("/elsewhere"), Profile::Quick)[5].id, trials[5].id);
    assert_ne!(s.expand(Path::new("/x"), Profile::Paper)[5].id, trials[5].id);
}

/// `--patients` / `--seeds` inside the file's grid keep each trial's index and id, so a
/// sweep run seed by seed resumes as the whole grid and processes on disjoint restrictions
/// can share one folder; outside it the grid takes the given lists.
#[test]
fn a_restricted_sweep_keeps_the_grids_ids() {
    let s = sweep(GRID).expect("sweep");
    let all = s.expand(Path::new("/x"), Profile::Quick);
    let seed1 = s.expand_restricted(Path::new("/x"), Profile::Quick, None, Some(&[1])).expect("restricted");
    assert_eq!(seed1.len(), all.len() / 2);
    for t in &seed1 {
        assert_eq!(t.seed, 1);
        assert_eq!(all[t.index].id, t.id, "trial {} keeps the full grid's id", t.index);
    }
    let every = ["all".to_string()];
    let both = ["child#004".to_string()];
    let a = s.expand_restricted(Path::new("/x"), Profile::Quick, Some(&both), Some(&[0])).expect("restricted");
    assert!(a.iter().all(|t| t.patient == "child#004" && t.seed == 0 && all[t.index].id == t.id));
    // patients the file does not list: the grid with them in it
    let cohort = s.expand_restricted(Path::new("/x"), Profile::Quick, Some(&every), None).expect("all");
    assert_eq!(cohort.len(), 30 * all.len() / 2);
    assert_eq!(cohort[0].index, 0);
    let e = s.expand_restricted(Path::new("/x"), Profile::Quick, Some(&["child#099".to_string()]), None).unwrap_err();
    assert!(e.contains("child#099"), "{e}");
}

/// The local pool runs the PID jobs first, then takes each π_priori's jobs in turn, so
/// that two workers never start two jobs of one untrained prior while another prior waits.
#[test]
fn the_pool_interleaves_the_priors() {
    let s = sweep(GRID).expect("sweep");
    let trials = s.expand(Path::new("/x"), Profile::Quick);
    let jobs = crate::sweep::pool::schedule(&trials, crate::sweep::group_jobs(&trials), |_| false);
    // 2 patients × 2 seeds = 4 priors, 4 jobs each (2 preferences × 2 label counts), 8 PIDs
    assert_eq!(jobs.len(), 4 * 4 + 8);
    let key = |job: &Vec<usize>| {
        let t = &trials[job[0]];
        if t.paint().is_some() {
            prior_key(t)
        } else {
            "pid".into()
        }
    };
    let keys: Vec<String> = jobs.iter().map(key).collect();
    assert!(keys[..8].iter().all(|k| k == "pid"), "the PID jobs first: {keys:?}");
    let priors = keys[8..12].iter().collect::<BTreeSet<_>>();
    assert!(priors.len() == 4 && !priors.contains(&"pid".to_string()), "then four priors: {keys:?}");
    let mut all: Vec<usize> = jobs.iter().flatten().copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..trials.len()).collect::<Vec<_>>(), "every trial once");
}

/// A job a stopped run left half-trained (a saved tuning state) starts right after the PID
/// jobs, before every job that starts from nothing, whatever its place in the grid.
#[test]
fn the_pool_finishes_half_trained_jobs_first() {
    let s = sweep(GRID).expect("sweep");
    let trials = s.expand(Path::new("/x"), Profile::Quick);
    let plain = crate::sweep::pool::schedule(&trials, crate::sweep::group_jobs(&trials), |_| false);
    // the last PAINT job of the plain order is the one a stopped run left half-trained
    let saved = trials[plain.last().expect("jobs")[0]].id.clone();
    let jobs = crate::sweep::pool::schedule(&trials, crate::sweep::group_jobs(&trials), |t| t.id == saved);
    assert_eq!(jobs.len(), plain.len());
    assert!(jobs[..8].iter().all(|job| trials[job[0]].paint().is_none()), "the PID jobs still first");
    assert_eq!(trials[jobs[8][0]].id, saved, "then the half-trained job");
    // the rest in the plain order
    let rest: Vec<&Vec<usize>> = plain.iter().filter(|job| trials[job[0]].id != saved).collect();
    assert_eq!(jobs.iter().filter(|job| trials[job[0]].id != saved).collect::<Vec<_>>(), rest);
}

/// A saved tuning state counts once its commit point is written: a folder a first save
/// left without `state.json` (or one being removed) does not move its job forward.
#[test]
fn a_tuning_state_counts_from_its_commit_point() {
    let dir = tempfile::tempdir().expect("tmp");
    let s = sweep(GRID).expect("sweep");
    let t = s.expand(dir.path(), Profile::Quick).into_iter().find(|t| t.paint().is_some()).expect("a PAINT trial");
    assert!(!crate::sweep::trial::has_tuning_state(&t));
    let state = crate::sweep::trial::tuning_state_dir(&t);
    std::fs::create_dir_all(&state).expect("mkdir");
    std::fs::write(state.join("state.bin"), b"staged").expect("write");
    assert!(!crate::sweep::trial::has_tuning_state(&t), "no commit point yet");
    std::fs::write(state.join("state.json"), b"{}").expect("write");
    assert!(crate::sweep::trial::has_tuning_state(&t));
    // and what the trial does once its rows are in
    crate::learn::resume::Resume::new(&state).clear();
    assert!(!crate::sweep::trial::has_tuning_state(&t), "a cleared state does not count");
}

#[test]
fn cache_keys_change_when_and_only_when_a_relevant_value_does() {
    let s = sweep(GRID).expect("sweep");
    let trials = s.expand(Path::new("/x"), Profile::Quick);
    let t = trials[0].clone();
    let arm = t.paint().expect("a PAINT trial").clone();
    let reward_key = |t: &Trial| reward_key(t, t.paint().expect("a PAINT trial"));
    let with_arm = |arm: PaintArm| Trial { arm: Arm::Paint(arm), ..t.clone() };
    // λ changes neither the prior nor the reward model
    let other_lambda = with_arm(PaintArm { lambda: Lambda::new(2.5).expect("λ"), ..arm.clone() });
    assert_eq!(prior_key(&other_lambda), prior_key(&t));
    assert_eq!(reward_key(&other_lambda), reward_key(&t));
    // the preference changes the reward model, not the prior
    let other_pref = with_arm(PaintArm { preference: "tbr1".into(), ..arm.clone() });
    assert_eq!(prior_key(&other_pref), prior_key(&t));
    assert_ne!(reward_key(&other_pref), reward_key(&t));
    // the prior's epochs change the prior only
    let mut more = t.clone();
    more.train.prior_epochs += 1;
    assert_ne!(prior_key(&more), prior_key(&t));
    assert_eq!(reward_key(&more), reward_key(&t));
    // the seed changes the data, hence both
    let seed = Trial { seed: 9, ..t.clone() };
    assert_ne!(prior_key(&seed), prior_key(&t));
    assert_ne!(reward_key(&seed), reward_key(&t));
    let d = SimConfig::default();
    assert_ne!(data_key("adult#003", 0, 100, &d), data_key("adult#003", 0, 101, &d));
    // compression lows in the data change the data, hence both, and the trial's id
    let mut lows = t.clone();
    lows.sim.compression_lows.probability_per_step = 0.02;
    assert_ne!(prior_key(&lows), prior_key(&t));
    assert_ne!(reward_key(&lows), reward_key(&t));
    assert_ne!(hash_of(&lows), hash_of(&t));
    // the default config is left out of the trial file, so earlier sweeps keep their ids
    assert!(!serde_json::to_string(&t).expect("json").contains("compression_lows"));
    // standardised rewards change what π_priori learns, not the data or the reward model
    let mut standardised = t.clone();
    standardised.train.td3bc.reward_norm = crate::learn::td3bc::RewardNorm::Standardise;
    assert_ne!(prior_key(&standardised), prior_key(&t));
    assert_eq!(reward_key(&standardised), reward_key(&t));
    assert!(!serde_json::to_string(&t).expect("json").contains("reward_norm"));
}

/// A slider setting given as the sweep file's line `line` (`key = "value"`) changes the
/// slider's actor only: the same data, π_priori and reward models (one cache), other trial
/// ids, its default is left out of the trial (files without it keep their ids), and the
/// paper's tuning refuses it. The plain and the set trial.
fn a_slider_setting_changes_the_tuning_and_nothing_before_it(line: &str, field: &str) -> (Trial, Trial) {
    let grid = "patients = [\"adult#003\"]\nseeds = [2]\npreferences = [\"target100\"]\nlambdas = [1]\n";
    let plain = tuned_grid_trials("slider", grid);
    let text = format!("format_version = 1\nname = \"t\"\ntuning = \"slider\"\n{line}\n[grid]\n{grid}");
    let file: SweepFile = toml::from_str(&text).expect("toml");
    let set = file.expand(Path::new("/x"), Profile::Quick);
    assert_eq!(plain.len(), set.len());
    let (a, b) = (plain[0].clone(), set[0].clone());
    let keys = |t: &Trial| (prior_key(t), reward_key(t, t.paint().expect("paint")));
    assert_eq!(keys(&a), keys(&b), "one cache serves both");
    assert_ne!(a.compute_id(), b.compute_id());
    assert!(!serde_json::to_string(&a).expect("json").contains(&format!("\"{field}\"")), "the default is left out");
    let value = line.split_once(" = ").expect("key = value").1;
    assert!(serde_json::to_string(&b).expect("json").contains(&format!("\"{field}\":{value}")));
    // a sweep file that names it on the paper's tuning (no slider) is an error, not ignored
    let paper = format!("format_version = 1\nname = \"t\"\ntuning = \"paper\"\n{line}\n[grid]\n{grid}");
    assert!(sweep(&paper).is_err(), "{line} without the slider's tuning");
    (a, b)
}

#[test]
fn a_slider_step_changes_the_tuning_and_nothing_before_it() {
    use crate::learn::config::SliderStep;
    let (a, b) = a_slider_setting_changes_the_tuning_and_nothing_before_it("slider_step = \"agreement\"", "step");
    let step = |t: &Trial| t.train.slider.as_ref().expect("a slider trial").step;
    assert_eq!((step(&a), step(&b)), (SliderStep::Q1, SliderStep::Agreement));
}

#[test]
fn a_slider_guard_changes_the_tuning_and_nothing_before_it() {
    use controller::slider::GuardRule;
    let (a, b) = a_slider_setting_changes_the_tuning_and_nothing_before_it("slider_guard = \"falling\"", "guard");
    let guard = |t: &Trial| t.train.slider.as_ref().expect("a slider trial").guard;
    assert_eq!((guard(&a), guard(&b)), (GuardRule::PredictiveLow, GuardRule::Falling));
}

#[test]
fn a_slider_high_guard_changes_the_tuning_and_nothing_before_it() {
    use crate::learn::config::HighGuard;
    let (a, b) = a_slider_setting_changes_the_tuning_and_nothing_before_it(
        "slider_high_guard_mg_dl = 250.0",
        "high_guard_mg_dl",
    );
    let high = |t: &Trial| t.train.slider.as_ref().expect("a slider trial").high_guard_mg_dl;
    assert_eq!((high(&a), high(&b)), (HighGuard::off(), HighGuard::At(250.0)));
    // "off" named in a file is the default: the same trial, the same id
    let grid = "patients = [\"adult#003\"]\nseeds = [2]\npreferences = [\"target100\"]\nlambdas = [1]\n";
    let text = format!(
        "format_version = 1\nname = \"t\"\ntuning = \"slider\"\nslider_high_guard_mg_dl = \"off\"\n[grid]\n{grid}"
    );
    let off: SweepFile = toml::from_str(&text).expect("toml");
    assert_eq!(off.expand(Path::new("/x"), Profile::Quick)[0].compute_id(), a.compute_id());
    let e = format!("{:#}", sweep(&format!("slider_high_guard_mg_dl = 90.0\n{GRID}")).unwrap_err());
    assert!(e.contains("above the low guard"), "{e}");
}

#[test]
fn bad_sweep_files_are_errors_before_any_work() {
    let e = format!("{:#}", sweep(&GRID.replace("tir2", "tir9")).unwrap_err());
    assert!(e.contains("unknown preference 'tir9'"), "{e}");
    let e = format!("{:#}", sweep(&GRID.replace("lambdas = [0, 1, 2.5]", "lambdas = [-1]")).unwrap_err());
    assert!(e.contains("λ must be a number >= 0"), "{e}");
    let empty = "format_version = 1\nname = \"t\"\n[grid]\npatients = [\"adult#003\"]\nseeds = []\n";
    assert!(format!("{:#}", sweep(empty).unwrap_err()).contains("the grid is empty"));
    let old = GRID.replace("format_version = 1\n", "");
    assert!(format!("{:#}", sweep(&old).unwrap_err()).contains("older sweep layout"));
    let newer = GRID.replace("format_version = 1", "format_version = 2");
    assert!(format!("{:#}", sweep(&newer).unwrap_err()).contains("version 2"));
    let e = format!("{:#}", sweep(&GRID.replace("child#004", "child#099")).unwrap_err());
    assert!(e.contains("child#099"), "{e}");
}

/// The run table: a job's rows share their start, its span ends at its last row, rows
/// without a recorded start count as rows but not as job time, and every build is named.
#[test]
fn the_run_table_sums_each_jobs_span_once() {
    let trials =
        grid_trials("patients = [\"adult#003\"]\nseeds = [0, 2]\npreferences = [\"tir2\"]\nlambdas = [0, 1]\n");
    assert_eq!(trials.len(), 4);
    let timed = [(1_000.0, 1_600.0, "abc"), (1_000.0, 1_800.0, "abc"), (2_000.0, 2_360.0, "def"), (0.0, 0.0, "")];
    let rows: Vec<ResultRow> = trials
        .iter()
        .zip(timed)
        .map(|(t, (start, end, rev))| {
            let mut r = row_of(t, -20_000.0, 150.0);
            (r.started_unix_s, r.finished_unix_s, r.trainer_revision) = (start, end, rev.into());
            r
        })
        .collect();
    let md = crate::sweep::tables::markdown_report(&rows);
    // (1,800 − 1,000) + (2,360 − 2,000) = 1,160 s = 0.32 h over 2 jobs
    assert!(
        md.contains("| t | quick | 0,2 | adult#003 | 4 | 2 | 0.32 | 1970-01-01T00:16:40Z → 1970-01-01T00:39:20Z | abc, def, unrecorded |"),
        "{md}"
    );
    assert!(
        md.contains(
            "`trainer sweep FILE --profile quick --seeds 0,2 --out DIR` for each sweep file with `name = \"t\"`"
        ),
        "{md}"
    );
}

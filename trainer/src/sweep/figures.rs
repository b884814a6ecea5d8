//! The sweep report's PNG figures: robustness curves (median reward against label count,
//! negated fraction or label noise, bars from the lowest to the highest trial, the PID
//! benchmark as a line) and CGM/basal profiles around meals and compression lows without
//! (λ = 0) and with feedback.

use std::path::Path;

use crate::evaluate::case::pool_profiles;
use crate::evaluate::{CaseMetrics, EventProfile};
use crate::sweep::plots::{profiles, robustness, Curve, Profile};
use crate::sweep::results::ResultRow;
use crate::sweep::tables::{case_split, lowest_highest, median, COMPRESSION_NAMES, MEAL_NAMES};
use crate::sweep::trial::Trial;

/// A figure written: its file name and caption.
type Figure = (String, String);

/// Writes the report's PNG figures into `out`; returns their file names and captions.
pub fn figures(rows: &[ResultRow], out: &Path) -> anyhow::Result<Vec<Figure>> {
    let mut made = robustness_figures(rows, out)?;
    made.extend(profile_figures(rows, out)?);
    made.extend(crate::sweep::slider_tables::curve_figures(rows, out)?);
    Ok(made)
}

/// One robustness curve per preference, λ and values of the other two factors, against
/// each of label count, negated fraction and label noise (only where it varies).
fn robustness_figures(rows: &[ResultRow], out: &Path) -> anyhow::Result<Vec<Figure>> {
    let mut made = Vec::new();
    let paint: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.paint().is_some()).collect();
    let pid144: Vec<f64> =
        rows.iter().filter(|r| r.trial.pid_target() == Some(144.0)).map(|r| r.summary.reward_median).collect();
    let reference = (!pid144.is_empty()).then(|| ("PID, target 144", median(pid144)));
    type Factor = fn(&Trial) -> f64;
    let factors: [(&str, &str, &str, Factor, bool); 3] = [
        (
            "robustness-label-count.png",
            "Robustness: label count",
            "labelled samples (log scale)",
            |t| t.paint().map_or(0.0, |a| a.label_count as f64),
            true,
        ),
        (
            "robustness-negated.png",
            "Robustness: negated labels",
            "fraction of labels negated",
            |t| t.paint().map_or(0.0, |a| a.negated),
            false,
        ),
        (
            "robustness-noise.png",
            "Robustness: label noise",
            "label noise, × the labels' SD",
            |t| t.paint().map_or(0.0, |a| a.noise),
            false,
        ),
    ];
    for (file, title, x_label, factor, log_x) in factors {
        // one curve per preference, λ and values of the other two factors
        let mut groups: Vec<(String, Vec<&ResultRow>)> = Vec::new();
        for r in &paint {
            let t = &r.trial;
            let others: Vec<String> =
                factors.iter().filter(|f| f.0 != file).map(|f| (f.3)(t)).map(|v| format!("{v}")).collect();
            let name =
                format!("{} λ={} ({})", t.preference().unwrap_or("?"), t.lambda().unwrap_or(0.0), others.join(", "));
            match groups.iter_mut().find(|g| g.0 == name) {
                Some(g) => g.1.push(r),
                None => groups.push((name, vec![r])),
            }
        }
        let curves: Vec<Curve> = groups
            .into_iter()
            .filter_map(|(name, sel)| {
                let mut xs: Vec<f64> = sel.iter().map(|r| factor(&r.trial)).collect();
                xs.sort_by(f64::total_cmp);
                xs.dedup();
                (xs.len() > 1).then(|| Curve {
                    name,
                    points: xs
                        .iter()
                        .map(|&x| {
                            let v: Vec<f64> =
                                sel.iter().filter(|r| factor(&r.trial) == x).map(|r| r.summary.reward_median).collect();
                            let (lo, hi) = lowest_highest(&v);
                            (x, median(v), lo, hi)
                        })
                        .collect(),
                })
            })
            .collect();
        if !curves.is_empty() {
            robustness(&out.join(file), title, x_label, &curves, reference, log_x)?;
            made.push((
                file.to_owned(),
                format!("{title}: median reward over trials, bars from the lowest to the highest trial"),
            ));
        }
    }
    Ok(made)
}

/// CGM and basal around meals and compression lows, without (λ = 0) and with feedback.
fn profile_figures(rows: &[ResultRow], out: &Path) -> anyhow::Result<Vec<Figure>> {
    let mut made = Vec::new();
    type Pick = fn(&CaseMetrics) -> Option<&EventProfile>;
    let meal_profile: Pick = |c| c.meal_profile.as_ref();
    let compression_profile: Pick = |c| c.compression_profile.as_ref();
    for (names, file, title, event, pick) in [
        (&MEAL_NAMES[..], "case-meal.png", "Case study 1: around meals", "meal's start", meal_profile),
        (
            &COMPRESSION_NAMES[..],
            "case-compression.png",
            "Case study 2: around compression lows",
            "compression low",
            compression_profile,
        ),
    ] {
        let Some((l, without, with)) = case_split(rows, names) else { continue };
        let profile = |sel: &[&ResultRow], name: String| {
            pool_profiles(sel.iter().filter_map(|r| pick(&r.summary.case))).map(|p| Profile {
                name,
                cgm: p.mean_se(false),
                basal: p.mean_se(true),
            })
        };
        let ps: Vec<Profile> =
            [profile(&without, "without feedback (λ = 0)".into()), profile(&with, format!("with feedback (λ = {l})"))]
                .into_iter()
                .flatten()
                .collect();
        if !ps.is_empty() {
            profiles(&out.join(file), title, event, &ps)?;
            made.push((file.to_owned(), format!("{title}: mean CGM and basal over events, shaded ± standard error")));
        }
    }
    Ok(made)
}

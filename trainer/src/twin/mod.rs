//! `trainer twin` (issue 42): a person's virtual patient identified from their records, so
//! that policies learnt from the records can be judged in closed loop on it.
//!
//! 1. **The person** — body weight, scheduled basal, carb ratio, correction factor, total
//!    daily insulin — from the dataset (`trainer dataset --nightscout …`) and its profile.
//! 2. **Bases** — the population patients nearest the person in those facts (log scale);
//!    each gets the person's facts and a fit ([`replay`]): eleven factors ([`FITTED`])
//!    on endogenous production, hepatic and peripheral insulin sensitivity, gastric
//!    emptying, carbohydrate absorption and bioavailability, insulin absorption and action,
//!    insulin-independent uptake and glucose's own effect on the liver, chosen by
//!    Nelder–Mead (argmin) to minimise the squared error of the replayed glucose against
//!    the recorded CGM over the training days (on Kovatchev's risk-symmetric scale by
//!    default, [`Loss`]). The base with the lowest training error is kept.
//! 3. **The ensemble** — the data's uncertainty as plausible twins: member 0 is the fit on
//!    all training days, members 1… refit on the training days resampled with replacement
//!    (a bootstrap over days, which keeps each day's autocorrelated errors together), and
//!    the other bases whose fit comes within 10 % of the best join as members too (the
//!    structure the records cannot tell apart).
//! 4. **Quality** — every member's error on held-out days (the last fraction of the
//!    records, never fitted), beside the base's own error before fitting; records that no
//!    twin fits are refused, not turned into a confident twin.

pub mod check;
pub mod judge;
pub mod meals;
pub mod replay;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use sim_server::twin::{twin_params, Fitted, Member, Person, TwinFile, FITTED, FORMAT, FORMAT_VERSION};
use sim_server::{Catalog, PatientParams};

use crate::data::own_records::{PROFILE_CARB_RATIO_KEY, PROFILE_ISF_KEY};
use crate::data::{load_data, load_sidecar, PatientData};
use replay::{Replay, WindowError};

/// Fewest training days a twin is fitted on.
pub const MIN_TRAINING_DAYS: f64 = 5.0;
/// A fitted factor stays within [1/FACTOR_LIMIT, FACTOR_LIMIT] of its base's value.
pub const FACTOR_LIMIT: f64 = 5.0;
/// A twin whose all-days member misses the held-out days by more than this RMS (mg/dL) is
/// refused: the records are not a patient of the model family (or are not one person's).
pub const MAX_HOLDOUT_RMSE_MG_DL: f64 = 40.0;
/// Another base's fit joins the ensemble when its training RMSE is within this ratio of the
/// best base's.
pub const PLAUSIBLE_RMSE_RATIO: f64 = 1.1;
/// The body-weight feature's index in the state.
const BODY_WEIGHT_FEATURE: usize = 19;

/// Everything `trainer twin` needs.
#[derive(Debug, Clone)]
pub struct TwinRequest {
    /// Dataset folder (`trainer dataset --nightscout …`, or `sim-server generate`).
    pub data: PathBuf,
    /// The patient in it.
    pub patient: String,
    /// Output folder (the twin: `twin.json`, `report.md`).
    pub out: PathBuf,
    /// Ensemble members (1 = the all-days fit only).
    pub members: usize,
    /// Fraction of the windows (the last ones) held out for the fit's quality.
    pub holdout_fraction: f64,
    /// Steps per window (480 = one day).
    pub window_steps: usize,
    /// Population bases tried.
    pub bases: usize,
    /// Population patients never used as bases (a validation leaves the true one out).
    pub exclude: Vec<String>,
    /// Carb ratio, g/U (default: the dataset's profile).
    pub carb_ratio_g_per_u: Option<f64>,
    /// Correction factor, mg/dL per U (default: the dataset's profile).
    pub isf_mg_dl_per_u: Option<f64>,
    /// Nelder–Mead iterations of the all-days fit (a bootstrap member gets half).
    pub max_iters: u64,
    /// Seed of the bootstrap draws.
    pub seed: u64,
    /// What the fit minimises.
    pub loss: Loss,
}

impl TwinRequest {
    /// The defaults for `data`/`patient` → `out`.
    pub fn new(data: PathBuf, patient: String, out: PathBuf) -> Self {
        Self {
            data,
            patient,
            out,
            members: 8,
            holdout_fraction: 0.2,
            window_steps: 480,
            bases: 3,
            exclude: Vec::new(),
            carb_ratio_g_per_u: None,
            isf_mg_dl_per_u: None,
            max_iters: 250,
            seed: 0,
            loss: Loss::Risk,
        }
    }
}

/// One base tried.
#[derive(Debug, Clone, Serialize)]
pub struct BaseFit {
    /// Population patient.
    pub base: String,
    /// Distance to the person in the facts (log scale).
    pub distance: f64,
    /// Training RMSE before fitting (the base with the person's facts), mg/dL.
    pub unfitted_train_rmse_mg_dl: f64,
    /// Held-out RMSE before fitting, mg/dL.
    pub unfitted_holdout_rmse_mg_dl: f64,
    /// Training RMSE after fitting, mg/dL.
    pub train_rmse_mg_dl: f64,
    /// Held-out RMSE after fitting, mg/dL.
    pub holdout_rmse_mg_dl: f64,
    /// Log factors found.
    pub log_factors: Vec<f64>,
    /// Cost evaluations.
    pub evaluations: u64,
}

/// What `trainer twin` found.
#[derive(Debug, Clone, Serialize)]
pub struct TwinSummary {
    /// The twin file written.
    pub file: PathBuf,
    /// Bases tried, nearest first.
    pub bases: Vec<BaseFit>,
    /// The twin (as written).
    pub twin: TwinFile,
    /// Days fitted on and held out.
    pub training_days: f64,
    /// Days held out.
    pub holdout_days: f64,
    /// Seconds taken.
    pub seconds: f64,
}

/// The person's facts from the dataset (and the request's overrides).
pub fn person_of(catalog: &Catalog, data: &PatientData, req: &TwinRequest) -> anyhow::Result<Person> {
    let t = &data.transitions;
    let sidecar = load_sidecar(&data.dir)?;
    let from_profile =
        |key: &str| sidecar.provenance.as_ref().and_then(|p| p.get(key)).and_then(serde_json::Value::as_f64);
    let simulated = catalog.patient(&t.patient).ok().filter(|_| sidecar.provenance.is_none());
    let setting = |given: Option<f64>, key: &str, sim: Option<f64>, flag: &str| {
        given
            .or_else(|| from_profile(key))
            .or(sim)
            .with_context(|| format!("the dataset's profile holds no {key} for {}; pass {flag}", t.patient))
    };
    let steps_per_day = 1440.0 / f64::from(sim_server::config::STEP_MINUTES);
    let insulin: f64 = t
        .action
        .iter()
        .zip(&t.bolus_u)
        .map(|(&a, &b)| f64::from(a) * f64::from(sim_server::config::STEP_MINUTES) + f64::from(b))
        .sum();
    let person = Person {
        name: t.patient.clone(),
        body_weight_kg: sidecar
            .patients
            .iter()
            .find(|p| p.patient == t.patient)
            .map_or(f64::from(t.state[0][BODY_WEIGHT_FEATURE]), |p| p.body_weight_kg),
        basal_u_per_min: data.basal_u_per_min,
        carb_ratio_g_per_u: setting(
            req.carb_ratio_g_per_u,
            PROFILE_CARB_RATIO_KEY,
            simulated.as_ref().map(|p| p.carb_ratio_g_per_u),
            "--carb-ratio",
        )?,
        correction_factor_mg_dl_per_u: setting(
            req.isf_mg_dl_per_u,
            PROFILE_ISF_KEY,
            simulated.as_ref().map(|p| p.correction_factor_mg_dl_per_u),
            "--isf",
        )?,
        total_daily_insulin_u: insulin / (t.len() as f64 / steps_per_day),
    };
    person.validate()?;
    Ok(person)
}

/// The distance of a population patient to the person: log-scale differences of weight,
/// basal per kg, carb ratio, correction factor and daily insulin per kg.
fn distance(p: &PatientParams, person: &Person) -> f64 {
    let bw = person.body_weight_kg;
    let pairs = [
        (p.model.body_weight_kg, bw),
        (p.basal_u_per_min() / p.model.body_weight_kg, person.basal_u_per_min / bw),
        (p.carb_ratio_g_per_u, person.carb_ratio_g_per_u),
        (p.correction_factor_mg_dl_per_u, person.correction_factor_mg_dl_per_u),
        (p.total_daily_insulin_u / p.model.body_weight_kg, person.total_daily_insulin_u / bw),
    ];
    pairs.iter().map(|&(a, b)| (a / b).ln().powi(2)).sum::<f64>().sqrt()
}

/// What the fit minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Loss {
    /// Squared error in mg/dL: every mg/dL alike.
    MgDl,
    /// Squared error on Kovatchev's symmetrised scale: 20 mg/dL off at 60 weighs as much as
    /// about 100 mg/dL off at 300, as their risks do.
    Risk,
}

/// The weighted replay error of a candidate: what Nelder–Mead minimises.
#[derive(Clone, Copy)]
struct Objective<'a> {
    replay: &'a Replay,
    base: &'a PatientParams,
    person: &'a Person,
    seed_index: usize,
    /// Weight of each window (0: not fitted on).
    weights: &'a [f64],
    loss: Loss,
}

/// The cost of a candidate no steady state or integration exists for.
const INFEASIBLE: f64 = 1e12;

impl Objective<'_> {
    fn params(&self, z: &[f64]) -> Option<Arc<PatientParams>> {
        let factors = FITTED.iter().zip(z).map(|(&p, &v)| (p, v.exp())).collect();
        twin_params(self.base, self.person, &factors, self.seed_index).ok().map(Arc::new)
    }

    /// Mean squared error over the weighted windows on the loss's scale.
    fn mse(&self, z: &[f64]) -> f64 {
        let Some(params) = self.params(z) else { return INFEASIBLE };
        let needed: Vec<bool> = self.weights.iter().map(|&w| w > 0.0).collect();
        let Some(errors) = self.replay.errors(&params, &needed) else { return INFEASIBLE };
        weighted_mse(&errors, self.weights, self.loss)
    }
}

fn weighted_mse(errors: &[WindowError], weights: &[f64], loss: Loss) -> f64 {
    let (sse, n) = errors.iter().zip(weights).fold((0.0, 0.0), |(s, n), (e, &w)| {
        let sse = match loss {
            Loss::MgDl => e.sse,
            Loss::Risk => e.sse_risk,
        };
        (s + w * sse, n + w * e.n as f64)
    });
    sse / n.max(1.0)
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        let limit = FACTOR_LIMIT.ln();
        let excess: f64 = z.iter().map(|v| (v.abs() - limit).max(0.0)).sum();
        if excess > 0.0 {
            return Ok(INFEASIBLE * (1.0 + excess));
        }
        Ok(self.mse(z))
    }
}

/// Nelder–Mead from `start` with initial steps `step` (log scale); the best log factors and
/// the number of iterations.
fn fit(objective: &Objective<'_>, start: &[f64], step: f64, iters: u64) -> anyhow::Result<(Vec<f64>, u64)> {
    let mut simplex = vec![start.to_vec()];
    for i in 0..start.len() {
        let mut v = start.to_vec();
        v[i] += step;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex).with_sd_tolerance(1e-9).map_err(|e| anyhow::anyhow!("{e}"))?;
    let result = Executor::new(objective, solver)
        .configure(|s| s.max_iters(iters))
        .run()
        .map_err(|e| anyhow::anyhow!("the twin's fit failed: {e}"))?;
    let state = result.state();
    let best = state.get_best_param().cloned().unwrap_or_else(|| start.to_vec());
    Ok((best, state.get_iter()))
}

impl CostFunction for &Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        (*self).cost(z)
    }
}

/// Refuses records a twin cannot be fitted on: too few days, no carbohydrate entries.
pub fn refuse_unfit_records(
    name: &str,
    replay: &Replay,
    n_train: usize,
    training_days: f64,
    holdout_days: f64,
) -> anyhow::Result<()> {
    if training_days < MIN_TRAINING_DAYS {
        bail!(
            "{name}: {:.1} days of records, {training_days:.1} to fit on; a twin needs at least {MIN_TRAINING_DAYS} days to fit on and some to check it (bring more records)",
            training_days + holdout_days
        );
    }
    if replay.carbs_in(0..n_train) <= 0.0 {
        bail!(
            "{name}: the records hold no carbohydrate entries; a twin's meal absorption cannot be fitted without them (log carbs in Nightscout treatments)"
        );
    }
    Ok(())
}

/// Identifies the twin and writes it into `req.out`: the records split into fitted and
/// held-out days, the nearest population bases each fitted, the best one's ensemble, the
/// twin file and its report.
pub fn identify(catalog: &Catalog, req: &TwinRequest) -> anyhow::Result<TwinSummary> {
    let started = Instant::now();
    check_request(catalog, req)?;
    let data = load_data(&req.data, &req.patient)?;
    let person = person_of(catalog, &data, req)?;
    let replay = Replay::new(&data.transitions, req.window_steps);
    let split = DaySplit::new(&replay, req.holdout_fraction);
    refuse_unfit_records(&person.name, &replay, split.n_train, split.training_days, split.holdout_days)?;
    if split.n_hold == 0 {
        tracing::warn!("twin: no held-out days (--holdout 0): the fit's quality is its training error only");
    }
    let excluded: Vec<String> = req.exclude.iter().map(|n| n.trim().replace('_', "#")).collect();
    let candidates = nearest_bases(catalog, &person, &excluded, req.bases);
    let seed_index_of = |base: &PatientParams| catalog.patient(&person.name).map_or(base.index, |p| p.index);
    let objectives: Vec<Objective<'_>> = candidates
        .iter()
        .map(|(_, base)| Objective {
            replay: &replay,
            base,
            person: &person,
            seed_index: seed_index_of(base),
            weights: &split.train_w,
            loss: req.loss,
        })
        .collect();
    let bases = candidates
        .iter()
        .zip(&objectives)
        .map(|((d, _), o)| fit_base(o, &split, *d, req.max_iters, started))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let best = (0..bases.len())
        .min_by(|&a, &b| bases[a].train_rmse_mg_dl.total_cmp(&bases[b].train_rmse_mg_dl))
        .context("no base")?;
    let base = &candidates[best].1;
    if !(bases[best].holdout_rmse_mg_dl <= MAX_HOLDOUT_RMSE_MG_DL || split.n_hold == 0) {
        bail!(
            "{}: no plausible twin fits these records: the best fit (base {}) misses the held-out days by {:.1} mg/dL RMS (at most {MAX_HOLDOUT_RMSE_MG_DL}); are the CGM, insulin and carbs one person's, in mg/dL, U and g?",
            person.name,
            base.name,
            bases[best].holdout_rmse_mg_dl
        );
    }
    let members = ensemble(&objectives[best], &split, &bases, best, req, started)?;
    let mut twin = TwinFile {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        person: person.clone(),
        seed_index: seed_index_of(base),
        members,
        fit: fit_description(req, &split, &bases, &excluded),
        meals: None,
    };
    match meals::recorded_days(&data)? {
        Some((days, info)) => {
            std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
            sim_server::atomic::write_atomically(&req.out.join(&info.file), days.to_csv().as_bytes())?;
            twin.meals = Some(info);
        }
        None => tracing::warn!(
            "twin: the records cover no whole day, so the twin keeps no meals of its own and eats the run's scenario"
        ),
    }
    twin.fit["seconds"] = serde_json::json!(started.elapsed().as_secs_f64());
    let file = twin.save(&req.out)?;
    let (training_days, holdout_days) = (split.training_days, split.holdout_days);
    let summary =
        TwinSummary { file, bases, twin, training_days, holdout_days, seconds: started.elapsed().as_secs_f64() };
    sim_server::atomic::write_atomically(&req.out.join("report.md"), report(&summary).as_bytes())?;
    Ok(summary)
}

/// Refuses a request no twin can come from (before any record is read).
fn check_request(catalog: &Catalog, req: &TwinRequest) -> anyhow::Result<()> {
    if !(0.0..0.9).contains(&req.holdout_fraction) {
        bail!("--holdout {} must be in [0, 0.9)", req.holdout_fraction);
    }
    if req.members == 0 || req.bases == 0 || req.window_steps < 40 {
        bail!("a twin needs at least one member, one base and windows of at least 40 steps (2 hours)");
    }
    for name in &req.exclude {
        catalog.patient(name).with_context(|| format!("--exclude {name}"))?;
    }
    Ok(())
}

/// The records' windows split into fitted ones and the last ones, held out.
struct DaySplit {
    n_train: usize,
    n_hold: usize,
    training_days: f64,
    holdout_days: f64,
    /// Weight 1 on each fitted window, 0 on the held-out ones.
    train_w: Vec<f64>,
    /// The reverse.
    hold_w: Vec<f64>,
}

impl DaySplit {
    fn new(replay: &Replay, holdout_fraction: f64) -> Self {
        let n_windows = replay.windows();
        let n_hold = ((n_windows as f64 * holdout_fraction).ceil() as usize).min(n_windows.saturating_sub(1));
        let n_train = n_windows - n_hold;
        let steps_per_day = 1440.0 / f64::from(sim_server::config::STEP_MINUTES);
        let days = |ws: std::ops::Range<usize>| ws.map(|w| replay.window_len(w)).sum::<usize>() as f64 / steps_per_day;
        Self {
            n_train,
            n_hold,
            training_days: days(0..n_train),
            holdout_days: days(n_train..n_windows),
            train_w: (0..n_windows).map(|w| if w < n_train { 1.0 } else { 0.0 }).collect(),
            hold_w: (0..n_windows).map(|w| if w < n_train { 0.0 } else { 1.0 }).collect(),
        }
    }

    /// The training and held-out RMSE (mg/dL) of the candidate `z` of `o`'s base, from one
    /// replay of every window (NaN for a side without windows).
    fn rmse_pair(&self, o: &Objective<'_>, z: &[f64]) -> (f64, f64) {
        let all_windows = vec![true; self.train_w.len()];
        let errors = o.params(z).and_then(|p| o.replay.errors(&p, &all_windows));
        let rmse = |weights: &[f64]| match &errors {
            _ if weights.iter().all(|&w| w == 0.0) => f64::NAN,
            Some(e) => weighted_mse(e, weights, Loss::MgDl).sqrt(),
            None => INFEASIBLE.sqrt(),
        };
        (rmse(&self.train_w), rmse(&self.hold_w))
    }
}

/// The `n` population patients nearest the person (see [`distance`]), nearest first,
/// leaving out `excluded`.
fn nearest_bases(catalog: &Catalog, person: &Person, excluded: &[String], n: usize) -> Vec<(f64, Arc<PatientParams>)> {
    let mut candidates: Vec<(f64, Arc<PatientParams>)> = catalog
        .patients()
        .iter()
        .filter(|p| !excluded.contains(&p.name))
        .map(|p| (distance(p, person), Arc::clone(p)))
        .collect();
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    candidates.truncate(n);
    candidates
}

/// One base fitted on the training days from the person's facts alone (log factors 0).
fn fit_base(
    o: &Objective<'_>,
    split: &DaySplit,
    distance: f64,
    max_iters: u64,
    started: Instant,
) -> anyhow::Result<BaseFit> {
    let zero = vec![0.0; FITTED.len()];
    let (z, iters) = fit(o, &zero, 0.3, max_iters)?;
    let (unfitted, fitted) = (split.rmse_pair(o, &zero), split.rmse_pair(o, &z));
    let b = BaseFit {
        base: o.base.name.clone(),
        distance,
        unfitted_train_rmse_mg_dl: unfitted.0,
        unfitted_holdout_rmse_mg_dl: unfitted.1,
        train_rmse_mg_dl: fitted.0,
        holdout_rmse_mg_dl: fitted.1,
        log_factors: z,
        evaluations: iters,
    };
    tracing::info!(
        "twin: base {} (distance {:.2}): RMSE {:.1} → {:.1} mg/dL on the training days, {:.1} → {:.1} held out ({} iterations, {:.0} s)",
        b.base,
        b.distance,
        b.unfitted_train_rmse_mg_dl,
        b.train_rmse_mg_dl,
        b.unfitted_holdout_rmse_mg_dl,
        b.holdout_rmse_mg_dl,
        iters,
        started.elapsed().as_secs_f64()
    );
    Ok(b)
}

/// The twin's members: the best base's all-days fit (`o`'s base, `bases[best]`), its
/// refits on the training days resampled with replacement, and the other bases whose fit
/// is nearly as good.
fn ensemble(
    o: &Objective<'_>,
    split: &DaySplit,
    bases: &[BaseFit],
    best: usize,
    req: &TwinRequest,
    started: Instant,
) -> anyhow::Result<Vec<Member>> {
    let member = |z: &[f64], days: String| {
        let (train_rmse_mg_dl, holdout_rmse_mg_dl) = split.rmse_pair(o, z);
        Member {
            base: o.base.name.clone(),
            factors: FITTED.iter().zip(z).map(|(&p, &v)| (p, v.exp())).collect(),
            days,
            train_rmse_mg_dl,
            holdout_rmse_mg_dl,
        }
    };
    let z0 = &bases[best].log_factors;
    let mut members = vec![member(z0, "all training days".into())];
    for k in 1..req.members {
        let mut rng = ChaCha8Rng::seed_from_u64(req.seed ^ (0x7715_0000 + k as u64));
        let mut weights = vec![0.0; split.train_w.len()];
        for _ in 0..split.n_train {
            weights[rng.random_range(0..split.n_train)] += 1.0;
        }
        let ob = Objective { weights: &weights, ..*o };
        let (z, _) = fit(&ob, z0, 0.1, req.max_iters / 2)?;
        let m = member(&z, format!("bootstrap {k}"));
        tracing::info!(
            "twin: member {k} (training days resampled): RMSE {:.1} mg/dL training, {:.1} held out ({:.0} s)",
            m.train_rmse_mg_dl,
            m.holdout_rmse_mg_dl,
            started.elapsed().as_secs_f64()
        );
        members.push(m);
    }
    // the other bases whose fit is nearly as good are plausible twins too: the structure
    // the records cannot tell apart is part of the ensemble's spread
    for (i, b) in bases.iter().enumerate() {
        if i != best && b.train_rmse_mg_dl <= PLAUSIBLE_RMSE_RATIO * bases[best].train_rmse_mg_dl {
            members.push(Member {
                base: b.base.clone(),
                factors: FITTED.iter().zip(&b.log_factors).map(|(&p, &v)| (p, v.exp())).collect(),
                days: "all training days (another base)".into(),
                train_rmse_mg_dl: b.train_rmse_mg_dl,
                holdout_rmse_mg_dl: b.holdout_rmse_mg_dl,
            });
        }
    }
    Ok(members)
}

/// The twin file's account of its fit (what was fitted, on which days, how).
fn fit_description(req: &TwinRequest, split: &DaySplit, bases: &[BaseFit], excluded: &[String]) -> serde_json::Value {
    serde_json::json!({
        "data": req.data.display().to_string(),
        "patient": req.patient,
        "fitted": FITTED.iter().map(|p| p.name()).collect::<Vec<_>>(),
        "factor_limit": FACTOR_LIMIT,
        "window_steps": req.window_steps,
        "windows_fitted": split.n_train,
        "windows_held_out": split.n_hold,
        "training_days": split.training_days,
        "holdout_days": split.holdout_days,
        "bases_tried": bases,
        "excluded": excluded,
        "optimiser": format!("Nelder–Mead (argmin), log factors from 0 with steps 0.3, {} iterations; bootstrap members from member 0 with steps 0.1, {} iterations", req.max_iters, req.max_iters / 2),
        "seed": req.seed,
        "loss": format!("{:?}: mean squared error of the replayed subcutaneous glucose (clipped to the sensor's 39–400 mg/dL) against the recorded CGM after each step ({}); glucose re-anchored to the recorded CGM at each window's start", req.loss, match req.loss { Loss::MgDl => "in mg/dL", Loss::Risk => "on Kovatchev's symmetrised scale" }),
    })
}

/// The twin's report: the person, the bases tried, the members and their held-out errors.
pub fn report(s: &TwinSummary) -> String {
    let p = &s.twin.person;
    let mut out = format!(
        "# Twin of {}\n\nIdentified by `trainer twin` from {:.1} days of records ({:.1} fitted, {:.1} held out) in {:.0} s.\n\nThe person: body weight {} kg, scheduled basal {:.4} U/min, carb ratio {} g/U, correction factor {} mg/dL/U, {:.1} U/day of insulin in the records.\n\n## Bases tried (nearest population patients)\n\n| base | distance | RMSE before fit, training / held out (mg/dL) | after fit, training / held out |\n|---|---|---|---|\n",
        p.name,
        s.training_days + s.holdout_days,
        s.training_days,
        s.holdout_days,
        s.seconds,
        p.body_weight_kg,
        p.basal_u_per_min,
        p.carb_ratio_g_per_u,
        p.correction_factor_mg_dl_per_u,
        p.total_daily_insulin_u
    );
    for b in &s.bases {
        out.push_str(&format!(
            "| {} | {:.2} | {:.1} / {:.1} | {:.1} / {:.1} |\n",
            b.base,
            b.distance,
            b.unfitted_train_rmse_mg_dl,
            b.unfitted_holdout_rmse_mg_dl,
            b.train_rmse_mg_dl,
            b.holdout_rmse_mg_dl
        ));
    }
    out.push_str("\n## Members (the ensemble of plausible twins)\n\n| member | days | ");
    out.push_str(&FITTED.iter().map(|f| format!("{} ×", f.name())).collect::<Vec<_>>().join(" | "));
    out.push_str(" | RMSE training | RMSE held out |\n|---|---|");
    out.push_str(&"---|".repeat(FITTED.len() + 2));
    out.push('\n');
    for (k, m) in s.twin.members.iter().enumerate() {
        let f: Vec<String> =
            FITTED.iter().map(|p| format!("{:.3}", m.factors.get(p).copied().unwrap_or(1.0))).collect();
        out.push_str(&format!(
            "| {k} | {} | {} | {:.1} | {:.1} |\n",
            m.days,
            f.join(" | "),
            m.train_rmse_mg_dl,
            m.holdout_rmse_mg_dl
        ));
    }
    out.push_str(&format!(
        "\nBase {} with the person's facts; factors on its {}. Load it as a patient with `--patient twin:DIR` (member 0) or `twin:DIR@K`.\n",
        s.twin.members[0].base,
        FITTED.iter().map(|f: &Fitted| f.name()).collect::<Vec<_>>().join(", ")
    ));
    out
}

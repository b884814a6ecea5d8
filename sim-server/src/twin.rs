//! Virtual twins (issue 42): a person's UVA/Padova patient, identified from their records by
//! `trainer twin`, stored as a folder (`twin.json`) that every command taking a patient
//! loads as one: `--patient twin:DIR` (the twin fitted on all days) or `twin:DIR@K`
//! (member K of the ensemble of plausible twins; 0 is the all-days fit).
//!
//! A twin is a *base* patient of the population table with the person's own body weight,
//! scheduled basal, carb ratio and correction factor, and eleven model parameters scaled
//! by fitted factors ([`Fitted`]): endogenous glucose production, hepatic and peripheral
//! insulin sensitivity, gastric emptying, carbohydrate absorption and bioavailability,
//! subcutaneous insulin absorption, the speed of insulin action, insulin-independent
//! glucose uptake and glucose's own suppression of production. Everything the records do not inform stays the
//! base's. The basal plasma insulin `Ib` and the initial state are recomputed as the steady
//! state under the person's basal ([`steady_state`]), so a twin rests where its own
//! physiology and basal put it, as every table patient does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::patient_params::{ModelParams, PatientParams, N_STATES};

/// What a patient name starts with to name a twin folder.
pub const PREFIX: &str = "twin:";
/// The twin's file in its folder.
pub const FILE: &str = "twin.json";
/// `format` of [`TwinFile`].
pub const FORMAT: &str = "paint-rs twin";
/// `format_version` of [`TwinFile`].
pub const FORMAT_VERSION: u32 = 1;

/// A model parameter a twin fits, as a factor on its base patient's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fitted {
    /// Endogenous glucose production at zero glucose and insulin (`kp1`, mg/kg/min).
    Kp1,
    /// Hepatic insulin sensitivity (`kp3`): insulin's suppression of EGP.
    Kp3,
    /// Peripheral insulin sensitivity (`Vmx`): insulin's effect on glucose utilisation.
    Vmx,
    /// Intestinal absorption rate (`kabs`, 1/min): how fast a meal reaches the blood.
    Kabs,
    /// Gastric emptying rate (`kmax`, 1/min).
    Kmax,
    /// Slowest gastric emptying rate (`kmin`, 1/min).
    Kmin,
    /// Carbohydrate bioavailability (`f`): the fraction of a meal that reaches the blood.
    F,
    /// Speed of insulin action (`p2u`, 1/min).
    P2u,
    /// Subcutaneous insulin absorption (`kd`, 1/min).
    Kd,
    /// Insulin-independent glucose utilisation (`Vm0`, mg/kg/min).
    Vm0,
    /// Glucose's own suppression of EGP (`kp2`, 1/min).
    Kp2,
}

/// The parameters `trainer twin` fits, in order.
pub const FITTED: [Fitted; 11] = [
    Fitted::Kp1,
    Fitted::Kp3,
    Fitted::Vmx,
    Fitted::Kabs,
    Fitted::Kmax,
    Fitted::Kmin,
    Fitted::F,
    Fitted::P2u,
    Fitted::Kd,
    Fitted::Vm0,
    Fitted::Kp2,
];

impl Fitted {
    /// The parameter's name in simglucose's table.
    pub fn name(self) -> &'static str {
        match self {
            Self::Kp1 => "kp1",
            Self::Kp3 => "kp3",
            Self::Vmx => "Vmx",
            Self::Kabs => "kabs",
            Self::Kmax => "kmax",
            Self::Kmin => "kmin",
            Self::F => "f",
            Self::P2u => "p2u",
            Self::Kd => "kd",
            Self::Vm0 => "Vm0",
            Self::Kp2 => "kp2",
        }
    }

    fn value_mut(self, m: &mut ModelParams) -> &mut f64 {
        match self {
            Self::Kp1 => &mut m.kp1,
            Self::Kp3 => &mut m.kp3,
            Self::Vmx => &mut m.vmx,
            Self::Kabs => &mut m.kabs,
            Self::Kmax => &mut m.kmax,
            Self::Kmin => &mut m.kmin,
            Self::F => &mut m.f,
            Self::P2u => &mut m.p2u,
            Self::Kd => &mut m.kd,
            Self::Vm0 => &mut m.vm0,
            Self::Kp2 => &mut m.kp2,
        }
    }
}

/// What the records say about the person (not fitted: read or computed from them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Person {
    /// The records' patient name (a checkpoint trained on the records names it).
    pub name: String,
    /// Body weight, kg.
    pub body_weight_kg: f64,
    /// Scheduled basal, U/min (the profile's daily mean).
    pub basal_u_per_min: f64,
    /// Carb ratio, g/U.
    pub carb_ratio_g_per_u: f64,
    /// Correction factor, mg/dL per U.
    pub correction_factor_mg_dl_per_u: f64,
    /// Mean total daily insulin in the records, U/day.
    pub total_daily_insulin_u: f64,
}

impl Person {
    /// Refuses facts outside what a person can have, naming the fact.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("body weight (kg)", self.body_weight_kg, 10.0, 300.0),
            ("scheduled basal (U/min)", self.basal_u_per_min, 1e-4, 0.5),
            ("carb ratio (g/U)", self.carb_ratio_g_per_u, 1.0, 150.0),
            ("correction factor (mg/dL per U)", self.correction_factor_mg_dl_per_u, 5.0, 1000.0),
            ("total daily insulin (U/day)", self.total_daily_insulin_u, 1.0, 500.0),
        ];
        for (what, v, lo, hi) in checks {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(SimError::InvalidInput(format!(
                    "{}: the {what} is {v}, outside the physical range {lo}–{hi}",
                    self.name
                )));
            }
        }
        Ok(())
    }
}

/// One plausible twin of the ensemble.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// The population patient it is built on.
    pub base: String,
    /// Factor on the base's value of each fitted parameter.
    pub factors: BTreeMap<Fitted, f64>,
    /// How its days were drawn: "all training days" or "bootstrap K" (days resampled).
    pub days: String,
    /// RMS of replayed CGM − recorded CGM on the training days, mg/dL.
    pub train_rmse_mg_dl: f64,
    /// The same on the held-out days, mg/dL.
    pub holdout_rmse_mg_dl: f64,
}

/// `twin.json`: the person, the ensemble and how it was fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinFile {
    /// [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The person.
    pub person: Person,
    /// The patient index the twin's random streams (meals, sensor, bolus errors) are drawn
    /// with: the records' own catalog patient when they are a simulated one's (so twin and
    /// truth see the same meals), else the base's.
    pub seed_index: usize,
    /// Member 0 is the fit on all training days; the others are the ensemble.
    pub members: Vec<Member>,
    /// How the twin was identified (data, windows, optimiser, timings): free-form.
    pub fit: serde_json::Value,
    /// The person's recorded days of meals, in the twin's folder (twins written before
    /// they were kept have none: they eat the run's scenario).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meals: Option<TwinMeals>,
}

/// The person's meals as the records hold them: every complete recorded day (a local
/// calendar day the records cover), written as `day,minute,carbs_g` for the
/// `recorded-days` scenario, so the twin eats as the person did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinMeals {
    /// The file in the twin's folder.
    pub file: String,
    /// Complete days.
    pub days: usize,
    /// Mean meals a day.
    pub meals_per_day: f64,
    /// Mean carbohydrate a day, g.
    pub carbs_per_day_g: f64,
    /// The clock the minutes are read on: an IANA time zone, or the simulator's (episodes
    /// begin at midnight) for simulated data.
    pub clock: String,
}

/// The file name of a twin's recorded meals.
pub const MEALS_FILE: &str = "meals.csv";

impl TwinFile {
    /// Reads `dir/twin.json`, checking its format.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| SimError::Io { path: path.clone(), source })?;
        let file: Self = serde_json::from_str(&text).map_err(|e| {
            SimError::InvalidInput(format!("{}: not a twin file ({e}); make one with `trainer twin`", path.display()))
        })?;
        if file.format != FORMAT || file.format_version != FORMAT_VERSION {
            return Err(SimError::InvalidInput(format!(
                "{}: format '{}' version {}, expected '{FORMAT}' version {FORMAT_VERSION}",
                path.display(),
                file.format,
                file.format_version
            )));
        }
        if file.members.is_empty() {
            return Err(SimError::InvalidInput(format!("{}: a twin without members", path.display())));
        }
        file.person.validate()?;
        Ok(file)
    }

    /// Writes `dir/twin.json` (atomically).
    pub fn save(&self, dir: &Path) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).map_err(|source| SimError::Io { path: dir.to_path_buf(), source })?;
        let path = dir.join(FILE);
        let text = serde_json::to_string_pretty(self).map_err(|e| SimError::InvalidInput(e.to_string()))? + "\n";
        crate::atomic::write_atomically(&path, text.as_bytes())?;
        Ok(path)
    }

    /// Member `k`'s patient parameters; `base` looks a population patient up by name.
    pub fn member_params(&self, base: &BaseLookup<'_>, k: usize) -> Result<PatientParams> {
        let m = self.members.get(k).ok_or_else(|| {
            SimError::InvalidInput(format!("the twin has members 0–{}, not {k}", self.members.len() - 1))
        })?;
        let base = base(&m.base)?;
        twin_params(&base, &self.person, &m.factors, self.seed_index)
    }
}

/// Splits `twin:DIR` or `twin:DIR@K` into the folder and the member; `None` for a name
/// that is no twin.
pub fn parse_name(name: &str) -> Option<(PathBuf, usize)> {
    let rest = name.trim().strip_prefix(PREFIX)?;
    match rest.rsplit_once('@') {
        Some((dir, k)) if !k.is_empty() && k.chars().all(|c| c.is_ascii_digit()) => {
            Some((PathBuf::from(dir), k.parse().ok()?))
        }
        _ => Some((PathBuf::from(rest), 0)),
    }
}

/// Looks a population patient up by name (the catalog's `patient`).
pub type BaseLookup<'a> = dyn Fn(&str) -> Result<Arc<PatientParams>> + 'a;

/// The patient a `twin:DIR[@K]` name stands for (`Catalog::patient` calls it).
pub fn load_member(name: &str, base: &BaseLookup<'_>) -> Result<Arc<PatientParams>> {
    let (dir, k) = parse_name(name).ok_or_else(|| SimError::UnknownPatient { name: name.to_owned() })?;
    Ok(Arc::new(TwinFile::load(&dir)?.member_params(base, k)?))
}

/// `base` with the person's body and therapy, the fitted factors applied, and `Ib` and the
/// initial state recomputed as the steady state under the person's basal.
pub fn twin_params(
    base: &PatientParams,
    person: &Person,
    factors: &BTreeMap<Fitted, f64>,
    seed_index: usize,
) -> Result<PatientParams> {
    person.validate()?;
    let mut model = base.model.clone();
    for (&p, &f) in factors {
        if !(f.is_finite() && f > 0.0) {
            return Err(SimError::InvalidInput(format!("twin factor of {} is {f}; factors are positive", p.name())));
        }
        *p.value_mut(&mut model) *= f;
    }
    model.body_weight_kg = person.body_weight_kg;
    model.u2ss = person.basal_u_per_min * 6000.0 / person.body_weight_kg;
    let initial_state = steady_state(&mut model)
        .map_err(|e| SimError::InvalidInput(format!("{} on base {}: {e}", person.name, base.name)))?;
    Ok(PatientParams {
        name: person.name.clone(),
        index: seed_index,
        model,
        initial_state,
        carb_ratio_g_per_u: person.carb_ratio_g_per_u,
        correction_factor_mg_dl_per_u: person.correction_factor_mg_dl_per_u,
        age_years: base.age_years,
        total_daily_insulin_u: person.total_daily_insulin_u,
    })
}

/// The steady state of `model` under its basal `u2ss` with no meal: sets `model.ib` to the
/// plasma insulin there (so the insulin action X is 0 at the basal, as in every table
/// patient) and returns the 13 states in the table's layout
/// `[0, 0, 0, Gp, Gt, Ip, 0, I, I, Il, Isc1, Isc2, Gp]`. An error where no positive glucose
/// steady state exists (the basal suppresses production below the insulin-independent use).
pub fn steady_state(model: &mut ModelParams) -> std::result::Result<[f64; N_STATES], String> {
    let m = &*model;
    let isc1 = m.u2ss / (m.ka1 + m.kd);
    let isc2 = m.kd * isc1 / m.ka2;
    let il_per_ip = m.m2 / (m.m1 + m.m30);
    let ip = (m.ka1 * isc1 + m.ka2 * isc2) / (m.m2 + m.m4 - m.m1 * il_per_ip);
    let il = il_per_ip * ip;
    let i = ip / m.vi;
    if !(i.is_finite() && i > 0.0) {
        return Err(format!("no insulin steady state (plasma insulin {i} pmol/L)"));
    }
    // Gt from the tissue balance k1·Gp − k2·Gt = Vm0·Gt/(Km0 + Gt), the positive root
    let gt_of = |gp: f64| {
        let b = m.k2 * m.km0 + m.vm0 - m.k1 * gp;
        (-b + (b * b + 4.0 * m.k2 * m.k1 * gp * m.km0).sqrt()) / (2.0 * m.k2)
    };
    let balance = |gp: f64| {
        let egp = (m.kp1 - m.kp2 * gp - m.kp3 * i).max(0.0);
        let et = if gp > m.ke2 { m.ke1 * (gp - m.ke2) } else { 0.0 };
        egp - m.fsnc - et - m.k1 * gp + m.k2 * gt_of(gp)
    };
    let (mut lo, mut hi) = (1e-6, 1e4);
    if balance(lo) <= 0.0 {
        return Err(format!(
            "no glucose steady state: at the basal {:.4} pmol/kg/min the liver's production ({:.3} mg/kg/min) is below the insulin-independent use",
            m.u2ss,
            (m.kp1 - m.kp3 * i).max(0.0)
        ));
    }
    if balance(hi) > 0.0 {
        return Err("no glucose steady state below 10,000 mg/kg".into());
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if balance(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let gp = 0.5 * (lo + hi);
    let gt = gt_of(gp);
    model.ib = i;
    Ok([0.0, 0.0, 0.0, gp, gt, ip, 0.0, i, i, il, isc1, isc2, gp])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;
    use crate::patient::{Integrator, PatientModel};

    fn person_of(p: &PatientParams) -> Person {
        Person {
            name: p.name.clone(),
            body_weight_kg: p.model.body_weight_kg,
            basal_u_per_min: p.basal_u_per_min(),
            carb_ratio_g_per_u: p.carb_ratio_g_per_u,
            correction_factor_mg_dl_per_u: p.correction_factor_mg_dl_per_u,
            total_daily_insulin_u: p.total_daily_insulin_u,
        }
    }

    #[test]
    fn a_twin_without_factors_is_its_base_at_rest() {
        // the steady-state equations give back every table patient's initial state and Ib
        for p in Catalog::embedded().patients() {
            let t = twin_params(p, &person_of(p), &BTreeMap::new(), p.index).expect("twin");
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-9);
            assert!(rel(t.model.ib, p.model.ib) < 1e-6, "{}: Ib {} vs {}", p.name, t.model.ib, p.model.ib);
            for i in 0..N_STATES {
                assert!(
                    rel(t.initial_state[i], p.initial_state[i]) < 1e-5,
                    "{} state {i}: {} vs {}",
                    p.name,
                    t.initial_state[i],
                    p.initial_state[i]
                );
            }
        }
    }

    #[test]
    fn a_fitted_twin_rests_at_its_own_steady_state() {
        let base = Catalog::embedded().patient("adult#003").expect("p");
        let mut person = person_of(&base);
        person.name = "me".into();
        person.basal_u_per_min *= 1.3;
        person.body_weight_kg = 70.0;
        let factors = BTreeMap::from([(Fitted::Kp1, 1.2), (Fitted::Vmx, 0.7), (Fitted::Kabs, 1.5)]);
        let t = Arc::new(twin_params(&base, &person, &factors, 40).expect("twin"));
        assert_eq!(t.name, "me");
        assert!((t.basal_u_per_min() - person.basal_u_per_min).abs() < 1e-15);
        let mut m = PatientModel::new(Arc::clone(&t), Integrator::Exact);
        let g0 = m.gsub_mg_dl();
        assert!(g0 > 40.0 && g0 < 400.0, "{g0}");
        for _ in 0..720 {
            m.step_minute(0.0, t.basal_u_per_min()).expect("step");
        }
        assert!((m.gsub_mg_dl() - g0).abs() < 1e-6, "{} vs {g0}", m.gsub_mg_dl());
    }

    #[test]
    fn names_folders_and_members() {
        assert_eq!(parse_name("twin:/a/b"), Some((PathBuf::from("/a/b"), 0)));
        assert_eq!(parse_name("twin:runs/t@3"), Some((PathBuf::from("runs/t"), 3)));
        assert_eq!(parse_name("twin:dir@x"), Some((PathBuf::from("dir@x"), 0)));
        assert_eq!(parse_name("adult#003"), None);
        let e = Catalog::embedded().patient("twin:/nonexistent/twin").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/twin/twin.json"), "{e}");
    }

    #[test]
    fn implausible_facts_and_basals_are_refused() {
        let base = Catalog::embedded().patient("child#004").expect("p");
        let mut person = person_of(&base);
        person.body_weight_kg = -3.0;
        let e = twin_params(&base, &person, &BTreeMap::new(), 0).unwrap_err().to_string();
        assert!(e.contains("body weight"), "{e}");
        let mut person = person_of(&base);
        person.basal_u_per_min = 0.4; // far above what the child's liver can balance
        let e = twin_params(&base, &person, &BTreeMap::new(), 0).unwrap_err().to_string();
        assert!(e.contains("no glucose steady state"), "{e}");
    }

    #[test]
    fn a_twin_folder_round_trips_and_loads_as_a_patient() {
        let dir = std::env::temp_dir().join(format!("paint-twin-test-{}", std::process::id()));
        let base = Catalog::embedded().patient("adult#001").expect("p");
        let member = |f: f64| Member {
            base: base.name.clone(),
            factors: BTreeMap::from([(Fitted::Vmx, f)]),
            days: "all training days".into(),
            train_rmse_mg_dl: 9.0,
            holdout_rmse_mg_dl: 10.0,
        };
        let file = TwinFile {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            person: person_of(&base),
            seed_index: base.index,
            members: vec![member(1.0), member(0.8)],
            fit: serde_json::json!({"test": true}),
            meals: None,
        };
        file.save(&dir).expect("save");
        assert_eq!(TwinFile::load(&dir).expect("load"), file);
        assert!(
            !std::fs::read_to_string(dir.join(FILE)).expect("read").contains("meals"),
            "a twin without meals reads as before"
        );
        let with_meals = TwinFile {
            meals: Some(TwinMeals {
                file: MEALS_FILE.into(),
                days: 2,
                meals_per_day: 3.0,
                carbs_per_day_g: 180.0,
                clock: "Europe/London".into(),
            }),
            ..file.clone()
        };
        with_meals.save(&dir).expect("save");
        assert_eq!(TwinFile::load(&dir).expect("load"), with_meals);
        let c = Catalog::embedded();
        let p0 = c.patient(&format!("twin:{}", dir.display())).expect("member 0");
        let p1 = c.patient(&format!("twin:{}@1", dir.display())).expect("member 1");
        assert_eq!(p0.name, base.name);
        assert!((p1.model.vmx - 0.8 * base.model.vmx).abs() < 1e-12);
        let e = c.patient(&format!("twin:{}@2", dir.display())).unwrap_err().to_string();
        assert!(e.contains("members 0–1"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

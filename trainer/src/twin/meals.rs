//! The person's meals as the records hold them: each complete day of the records (a local
//! calendar day with readings over at least [`MIN_DAY_COVERAGE`] of it) with its carbohydrate
//! entries at their minute of the local day. A twin eats them (the `recorded-days`
//! scenario draws one recorded day per simulated day), so that a policy is judged on the
//! person's own meal times and sizes, skipped meals and big days, not on the population
//! scenario's.

use std::collections::BTreeMap;

use anyhow::Context;
use sim_server::config::{ScenarioConfig, ScenarioKind};
use sim_server::scenario::{Meal, RecordedDays};
use sim_server::twin::{TwinFile, TwinMeals, MEALS_FILE};

use crate::data::own_records::PROFILE_TIMEZONE_KEY;
use crate::data::{load_sidecar, PatientData};

/// A day counts as recorded when its steps cover at least this fraction of it (a day the
/// records enter or leave part-way, or cut by a gap, could miss meals).
pub const MIN_DAY_COVERAGE: f64 = 0.9;

/// A day of the records: (episode, day in it) on the simulator's clock, (0, yyyymmdd) on a
/// time zone's.
type DayKey = (i64, i64);

/// The scenario that feeds the twin in `dir` the person's recorded days; `None` for a
/// twin without them.
pub fn scenario_of(twin: &TwinFile, dir: &std::path::Path) -> Option<ScenarioConfig> {
    twin.meals.as_ref().map(|m| ScenarioConfig {
        kind: ScenarioKind::RecordedDays,
        file: Some(dir.join(&m.file)),
        repeat_daily: false,
    })
}

/// The complete recorded days of `data` and what they say; `None` where the records
/// cover no whole day. Records (with UTC times) are read on their profile's time zone
/// (UTC where the dataset names none); simulated data on the simulator's clock (each
/// episode begins at midnight).
pub fn recorded_days(data: &PatientData) -> anyhow::Result<Option<(RecordedDays, TwinMeals)>> {
    let t = &data.transitions;
    let step_min = i64::from(sim_server::config::STEP_MINUTES);
    let steps_per_day = 1440 / step_min;
    // (day key, minute of the day) of each row
    let (clock, at): (String, Vec<(DayKey, i64)>) = if t.state_time_utc_ms.is_empty() {
        let at = t
            .episode
            .iter()
            .zip(&t.step)
            .map(|(&e, &s)| ((i64::from(e), i64::from(s) / steps_per_day), (i64::from(s) % steps_per_day) * step_min))
            .collect();
        ("the simulator's (episodes begin at midnight)".to_owned(), at)
    } else {
        let sidecar = load_sidecar(&data.dir)?;
        let zone = sidecar
            .provenance
            .as_ref()
            .and_then(|p| p.get(PROFILE_TIMEZONE_KEY))
            .and_then(serde_json::Value::as_str)
            .unwrap_or("UTC")
            .to_owned();
        let tz = jiff::tz::TimeZone::get(&zone).with_context(|| format!("the records' time zone '{zone}'"))?;
        let at = t
            .state_time_utc_ms
            .iter()
            .map(|&ms| {
                let local = jiff::Timestamp::from_millisecond(ms)
                    .with_context(|| format!("record time {ms} ms"))?
                    .to_zoned(tz.clone());
                let date = local.date();
                let day = i64::from(date.year()) * 10_000 + i64::from(date.month()) * 100 + i64::from(date.day());
                Ok(((0, day), i64::from(local.hour()) * 60 + i64::from(local.minute())))
            })
            .collect::<anyhow::Result<_>>()?;
        (zone, at)
    };
    let mut days: BTreeMap<DayKey, (usize, Vec<Meal>)> = BTreeMap::new();
    for (k, &(day, minute)) in at.iter().enumerate() {
        let entry = days.entry(day).or_default();
        entry.0 += 1;
        let grams = f64::from(t.carbs_g[k]);
        if grams > 0.0 {
            entry.1.push(Meal { minute: minute as u64, carbs_g: grams });
        }
    }
    let needed = (MIN_DAY_COVERAGE * steps_per_day as f64).ceil() as usize;
    let complete: Vec<Vec<Meal>> = days.into_values().filter(|(n, _)| *n >= needed).map(|(_, m)| m).collect();
    if complete.is_empty() {
        return Ok(None);
    }
    let recorded = RecordedDays::new(complete)?;
    let (meals_per_day, carbs_per_day_g) = recorded.per_day();
    let info = TwinMeals { file: MEALS_FILE.into(), days: recorded.len(), meals_per_day, carbs_per_day_g, clock };
    Ok(Some((recorded, info)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Transitions;
    use controller::checkpoint::ActionRange;
    use sim_server::controller::N_FEATURES;

    fn simulated(steps: u32, meals: &[(u32, f32)]) -> PatientData {
        let n = steps as usize;
        let mut carbs = vec![0.0; n];
        for &(s, g) in meals {
            carbs[s as usize] = g;
        }
        let transitions = Transitions {
            patient: "adult#003".into(),
            file: "x.csv".into(),
            episode: vec![0; n],
            step: (0..steps).collect(),
            state: vec![[0.0; N_FEATURES]; n],
            action: vec![0.01; n],
            reward: vec![0.0; n],
            next_state: vec![[0.0; N_FEATURES]; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            cgm_mg_dl: vec![120.0; n],
            carbs_g: carbs,
            bolus_u: vec![0.0; n],
            state_time_utc_ms: Vec::new(),
        };
        PatientData {
            action: ActionRange { min_u_per_min: 0.0, max_u_per_min: 0.1 },
            basal_u_per_min: 0.01,
            basal_schedule: None,
            data_seed: 0,
            sim: sim_server::SimConfig::default(),
            dir: std::path::PathBuf::from("."),
            transitions,
        }
    }

    #[test]
    fn whole_days_keep_their_meals_and_a_partial_day_is_left_out() {
        // two whole days (480 steps each) and a third cut short at 200 steps
        let data = simulated(480 * 2 + 200, &[(160, 50.0), (400, 90.0), (480 + 240, 70.0), (960 + 100, 30.0)]);
        let (days, info) = recorded_days(&data).expect("days").expect("some");
        assert_eq!(days.len(), 2);
        assert_eq!(info.days, 2);
        assert_eq!((info.meals_per_day, info.carbs_per_day_g), (1.5, 105.0));
        assert_eq!(days.to_csv(), "day,minute,carbs_g\n0,480,50\n0,1200,90\n1,720,70\n");
        assert!(recorded_days(&simulated(300, &[(10, 20.0)])).expect("ok").is_none(), "no whole day");
    }
}

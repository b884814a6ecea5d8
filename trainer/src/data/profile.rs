//! A Nightscout profile export (`/api/v1/profile.json`): the therapy settings in force over
//! time — profile records, each from its `startDate`, holding a store of named profiles
//! (basal schedule U/h, carb ratio g/U, correction factor mg/dL/U, DIA h, time zone), one
//! of them the default — plus the profile switches of AAPS ("Profile Switch" treatments,
//! with a percentage and a time shift). Schedules are in local time: a schedule entry at
//! 06:00 starts at 06:00 on the profile's clock on every day, across midnight and DST.

use anyhow::{bail, Context};
use jiff::tz::TimeZone;
use serde_json::Value;

use crate::data::nightscout::{parse_time_ms, ProfileSwitch};

/// A daily schedule: (seconds after local midnight, value), sorted, starting at 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule(pub Vec<(u32, f64)>);

impl Schedule {
    /// The value in force `sec` seconds after local midnight.
    pub fn at(&self, sec: u32) -> f64 {
        let i = self.0.partition_point(|&(s, _)| s <= sec);
        self.0[i.saturating_sub(1)].1
    }

    /// The schedule's mean over a day.
    pub fn daily_mean(&self) -> f64 {
        let mut sum = 0.0;
        for (i, &(s, v)) in self.0.iter().enumerate() {
            let end = self.0.get(i + 1).map_or(86_400, |n| n.0);
            sum += v * f64::from(end - s);
        }
        sum / 86_400.0
    }
}

/// One named profile of a store.
#[derive(Debug, Clone)]
pub struct Therapy {
    /// Its name in the store.
    pub name: String,
    /// Basal schedule, U/h.
    pub basal: Schedule,
    /// Carb ratio, g/U (absent in some exports).
    pub carb_ratio: Option<Schedule>,
    /// Correction factor (ISF), mg/dL per U.
    pub sensitivity: Option<Schedule>,
    /// Duration of insulin action, hours.
    pub dia_h: Option<f64>,
    /// Its time zone (IANA name; UTC when the profile names none).
    pub timezone: String,
    tz: TimeZone,
}

impl Therapy {
    /// The time zone.
    pub fn tz(&self) -> &TimeZone {
        &self.tz
    }

    /// The schedule's time of day (seconds after midnight) at UTC time `ms` under a time
    /// shift of `shift_h` hours: AAPS's shift moves the schedule later on the clock (a
    /// traveller 6 h west of the phone's clock shifts +6, and the 06:00 entry runs at 12:00).
    fn schedule_seconds(&self, ms: i64, shift_h: f64) -> anyhow::Result<u32> {
        let t = jiff::Timestamp::from_millisecond(ms).context("a time outside the years -9999..9999")?;
        let time = t.to_zoned(self.tz.clone()).time();
        let sec = i64::from(time.hour()) * 3600 + i64::from(time.minute()) * 60 + i64::from(time.second());
        Ok((sec - (shift_h * 3600.0).round() as i64).rem_euclid(86_400) as u32)
    }
}

/// One profile record: from `start_ms` on, `default` of `store` is in force.
#[derive(Debug, Clone)]
pub struct ProfileRecord {
    /// UTC epoch ms of its `startDate`.
    pub start_ms: i64,
    /// The default profile's name.
    pub default: String,
    /// The named profiles.
    pub store: Vec<Therapy>,
    /// Loop's maximum basal (`loopSettings.maximumBasalRatePerHour`), U/h.
    pub max_basal_u_per_h: Option<f64>,
}

/// The therapy settings over time.
#[derive(Debug, Clone)]
pub struct Profiles {
    /// Records in time order.
    pub records: Vec<ProfileRecord>,
    /// Profile switches in time order.
    pub switches: Vec<(ProfileSwitch, Therapy)>,
}

fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

/// A schedule entry's start: `timeAsSeconds`, else `time` ("HH:MM").
fn entry_seconds(e: &Value) -> Option<u32> {
    if let Some(s) = e.get("timeAsSeconds").and_then(number) {
        return (0.0..86_400.0).contains(&s).then_some(s as u32);
    }
    let t = e.get("time")?.as_str()?;
    let (h, m) = t.split_once(':')?;
    let (h, m): (u32, u32) = (h.trim().parse().ok()?, m.trim().get(..2)?.parse().ok()?);
    (h < 24 && m < 60).then_some(h * 3600 + m * 60)
}

fn schedule(v: Option<&Value>, what: &str, positive: bool) -> Result<Option<Schedule>, String> {
    let Some(v) = v else { return Ok(None) };
    let entries: Vec<Value> = match v {
        Value::Array(a) => a.clone(),
        single => vec![serde_json::json!({ "timeAsSeconds": 0, "value": single })],
    };
    let mut out = Vec::with_capacity(entries.len());
    for (i, e) in entries.iter().enumerate() {
        let sec = entry_seconds(e)
            .ok_or_else(|| format!("{what}[{i}] has no time of day ('time' HH:MM or 'timeAsSeconds')"))?;
        let value = e.get("value").and_then(number).ok_or_else(|| format!("{what}[{i}] has no numeric 'value'"))?;
        if !value.is_finite() || value < 0.0 || (positive && value == 0.0) {
            return Err(format!("{what}[{i}] is {value}; it must be {}", if positive { "> 0" } else { "≥ 0" }));
        }
        out.push((sec, value));
    }
    out.sort_by_key(|&(s, _)| s);
    out.dedup_by_key(|&mut (s, _)| s);
    match out.first() {
        None => Err(format!("{what} is empty")),
        Some(&(first, _)) if first != 0 => {
            Err(format!("{what} starts at {:02}:{:02}, not at midnight", first / 3600, first / 60 % 60))
        }
        Some(_) => Ok(Some(Schedule(out))),
    }
}

/// Reads one named profile of a store.
pub fn therapy(name: &str, v: &Value) -> Result<Therapy, String> {
    let timezone = v.get("timezone").and_then(Value::as_str).filter(|s| !s.is_empty()).unwrap_or("UTC").to_owned();
    let tz = TimeZone::get(&timezone).map_err(|e| {
        format!("time zone '{timezone}' is not in the time-zone database ({e}); use an IANA name such as Europe/London")
    })?;
    let basal = schedule(v.get("basal"), "basal", false)?.ok_or("no 'basal' schedule")?;
    if let Some(u) = v.get("units").and_then(Value::as_str) {
        if u.to_ascii_lowercase().starts_with("mmol") {
            return Err(format!("units '{u}': sensitivities in mmol/L are not read yet; export the profile in mg/dL"));
        }
    }
    Ok(Therapy {
        name: name.to_owned(),
        basal,
        carb_ratio: schedule(v.get("carbratio"), "carbratio", true)?,
        sensitivity: schedule(v.get("sens"), "sens", true)?,
        dia_h: v.get("dia").and_then(number),
        timezone,
        tz,
    })
}

impl Profiles {
    /// Parses a profile export (a JSON array of profile records, or one record); `switches`
    /// come from the treatments (their named profile must be in a store, or carried).
    pub fn parse(text: &str, source: &str, switches: &[ProfileSwitch]) -> anyhow::Result<Self> {
        let root: Value = serde_json::from_str(text).with_context(|| format!("{source}: not valid JSON"))?;
        let list = match root {
            Value::Array(a) => a,
            one @ Value::Object(_) => vec![one],
            _ => bail!("{source}: expected Nightscout's profile export (/api/v1/profile.json), a JSON array of profile records"),
        };
        let mut records = Vec::new();
        for (i, r) in list.iter().enumerate() {
            let bad = |why: String| anyhow::anyhow!("{source}: profile record {i}: {why}; fix or delete this record");
            let start_ms = match (r.get("startDate").and_then(Value::as_str), r.get("mills").and_then(number)) {
                (Some(s), _) => parse_time_ms(s, &TimeZone::UTC)
                    .ok_or_else(|| bad(format!("'startDate' \"{s}\" is not an ISO 8601 time")))?,
                (None, Some(ms)) => ms.round() as i64,
                (None, None) => return Err(bad("no 'startDate'".into())),
            };
            let store =
                r.get("store").and_then(Value::as_object).ok_or_else(|| bad("no 'store' of profiles".into()))?;
            let store = store
                .iter()
                .map(|(name, v)| therapy(name, v).map_err(|e| bad(format!("profile '{name}': {e}"))))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let default = match r.get("defaultProfile").and_then(Value::as_str) {
                Some(d) => d.to_owned(),
                None if store.len() == 1 => store[0].name.clone(),
                None => return Err(bad("no 'defaultProfile' among several profiles".into())),
            };
            if !store.iter().any(|t| t.name == default) {
                return Err(bad(format!("the default profile '{default}' is not in its store")));
            }
            let max_basal_u_per_h = r.pointer("/loopSettings/maximumBasalRatePerHour").and_then(number);
            records.push(ProfileRecord { start_ms, default, store, max_basal_u_per_h });
        }
        if records.is_empty() {
            bail!("{source}: no profile records");
        }
        records.sort_by_key(|r| r.start_ms);
        let mut resolved = Vec::new();
        for w in switches {
            // the profile as it was then: the record in force at the switch first, then the
            // others, newest first
            let i = records.partition_point(|r| r.start_ms <= w.time_ms).saturating_sub(1);
            let in_force = &records[i];
            let therapy = match &w.profile_json {
                Some(j) => {
                    let mut j = j.clone();
                    let default_zone =
                        in_force.store.iter().find(|t| t.name == in_force.default).map(|t| t.timezone.clone());
                    if let (Some(obj), Some(zone)) = (j.as_object_mut(), default_zone) {
                        obj.entry("timezone").or_insert(Value::String(zone));
                    }
                    therapy(&w.profile, &j)
                }
                None => std::iter::once(in_force)
                    .chain(records.iter().rev())
                    .flat_map(|r| r.store.iter())
                    .find(|t| t.name == w.profile)
                    .cloned()
                    .ok_or_else(|| format!("it names profile '{}', which no profile record holds", w.profile)),
            }
            .map_err(|e| {
                anyhow::anyhow!(
                    "{source}: the profile switch at {}: {e}",
                    crate::data::nightscout::format_iso_utc(w.time_ms)
                )
            })?;
            resolved.push((w.clone(), therapy));
        }
        resolved.sort_by_key(|(w, _)| w.time_ms);
        Ok(Self { records, switches: resolved })
    }

    /// The record in force at `ms` (the first one before any starts).
    fn record_at(&self, ms: i64) -> &ProfileRecord {
        let i = self.records.partition_point(|r| r.start_ms <= ms);
        &self.records[i.saturating_sub(1)]
    }

    /// The therapy in force at `ms` with its basal fraction and time shift: the latest
    /// profile switch at or before `ms` that still runs and is not older than the profile
    /// record in force (a newer profile upload replaces a switch), else that record's
    /// default.
    pub fn therapy_at(&self, ms: i64) -> (&Therapy, f64, f64) {
        let record = self.record_at(ms);
        let running = |w: &ProfileSwitch| w.duration_min.is_none_or(|d| ms < w.time_ms + (d * 60_000.0).round() as i64);
        match self.switches.iter().rev().find(|(w, _)| w.time_ms <= ms && w.time_ms >= record.start_ms && running(w)) {
            Some((w, t)) => (t, w.percentage / 100.0, w.timeshift_h),
            None => {
                let t = record.store.iter().find(|t| t.name == record.default).expect("checked when parsed");
                (t, 1.0, 0.0)
            }
        }
    }

    /// The scheduled basal at `ms`, U/h.
    pub fn scheduled_basal_u_per_h(&self, ms: i64) -> anyhow::Result<f64> {
        let (t, scale, shift) = self.therapy_at(ms);
        Ok(t.basal.at(t.schedule_seconds(ms, shift)?) * scale)
    }

    /// The time zone of the profile in force at `ms` (for times without an offset).
    pub fn tz_at(&self, ms: i64) -> &TimeZone {
        self.therapy_at(ms).0.tz()
    }

    /// The time zone of the first record's default profile (for reading times without an
    /// offset before the switches are known).
    pub fn default_tz(&self) -> &TimeZone {
        let r = &self.records[0];
        r.store.iter().find(|t| t.name == r.default).expect("checked when parsed").tz()
    }

    /// The largest maximum basal any record gives (Loop's `loopSettings`), U/h.
    pub fn max_basal_u_per_h(&self) -> Option<f64> {
        self.records.iter().filter_map(|r| r.max_basal_u_per_h).reduce(f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STORE: &str = r#"{"dia":"5","timezone":"Europe/London","units":"mg/dl",
      "basal":[{"time":"00:00","value":"0.6","timeAsSeconds":"0"},{"time":"06:00","value":1.0},{"time":"22:30","value":0.8}],
      "carbratio":[{"time":"00:00","value":10}],"sens":[{"time":"00:00","value":40}]}"#;

    fn profiles(switches: &[ProfileSwitch]) -> Profiles {
        let text = format!(
            r#"[{{"defaultProfile":"Day","startDate":"2024-03-01T00:00:00.000Z","store":{{"Day":{STORE},
               "Sport":{{"timezone":"Europe/London","basal":[{{"time":"00:00","value":0.3}}]}}}},
               "loopSettings":{{"maximumBasalRatePerHour":3.5}}}}]"#
        );
        Profiles::parse(&text, "profile.json", switches).expect("profile")
    }

    fn at(iso: &str) -> i64 {
        parse_time_ms(iso, &TimeZone::UTC).expect("time")
    }

    #[test]
    fn the_schedule_is_read_in_local_time_across_midnight_and_dst() {
        let p = profiles(&[]);
        let basal = |iso: &str| p.scheduled_basal_u_per_h(at(iso)).expect("basal");
        // winter: London = UTC
        assert_eq!(basal("2024-03-10T05:59:00Z"), 0.6);
        assert_eq!(basal("2024-03-10T06:00:00Z"), 1.0);
        assert_eq!(basal("2024-03-10T22:29:00Z"), 1.0);
        assert_eq!(basal("2024-03-10T23:59:00Z"), 0.8, "the 22:30 entry runs to midnight");
        assert_eq!(basal("2024-03-11T00:00:00Z"), 0.6);
        // summer time from 31 March: 06:00 local is 05:00 UTC
        assert_eq!(basal("2024-04-10T05:00:00Z"), 1.0);
        assert_eq!(basal("2024-04-10T04:59:00Z"), 0.6);
        assert_eq!(p.max_basal_u_per_h(), Some(3.5));
        let mean = (6.0 * 0.6 + 16.5 * 1.0 + 1.5 * 0.8) / 24.0;
        assert!(
            (p.records[0].store.iter().find(|t| t.name == "Day").expect("day").basal.daily_mean() - mean).abs() < 1e-12
        );
    }

    #[test]
    fn a_profile_switch_scales_shifts_and_ends() {
        let w =
            |time: &str, profile: &str, percentage: f64, timeshift_h: f64, duration_min: Option<f64>| ProfileSwitch {
                time_ms: at(time),
                profile: profile.into(),
                percentage,
                timeshift_h,
                duration_min,
                profile_json: None,
            };
        let p = profiles(&[
            w("2024-03-10T12:00:00Z", "Sport", 100.0, 0.0, Some(60.0)),
            w("2024-03-11T00:00:00Z", "Day", 150.0, 1.0, None),
        ]);
        let basal = |iso: &str| p.scheduled_basal_u_per_h(at(iso)).expect("basal");
        assert_eq!(basal("2024-03-10T11:59:00Z"), 1.0);
        assert_eq!(basal("2024-03-10T12:30:00Z"), 0.3, "the temporary switch");
        assert_eq!(basal("2024-03-10T13:00:00Z"), 1.0, "over after 60 min");
        // 150 % of Day, shifted an hour later: the 06:00 entry starts at 07:00
        assert!((basal("2024-03-11T07:00:00Z") - 1.5).abs() < 1e-12);
        assert!((basal("2024-03-11T06:59:00Z") - 0.9).abs() < 1e-12);
        let e = format!(
            "{:#}",
            Profiles::parse(
                &format!(r#"[{{"startDate":"2024-03-01T00:00:00Z","store":{{"Day":{STORE}}}}}]"#),
                "p.json",
                &[w("2024-03-10T12:00:00Z", "Gym", 100.0, 0.0, None)]
            )
            .expect_err("unknown")
        );
        assert!(e.contains("'Gym'") && e.contains("2024-03-10T12:00:00Z"), "{e}");
    }

    #[test]
    fn bad_profiles_are_named() {
        let cases = [
            (
                r#"[{"startDate":"2024-03-01T00:00:00Z","store":{"A":{"basal":[{"time":"01:00","value":1}]}}}]"#,
                "not at midnight",
            ),
            (
                r#"[{"startDate":"2024-03-01T00:00:00Z","store":{"A":{"timezone":"Mars/Olympus","basal":[{"time":"00:00","value":1}]}}}]"#,
                "Mars/Olympus",
            ),
            (r#"[{"startDate":"2024-03-01T00:00:00Z","store":{"A":{"basal":[{"time":"00:00","value":-1}]}}}]"#, "≥ 0"),
            (r#"[{"startDate":"2024-03-01T00:00:00Z","store":{"A":{}}}]"#, "no 'basal'"),
            (r#"[{"store":{"A":{"basal":[{"time":"00:00","value":1}]}}}]"#, "no 'startDate'"),
            (
                r#"[{"startDate":"2024-03-01T00:00:00Z","defaultProfile":"B","store":{"A":{"basal":[{"time":"00:00","value":1}]}}}]"#,
                "'B' is not in its store",
            ),
        ];
        for (text, why) in cases {
            let e = format!("{:#}", Profiles::parse(text, "profile.json", &[]).expect_err(text));
            assert!(e.contains("profile.json") && e.contains(why), "{e}");
        }
    }
}

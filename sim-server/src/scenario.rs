//! Meal scenarios: which carbohydrate the patient announces in which minute. The random
//! scenarios draw each day's meals at midnight from the scenario stream; a scripted
//! scenario reads them from a CSV file (`minute,carbs_g`).

use std::path::Path;
use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::{ScenarioConfig, ScenarioKind};
use crate::csv_format::required_column;
use crate::error::{Result, SimError};

/// One slot of a random daily scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MealSlot {
    /// Probability that the meal happens on a given day.
    pub probability: f64,
    /// Mean time, minutes after midnight.
    pub mean_min: f64,
    /// SD of the time, minutes.
    pub sd_min: f64,
    /// Earliest time, minutes after midnight.
    pub lower_min: f64,
    /// Latest time, minutes after midnight.
    pub upper_min: f64,
    /// Mean amount, g.
    pub mean_g: f64,
    /// SD of the amount, g.
    pub sd_g: f64,
}

const fn slot(p: f64, mean_h: f64, sd_min: f64, lo_h: f64, hi_h: f64, mean_g: f64, sd_g: f64) -> MealSlot {
    MealSlot {
        probability: p,
        mean_min: mean_h * 60.0,
        sd_min,
        lower_min: lo_h * 60.0,
        upper_min: hi_h * 60.0,
        mean_g,
        sd_g,
    }
}

/// SPEC §1: the authors' daily scenario (breakfast, snack, lunch, snack, dinner, snack).
pub const PAINT_SLOTS: [MealSlot; 6] = [
    slot(0.95, 7.0, 30.0, 5.0, 9.0, 50.0, 10.0),
    slot(0.1, 9.5, 15.0, 9.0, 10.0, 15.0, 5.0),
    slot(0.95, 12.0, 30.0, 10.0, 14.0, 70.0, 10.0),
    slot(0.1, 15.0, 15.0, 14.0, 16.0, 15.0, 5.0),
    slot(0.95, 18.0, 30.0, 16.0, 20.0, 90.0, 10.0),
    slot(0.1, 21.5, 15.0, 20.0, 23.0, 30.0, 5.0),
];

/// PORTING.md §9: simglucose's `RandomScenario` table.
pub const SIMGLUCOSE_SLOTS: [MealSlot; 6] = [
    slot(0.95, 7.0, 60.0, 5.0, 9.0, 45.0, 10.0),
    slot(0.3, 9.5, 30.0, 9.0, 10.0, 10.0, 5.0),
    slot(0.95, 12.0, 60.0, 10.0, 14.0, 70.0, 10.0),
    slot(0.3, 15.0, 30.0, 14.0, 16.0, 10.0, 5.0),
    slot(0.95, 18.0, 60.0, 16.0, 20.0, 80.0, 10.0),
    slot(0.3, 21.5, 30.0, 20.0, 23.0, 10.0, 5.0),
];

/// A meal: announced grams at a minute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Meal {
    /// Minute (of the day for random scenarios, of the episode for scripts).
    pub minute: u64,
    /// Announced carbohydrate, g.
    pub carbs_g: f64,
}

/// Meals read from a file, shared by every patient that uses them.
#[derive(Debug, Clone, PartialEq)]
pub struct MealScript {
    meals: Vec<Meal>,
    repeat_daily: bool,
}

/// Reads a meal CSV: `columns` (each a whole or fractional number ≥ 0 below its bound)
/// row by row, naming the file and line of a bad value.
fn read_meal_rows(path: &Path, columns: &[(&str, f64)], kind: &str) -> Result<Vec<(usize, Vec<f64>)>> {
    let file = std::fs::File::open(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
    let mut rdr = csv::ReaderBuilder::new().from_reader(file);
    let headers = rdr.headers().map_err(|e| crate::params::csv_error(path, &e))?.clone();
    let cols =
        columns.iter().map(|(name, _)| required_column(path, &headers, name, kind)).collect::<Result<Vec<usize>>>()?;
    let mut rows = Vec::new();
    for record in rdr.records() {
        let record = record.map_err(|e| crate::params::csv_error(path, &e))?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let mut values = Vec::with_capacity(cols.len());
        // `high`: the column's physical bound (no meal is larger than 1,000 g)
        for (&c, &(_, high)) in cols.iter().zip(columns) {
            let text = record.get(c).unwrap_or("").trim();
            let bad = |message| SimError::Csv { path: path.to_path_buf(), line: line as u64, message };
            values.push(match text.parse::<f64>() {
                Ok(v) if v.is_finite() && (0.0..=high).contains(&v) => v,
                Ok(v) if v.is_finite() && v > high => {
                    return Err(bad(format!("'{text}' is above its physical range [0, {high}]; fix the meal file")))
                }
                _ => return Err(bad(format!("'{text}' must be a finite number >= 0"))),
            });
        }
        rows.push((line, values));
    }
    Ok(rows)
}

/// `value` as a whole number, refused (naming the file and line) when it has a fraction
/// or is not below `below`; `what` names it ("minute", "day") and `why` says what it
/// counts where it is bounded.
fn whole_number(path: &Path, line: usize, what: &str, value: f64, below: Option<(f64, &str)>) -> Result<u64> {
    if value.fract() != 0.0 || below.is_some_and(|(b, _)| value >= b) {
        return Err(SimError::Csv {
            path: path.to_path_buf(),
            line: line as u64,
            message: format!("{what} {value} must be a whole {what}{}", below.map_or("", |(_, why)| why)),
        });
    }
    Ok(value as u64)
}

impl MealScript {
    /// Reads `minute,carbs_g` rows (other columns ignored); minutes need not be sorted.
    pub fn load(path: &Path, repeat_daily: bool) -> Result<Self> {
        let rows =
            read_meal_rows(path, &[("minute", f64::MAX), ("carbs_g", 1000.0)], "a meal script needs minute,carbs_g")?;
        let mut meals = Vec::with_capacity(rows.len());
        for (line, v) in rows {
            let day_bound = repeat_daily.then_some((1440.0, " of the day (0-1439) with repeat_daily"));
            let minute = whole_number(path, line, "minute", v[0], day_bound)?;
            meals.push(Meal { minute, carbs_g: v[1] });
        }
        meals.sort_by_key(|m| m.minute);
        Ok(Self { meals, repeat_daily })
    }

    fn carbs_at(&self, minute: u64) -> f64 {
        let m = if self.repeat_daily { minute % 1440 } else { minute };
        let start = self.meals.partition_point(|x| x.minute < m);
        self.meals[start..].iter().take_while(|x| x.minute == m).map(|x| x.carbs_g).sum()
    }
}

/// Recorded days of meals (a person's, as `trainer twin` writes them to `meals.csv`): the
/// `recorded-days` scenario draws each simulated day's meals, with replacement, from them,
/// so the simulated days eat as the person did — their times, sizes, skipped meals and
/// day-to-day variety — without a model of any of it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedDays {
    /// Each day's meals (minute of the day, grams), in minute order; a day may have none.
    days: Vec<Vec<Meal>>,
}

impl RecordedDays {
    /// The days, each a list of meals at minutes of the day; refuses an empty list.
    pub fn new(days: Vec<Vec<Meal>>) -> Result<Self> {
        if days.is_empty() {
            return Err(SimError::InvalidInput(
                "recorded days: none; a recorded-days scenario needs at least one day".into(),
            ));
        }
        if let Some(m) =
            days.iter().flatten().find(|m| m.minute >= 1440 || !(m.carbs_g.is_finite() && m.carbs_g >= 0.0))
        {
            return Err(SimError::InvalidInput(format!(
                "recorded days: a meal of {} g at minute {} (meals are at minutes 0-1439 of a day, >= 0 g)",
                m.carbs_g, m.minute
            )));
        }
        let days = days
            .into_iter()
            .map(|mut d| {
                d.sort_by_key(|m| m.minute);
                d
            })
            .collect();
        Ok(Self { days })
    }

    /// Reads `day,minute,carbs_g` rows: `day` numbers the recorded days 0, 1, 2, … (each
    /// must appear; a day without meals has one row of 0 g), `minute` is the minute of the
    /// day (0–1439).
    pub fn load(path: &Path) -> Result<Self> {
        let rows = read_meal_rows(
            path,
            &[("day", 1e6), ("minute", f64::MAX), ("carbs_g", 1000.0)],
            "recorded days need day,minute,carbs_g",
        )?;
        let mut days: Vec<Vec<Meal>> = Vec::new();
        for (line, v) in rows {
            let day = whole_number(path, line, "day", v[0], None)? as usize;
            let minute = whole_number(path, line, "minute", v[1], Some((1440.0, " of the day (0-1439)")))?;
            if day >= days.len() {
                days.resize_with(day + 1, Vec::new);
            }
            days[day].push(Meal { minute, carbs_g: v[2] });
        }
        if let Some(missing) = days.iter().position(Vec::is_empty) {
            return Err(SimError::Csv {
                path: path.to_path_buf(),
                line: 1,
                message: format!("day {missing} has no row; write a day without meals as one row '{missing},0,0'"),
            });
        }
        for d in &mut days {
            d.retain(|m| m.carbs_g > 0.0);
        }
        Self::new(days)
    }

    /// Writes them as `day,minute,carbs_g` (a day without meals as one row of 0 g).
    pub fn to_csv(&self) -> String {
        let mut s = String::from("day,minute,carbs_g\n");
        for (k, d) in self.days.iter().enumerate() {
            if d.is_empty() {
                s.push_str(&format!("{k},0,0\n"));
            }
            for m in d {
                s.push_str(&format!("{k},{},{}\n", m.minute, m.carbs_g));
            }
        }
        s
    }

    /// Number of days.
    pub fn len(&self) -> usize {
        self.days.len()
    }

    /// Whether there are no days (never, once built).
    pub fn is_empty(&self) -> bool {
        self.days.is_empty()
    }

    /// Mean meals and grams a day.
    pub fn per_day(&self) -> (f64, f64) {
        let n = self.days.len() as f64;
        let meals = self.days.iter().map(Vec::len).sum::<usize>() as f64;
        let grams: f64 = self.days.iter().flatten().map(|m| m.carbs_g).sum();
        (meals / n, grams / n)
    }
}

/// The meal files a run reads once and shares between its patients.
#[derive(Debug, Clone, Default)]
pub struct MealFiles {
    /// For `scripted`.
    pub script: Option<Arc<MealScript>>,
    /// For `recorded-days`.
    pub days: Option<Arc<RecordedDays>>,
}

impl MealFiles {
    /// Reads the file `config` names for its kind (none for the random kinds).
    pub fn load(config: &ScenarioConfig) -> Result<Self> {
        Ok(match (config.kind, &config.file) {
            (ScenarioKind::Scripted, Some(file)) => {
                Self { script: Some(Arc::new(MealScript::load(file, config.repeat_daily)?)), days: None }
            }
            (ScenarioKind::RecordedDays, Some(file)) => {
                Self { script: None, days: Some(Arc::new(RecordedDays::load(file)?)) }
            }
            _ => Self::default(),
        })
    }
}

/// The meal source of one patient's episode.
#[derive(Debug, Clone)]
pub enum MealScenario {
    /// Random daily meals from a slot table.
    Random {
        /// The slot table.
        slots: &'static [MealSlot; 6],
        /// The scenario stream.
        rng: Box<ChaCha8Rng>,
        /// Day whose meals are in `today`.
        day: Option<u64>,
        /// That day's meals (minute of day, grams).
        today: Vec<Meal>,
    },
    /// Meals from a file.
    Scripted(Arc<MealScript>),
    /// Each day one of the recorded days, drawn with replacement from the scenario stream.
    Recorded {
        /// The recorded days.
        days: Arc<RecordedDays>,
        /// The scenario stream.
        rng: Box<ChaCha8Rng>,
        /// Simulated day whose meals are `days[today]`.
        day: Option<u64>,
        /// The recorded day drawn for it.
        today: usize,
    },
    /// No meals.
    None,
}

impl MealScenario {
    /// A scenario for one episode; `files` holds what the scripted and recorded-days
    /// kinds read.
    pub fn new(config: &ScenarioConfig, files: &MealFiles, rng: ChaCha8Rng) -> Self {
        match config.kind {
            ScenarioKind::PaintRandom => Self::random(&PAINT_SLOTS, rng),
            ScenarioKind::SimglucoseRandom => Self::random(&SIMGLUCOSE_SLOTS, rng),
            ScenarioKind::Scripted => files.script.as_ref().map_or(Self::None, |s| Self::Scripted(Arc::clone(s))),
            ScenarioKind::RecordedDays => files.days.as_ref().map_or(Self::None, |d| Self::Recorded {
                days: Arc::clone(d),
                rng: Box::new(rng),
                day: None,
                today: 0,
            }),
            ScenarioKind::None => Self::None,
        }
    }

    fn random(slots: &'static [MealSlot; 6], rng: ChaCha8Rng) -> Self {
        Self::Random { slots, rng: Box::new(rng), day: None, today: Vec::new() }
    }

    /// Carbohydrate announced in `minute` (minutes from the episode start, 00:00), g.
    /// Random scenarios must be asked in non-decreasing minute order.
    pub fn announced_carbs_g(&mut self, minute: u64) -> f64 {
        match self {
            Self::Random { slots, rng, day, today } => {
                let d = minute / 1440;
                if *day != Some(d) {
                    *today = draw_day(slots, rng);
                    *day = Some(d);
                }
                let m = minute % 1440;
                today.iter().filter(|x| x.minute == m).map(|x| x.carbs_g).sum()
            }
            Self::Scripted(script) => script.carbs_at(minute),
            Self::Recorded { days, rng, day, today } => {
                let d = minute / 1440;
                if *day != Some(d) {
                    *today = rng.random_range(0..days.days.len());
                    *day = Some(d);
                }
                let m = minute % 1440;
                days.days[*today].iter().filter(|x| x.minute == m).map(|x| x.carbs_g).sum()
            }
            Self::None => 0.0,
        }
    }
}

/// One day's meals: for each slot, happens with its probability; time from a truncated
/// normal (rejection sampling), rounded to the minute; amount N(μ, σ) rounded, ≥ 0.
fn draw_day(slots: &[MealSlot; 6], rng: &mut ChaCha8Rng) -> Vec<Meal> {
    let mut meals = Vec::with_capacity(6);
    for s in slots {
        if rng.random::<f64>() >= s.probability {
            continue;
        }
        let time = Normal::new(s.mean_min, s.sd_min).expect("sd > 0");
        let minute = loop {
            let t = time.sample(rng);
            if (s.lower_min..=s.upper_min).contains(&t) {
                break t.round();
            }
        };
        let grams = Normal::new(s.mean_g, s.sd_g).expect("sd > 0").sample(rng).round().max(0.0);
        if grams > 0.0 {
            meals.push(Meal { minute: (minute as u64).min(1439), carbs_g: grams });
        }
    }
    meals
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn paint_days_have_three_main_meals_in_their_windows() {
        let mut s = MealScenario::new(&ScenarioConfig::default(), &MealFiles::default(), ChaCha8Rng::seed_from_u64(3));
        let (mut total, mut count) = (0.0, 0);
        for minute in 0..1440 * 200 {
            let g = s.announced_carbs_g(minute);
            if g > 0.0 {
                total += g;
                count += 1;
                let h = (minute % 1440) as f64 / 60.0;
                assert!((5.0..=23.0).contains(&h), "meal at {h} h");
            }
        }
        // Expected per day: 0.95·(50+70+90) + 0.1·(15+15+30) = 205.5 g, ~3.2 meals.
        let per_day = total / 200.0;
        assert!((190.0..220.0).contains(&per_day), "{per_day} g/day");
        assert!((600..700).contains(&count), "{count} meals");
    }

    #[test]
    fn same_stream_same_meals() {
        let draw = |seed| {
            let mut s =
                MealScenario::new(&ScenarioConfig::default(), &MealFiles::default(), ChaCha8Rng::seed_from_u64(seed));
            (0..1440 * 3).map(|m| s.announced_carbs_g(m)).collect::<Vec<_>>()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
    }

    #[test]
    fn scripted_meals_repeat_daily() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("meals.csv");
        std::fs::write(&path, "minute,carbs_g\n480,50\n780,70\n480,10\n").expect("write");
        let script = Arc::new(MealScript::load(&path, true).expect("load"));
        let config = ScenarioConfig { kind: ScenarioKind::Scripted, file: Some(path.clone()), repeat_daily: true };
        let files = MealFiles { script: Some(script), days: None };
        let mut s = MealScenario::new(&config, &files, ChaCha8Rng::seed_from_u64(0));
        assert_eq!(s.announced_carbs_g(480), 60.0);
        assert_eq!(s.announced_carbs_g(1440 + 780), 70.0);
        assert_eq!(s.announced_carbs_g(481), 0.0);
        std::fs::write(&path, "minute,carbs_g\n480,-5\n").expect("write");
        let e = MealScript::load(&path, true).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::write(&path, "minute,carbs_g\n480,50\n780,5000\n").expect("write");
        let e = MealScript::load(&path, true).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("physical range"), "{e}");
    }

    fn recorded(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("meals.csv");
        std::fs::write(&path, text).expect("write");
        (dir, path)
    }

    #[test]
    fn recorded_days_draw_whole_recorded_days() {
        let (_dir, path) = recorded("day,minute,carbs_g\n0,480,40\n0,1200,100\n1,0,0\n2,750,60\n2,480,10\n");
        let days = RecordedDays::load(&path).expect("load");
        assert_eq!(days.len(), 3);
        assert_eq!(days.per_day(), (4.0 / 3.0, 70.0));
        // written and read back: the same days
        let (_d2, again) = recorded(&days.to_csv());
        assert_eq!(RecordedDays::load(&again).expect("reload"), days);
        let config = ScenarioConfig { kind: ScenarioKind::RecordedDays, file: Some(path.clone()), repeat_daily: false };
        let files = MealFiles::load(&config).expect("files");
        let draw = |seed| {
            let mut s = MealScenario::new(&config, &files, ChaCha8Rng::seed_from_u64(seed));
            (0..1440 * 60).map(|m| s.announced_carbs_g(m)).collect::<Vec<_>>()
        };
        let meals = draw(7);
        assert_eq!(meals, draw(7), "the same stream draws the same days");
        assert_ne!(meals, draw(8));
        // every simulated day is one of the three recorded days, and each is drawn
        let mut seen = [0; 3];
        for day in meals.chunks(1440) {
            let eaten: Vec<(usize, f64)> = day.iter().copied().enumerate().filter(|x| x.1 > 0.0).collect();
            let k = match eaten.as_slice() {
                [(480, 40.0), (1200, 100.0)] => 0,
                [] => 1,
                [(480, 10.0), (750, 60.0)] => 2,
                other => panic!("not a recorded day: {other:?}"),
            };
            seen[k] += 1;
        }
        assert!(seen.iter().all(|&n| n >= 10), "{seen:?}");
    }

    #[test]
    fn bad_recorded_days_are_refused_by_line() {
        let (_dir, path) = recorded("day,minute,carbs_g\n0,480,40\n2,480,40\n");
        let e = RecordedDays::load(&path).unwrap_err().to_string();
        assert!(e.contains("day 1 has no row") && e.contains("'1,0,0'"), "{e}");
        let (_dir, path) = recorded("day,minute,carbs_g\n0,1440,40\n");
        let e = RecordedDays::load(&path).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("of the day (0-1439)"), "{e}");
        let (_dir, path) = recorded("day,minute\n0,480\n");
        let e = RecordedDays::load(&path).unwrap_err().to_string();
        assert!(e.contains("missing column 'carbs_g'"), "{e}");
        let (_dir, path) = recorded("day,minute,carbs_g\n");
        assert!(RecordedDays::load(&path).unwrap_err().to_string().contains("at least one day"));
    }
}

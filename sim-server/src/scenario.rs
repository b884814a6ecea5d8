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

impl MealScript {
    /// Reads `minute,carbs_g` rows (other columns ignored); minutes need not be sorted.
    pub fn load(path: &Path, repeat_daily: bool) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
        let mut rdr = csv::ReaderBuilder::new().from_reader(file);
        let headers = rdr.headers().map_err(|e| crate::params::csv_error(path, &e))?.clone();
        let col = |name: &str| required_column(path, &headers, name, "a meal script needs minute,carbs_g");
        let (c_min, c_g) = (col("minute")?, col("carbs_g")?);
        let mut meals = Vec::new();
        for record in rdr.records() {
            let record = record.map_err(|e| crate::params::csv_error(path, &e))?;
            let line = record.position().map_or(0, |p| p.line());
            // `high`: the column's physical bound (no meal is larger than 1,000 g)
            let get = |c: usize, high: f64| -> Result<f64> {
                let text = record.get(c).unwrap_or("").trim();
                let bad = |message| SimError::Csv { path: path.to_path_buf(), line, message };
                match text.parse::<f64>() {
                    Ok(v) if v.is_finite() && (0.0..=high).contains(&v) => Ok(v),
                    Ok(v) if v.is_finite() && v > high => {
                        Err(bad(format!("'{text}' is above its physical range [0, {high}]; fix the meal script")))
                    }
                    _ => Err(bad(format!("'{text}' must be a finite number >= 0"))),
                }
            };
            let minute = get(c_min, f64::MAX)?;
            if minute.fract() != 0.0 || (repeat_daily && minute >= 1440.0) {
                return Err(SimError::Csv {
                    path: path.to_path_buf(),
                    line,
                    message: format!(
                        "minute {minute} must be a whole minute{}",
                        if repeat_daily { " of the day (0-1439) with repeat_daily" } else { "" }
                    ),
                });
            }
            meals.push(Meal { minute: minute as u64, carbs_g: get(c_g, 1000.0)? });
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
    /// No meals.
    None,
}

impl MealScenario {
    /// A scenario for one episode.
    pub fn new(config: &ScenarioConfig, script: Option<&Arc<MealScript>>, rng: ChaCha8Rng) -> Self {
        let random = |slots| Self::Random { slots, rng: Box::new(rng), day: None, today: Vec::new() };
        match config.kind {
            ScenarioKind::PaintRandom => random(&PAINT_SLOTS),
            ScenarioKind::SimglucoseRandom => random(&SIMGLUCOSE_SLOTS),
            ScenarioKind::Scripted => script.map_or(Self::None, |s| Self::Scripted(Arc::clone(s))),
            ScenarioKind::None => Self::None,
        }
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
        let mut s = MealScenario::new(&ScenarioConfig::default(), None, ChaCha8Rng::seed_from_u64(3));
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
            let mut s = MealScenario::new(&ScenarioConfig::default(), None, ChaCha8Rng::seed_from_u64(seed));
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
        let mut s = MealScenario::new(&config, Some(&script), ChaCha8Rng::seed_from_u64(0));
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
}

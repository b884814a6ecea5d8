//! Simulated labelling of a dataset (SPEC §4): choose D_pref as contiguous segments of
//! the data (whole days by default), compute the preference on each labelled sample, scale
//! to [−1, 1] over D_pref and apply any label faults. A patient's transitions come in; the
//! labelled rows and their labels go out.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::data::Transitions;
use crate::labels::file::{LabelRow, LabelsError};
use crate::labels::preferences::{apply_faults, raw_values, scale_to_unit, LabelFaults, Preference, Sample};

/// Steps in 30 minutes.
const STEPS_30_MIN: u32 = 10;

/// SPEC §4's labelled segment: one day of 3-minute steps.
pub const DEFAULT_SEGMENT_STEPS: usize = 480;

/// SPEC §4's number of labelled samples.
pub const DEFAULT_LABEL_COUNT: usize = 10_000;

/// How to label.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LabelConfig {
    /// The preference function.
    pub preference: Preference,
    /// Labelled samples (SPEC §4: 10,000 by default).
    pub label_count: usize,
    /// Length of each contiguous labelled segment, steps (480 = one day).
    pub segment_steps: usize,
    /// Label faults.
    pub faults: LabelFaults,
    /// Seed of the segment choice and the faults.
    pub seed: u64,
}

impl LabelConfig {
    /// SPEC §4's defaults for `preference`.
    pub fn new(preference: Preference) -> Self {
        Self {
            preference,
            label_count: DEFAULT_LABEL_COUNT,
            segment_steps: DEFAULT_SEGMENT_STEPS,
            faults: LabelFaults::default(),
            seed: 0,
        }
    }

    /// Checks the counts and the faults (the labeller's rules, in one place).
    pub fn validate(&self) -> Result<(), String> {
        if self.label_count == 0 || self.segment_steps == 0 {
            return Err("label count and segment length must be at least 1".into());
        }
        self.faults.validate()
    }
}

/// The labelled rows and their labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// Row indices into the transitions, ascending.
    pub rows: Vec<usize>,
    /// Label of each row.
    pub values: Vec<f32>,
}

impl Labels {
    /// The labels as rows of a labels file for `t`, each with its UTC time where `t` knows
    /// its rows' times (a dataset built from records), so they join a dataset built again
    /// from the same records as the sketch page's labels do.
    pub fn to_rows(&self, t: &Transitions) -> Vec<LabelRow> {
        self.rows
            .iter()
            .zip(&self.values)
            .map(|(&r, &reward)| LabelRow {
                patient: t.patient.clone(),
                episode: t.episode[r],
                step: t.step[r],
                time: t.state_time_utc_ms.get(r).map(|&ms| crate::data::nightscout::format_iso_utc(ms)),
                reward,
            })
            .collect()
    }
}

/// `label_count` rows made of contiguous segments of `segment_steps` (both ≥ 1, see
/// [`LabelConfig::validate`]) rows at seeded, non-overlapping positions (the last segment
/// shortened to fit), ascending.
fn select_segments(n_rows: usize, label_count: usize, segment_steps: usize, seed: u64) -> Result<Vec<usize>, String> {
    if label_count > n_rows {
        return Err(format!("{label_count} labels asked for a dataset of {n_rows} rows: ask for at most {n_rows}"));
    }
    let mut blocks: Vec<usize> = (0..n_rows.div_ceil(segment_steps)).collect();
    blocks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut rows = Vec::with_capacity(label_count);
    for b in blocks {
        let start = b * segment_steps;
        let end = (start + segment_steps).min(n_rows);
        rows.extend((start..end).take(label_count - rows.len()));
        if rows.len() == label_count {
            break;
        }
    }
    rows.sort_unstable();
    Ok(rows)
}

/// The preference inputs of row `r`.
pub fn sample(t: &Transitions, r: usize) -> Sample {
    let back = |k: u32| r - k.min(t.step[r]) as usize; // rows of one episode are contiguous
    Sample {
        glucose_mg_dl: f64::from(t.state[r][0]),
        glucose_30_min_ago_mg_dl: f64::from(t.state[back(STEPS_30_MIN)][0]),
        previous_glucose_mg_dl: f64::from(t.state[back(1)][0]),
        action_u_per_min: f64::from(t.action[r]),
        minute_of_day: (t.step[r] * 3) % 1440,
    }
}

/// Labels `t` as `config` says; a bad config or more labels than rows is an error.
pub fn label(t: &Transitions, config: &LabelConfig) -> Result<Labels, LabelsError> {
    config.validate().map_err(LabelsError::Request)?;
    if config.preference == Preference::MealPreemption && !t.state_time_utc_ms.is_empty() {
        // its clock is the episode's (episodes of simulated data start at midnight) and its
        // meal times the simulator's scenario: neither is a person's
        return Err(LabelsError::Request(
            "meal pre-emption labels the 2 hours before the simulator's mean meal times, which are not this person's; on records, draw the preference on the sketch page instead (trainer sketch)".into(),
        ));
    }
    let rows = select_segments(t.len(), config.label_count, config.segment_steps, config.seed)
        .map_err(LabelsError::Request)?;
    let samples: Vec<Sample> = rows.iter().map(|&r| sample(t, r)).collect();
    let mut values = scale_to_unit(&raw_values(config.preference, &samples));
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x6c61_6265_6c73); // "labels"
    apply_faults(&mut values, config.faults, &mut rng);
    Ok(Labels { rows, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_contiguous_disjoint_and_seeded() {
        let rows = select_segments(10_000, 1_000, 480, 3).expect("rows");
        assert_eq!(rows.len(), 1_000);
        assert!(rows.windows(2).all(|w| w[0] < w[1]));
        let runs = rows.windows(2).filter(|w| w[1] != w[0] + 1).count() + 1;
        assert!(runs <= 3, "{runs} runs for 1,000 rows in 480-row segments");
        assert_eq!(rows, select_segments(10_000, 1_000, 480, 3).expect("again"));
        assert_ne!(rows, select_segments(10_000, 1_000, 480, 4).expect("other seed"));
        assert!(select_segments(100, 101, 480, 0).unwrap_err().contains("at most 100"));
    }

    #[test]
    fn tir2_labels_follow_the_glucose() {
        let mut t = Transitions::default();
        for k in 0..100u32 {
            let mut s = [0.0f32; sim_server::controller::N_FEATURES];
            s[0] = if k % 2 == 0 { 120.0 } else { 250.0 };
            t.episode.push(0);
            t.step.push(k);
            t.state.push(s);
            t.action.push(0.02);
            t.reward.push(0.0);
            t.next_state.push(s);
            t.terminated.push(false);
            t.truncated.push(k == 99);
            t.cgm_mg_dl.push(s[0]);
        }
        let l = label(&t, &LabelConfig { label_count: 100, ..LabelConfig::new(Preference::Tir2) }).expect("labels");
        for (&r, &v) in l.rows.iter().zip(&l.values) {
            assert_eq!(v, if r % 2 == 0 { 1.0 } else { -1.0 });
        }
        let s = sample(&t, 25);
        assert_eq!((s.glucose_30_min_ago_mg_dl, s.previous_glucose_mg_dl, s.minute_of_day), (250.0, 120.0, 75));
        assert_eq!(sample(&t, 3).glucose_30_min_ago_mg_dl, 120.0, "padded with the episode's first reading");
        // on records (rows with times) meal pre-emption's clock and meal times are not the
        // person's: refused, with the way out; a glucose preference still labels them
        t.state_time_utc_ms = (0..100).map(|k| 1_700_000_000_000 + k * 180_000).collect();
        let meal = LabelConfig { label_count: 10, ..LabelConfig::new(Preference::MealPreemption) };
        let e = label(&t, &meal).expect_err("meal pre-emption on records").to_string();
        assert!(e.contains("sketch"), "{e}");
        assert!(label(&t, &LabelConfig { label_count: 10, ..LabelConfig::new(Preference::Tir2) }).is_ok());
    }
}

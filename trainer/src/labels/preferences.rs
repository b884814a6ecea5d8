//! Simulated patient feedback (SPEC §4, the paper's appendix table): a preference function
//! of the glucose g_t (CGM, mg/dL), the basal action a_t (U/min), Δg_t = g_t − g_{t−30 min}
//! and the time of day, applied to contiguous labelled segments and min–max scaled to
//! [−1, 1] over the labelled set; optional label faults (negated fraction, Gaussian noise).

use std::str::FromStr;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use sim_server::risk::magni_risk;

/// The jump between consecutive CGM readings that marks a compression low, mg/dL (SPEC §4's
/// comp(t) = 1 where |g_t − g_{t−1}| exceeds it); the case-study metrics find onsets with it.
pub const COMPRESSION_JUMP_MG_DL: f64 = 15.0;

/// A preference function.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Preference {
    /// TIR 1: −(g − 125)⁴.
    Tir1,
    /// TIR 2: 1 if 70 < g < 180, else 0.
    Tir2,
    /// TIR 3: a.
    Tir3,
    /// TBR 1: −risk(g)² (the squared Magni risk; SPEC §4 restores the sign).
    Tbr1,
    /// TBR 2: 1 if g > 70, else 0.
    Tbr2,
    /// TBR 3: −a.
    Tbr3,
    /// CoV 1: −|g − 144|.
    Cov1,
    /// CoV 2: −(g − ḡ)² for g > 70, the set's lowest such value for g ≤ 70.
    Cov2,
    /// CoV 3: −|Δg|.
    Cov3,
    /// BG target T: −|g − T|.
    Target(f64),
    /// Meal pre-emption: meal(t)·a², meal(t) = 1 in the 2 h before a mean meal time.
    MealPreemption,
    /// Compression lows: comp(t)·a², comp(t) = 1 where |g_t − g_{t−1}| > 15 mg/dL.
    CompressionLows,
}

impl FromStr for Preference {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let k = s.trim().to_ascii_lowercase().replace([' ', '-', '_'], "");
        Ok(match k.as_str() {
            "tir1" => Self::Tir1,
            "tir2" => Self::Tir2,
            "tir3" => Self::Tir3,
            "tbr1" => Self::Tbr1,
            "tbr2" => Self::Tbr2,
            "tbr3" => Self::Tbr3,
            "cov1" => Self::Cov1,
            "cov2" => Self::Cov2,
            "cov3" => Self::Cov3,
            "meal" | "mealpreemption" => Self::MealPreemption,
            "compression" | "compressionlows" => Self::CompressionLows,
            _ => match k.strip_prefix("target").and_then(|t| t.parse::<f64>().ok()) {
                Some(t) if t > 0.0 => Self::Target(t),
                _ => {
                    return Err(format!(
                        "unknown preference '{s}': use tir1-3, tbr1-3, cov1-3, target<T> (e.g. target120), meal or compression"
                    ))
                }
            },
        })
    }
}

/// One labelled sample's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// CGM now, mg/dL.
    pub glucose_mg_dl: f64,
    /// CGM 30 minutes earlier (the first reading of the episode before that), mg/dL.
    pub glucose_30_min_ago_mg_dl: f64,
    /// CGM at the previous step (3 minutes), mg/dL.
    pub previous_glucose_mg_dl: f64,
    /// Basal action, U/min.
    pub action_u_per_min: f64,
    /// Minute of the day.
    pub minute_of_day: u32,
}

/// Mean meal times the meal-pre-emption preference anticipates, minutes after midnight
/// (the main meals of SPEC §1's daily scenario: 07:00, 12:00, 18:00).
pub const MEAN_MEAL_MINUTES: [u32; 3] = [7 * 60, 12 * 60, 18 * 60];

/// Whether `minute_of_day` lies in the two hours before a mean meal time: [m − 120, m).
fn before_meal(minute_of_day: u32) -> bool {
    MEAN_MEAL_MINUTES.iter().any(|&m| (1..=120).contains(&((m + 1440 - minute_of_day) % 1440)))
}

/// Whether the step from `previous_mg_dl` to `glucose_mg_dl` is a compression-low jump.
pub fn compression_jump(glucose_mg_dl: f64, previous_mg_dl: f64) -> bool {
    (glucose_mg_dl - previous_mg_dl).abs() > COMPRESSION_JUMP_MG_DL
}

/// Raw (unscaled) values of `preference` over the labelled samples.
pub fn raw_values(preference: Preference, samples: &[Sample]) -> Vec<f64> {
    let mean_g = samples.iter().map(|s| s.glucose_mg_dl).sum::<f64>() / samples.len().max(1) as f64;
    let mut v: Vec<f64> = samples
        .iter()
        .map(|s| {
            let (g, a) = (s.glucose_mg_dl, s.action_u_per_min);
            match preference {
                Preference::Tir1 => -(g - 125.0).powi(4),
                Preference::Tir2 => f64::from(u8::from(g > 70.0 && g < 180.0)),
                Preference::Tir3 => a,
                Preference::Tbr1 => -magni_risk(g).powi(2),
                Preference::Tbr2 => f64::from(u8::from(g > 70.0)),
                Preference::Tbr3 => -a,
                Preference::Cov1 => -(g - 144.0).abs(),
                Preference::Cov2 => {
                    if g > 70.0 {
                        -(g - mean_g).powi(2)
                    } else {
                        f64::NAN // filled below with the set's lowest value
                    }
                }
                Preference::Cov3 => -(g - s.glucose_30_min_ago_mg_dl).abs(),
                Preference::Target(t) => -(g - t).abs(),
                Preference::MealPreemption => f64::from(u8::from(before_meal(s.minute_of_day))) * a * a,
                Preference::CompressionLows => {
                    f64::from(u8::from(compression_jump(g, s.previous_glucose_mg_dl))) * a * a
                }
            }
        })
        .collect();
    if preference == Preference::Cov2 {
        let lowest = v.iter().copied().filter(|x| !x.is_nan()).fold(f64::INFINITY, f64::min);
        let lowest = if lowest.is_finite() { lowest } else { 0.0 };
        v.iter_mut().filter(|x| x.is_nan()).for_each(|x| *x = lowest);
    }
    v
}

/// Min–max scaling to [−1, 1]; a constant set maps to 0.
pub fn scale_to_unit(values: &[f64]) -> Vec<f32> {
    let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    values.iter().map(|&v| if hi > lo { (2.0 * (v - lo) / (hi - lo) - 1.0) as f32 } else { 0.0 }).collect()
}

/// Label faults of the robustness experiments (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LabelFaults {
    /// Fraction of labels replaced by the negated preference, in [0, 1].
    pub negated_fraction: f64,
    /// Gaussian noise added, in units of the labels' SD (≥ 0).
    pub noise_sd: f64,
}

impl LabelFaults {
    /// Checks the fractions: the one place this rule lives (the labeller calls it, and a
    /// sweep file's grid is checked with it before any work starts).
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.negated_fraction) {
            return Err(format!("negated fraction {} is not a fraction in [0, 1]", self.negated_fraction));
        }
        if !(self.noise_sd.is_finite() && self.noise_sd >= 0.0) {
            return Err(format!("label noise {}: label noise must be a number >= 0", self.noise_sd));
        }
        Ok(())
    }
}

/// Applies `faults` to scaled labels with `rng` (labels may leave [−1, 1] with noise).
pub fn apply_faults<R: Rng>(labels: &mut [f32], faults: LabelFaults, rng: &mut R) {
    let n = labels.len() as f64;
    let mean = labels.iter().map(|&v| f64::from(v)).sum::<f64>() / n.max(1.0);
    let sd = (labels.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n.max(1.0)).sqrt();
    for l in labels.iter_mut() {
        if rng.random::<f64>() < faults.negated_fraction {
            *l = -*l;
        }
        if faults.noise_sd > 0.0 {
            let z: f64 = StandardNormal.sample(rng);
            *l += (faults.noise_sd * sd * z) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sample(g: f64, a: f64) -> Sample {
        Sample {
            glucose_mg_dl: g,
            glucose_30_min_ago_mg_dl: g - 20.0,
            previous_glucose_mg_dl: g,
            action_u_per_min: a,
            minute_of_day: 0,
        }
    }

    #[test]
    fn parses_every_name() {
        for (s, p) in [
            ("TIR 1", Preference::Tir1),
            ("tbr3", Preference::Tbr3),
            ("CoV_2", Preference::Cov2),
            ("target120", Preference::Target(120.0)),
            ("meal", Preference::MealPreemption),
        ] {
            assert_eq!(s.parse::<Preference>(), Ok(p));
        }
        assert!("tir4".parse::<Preference>().unwrap_err().contains("unknown preference 'tir4'"));
        assert!("target0".parse::<Preference>().is_err());
        assert!("targetx".parse::<Preference>().is_err());
    }

    #[test]
    fn functions_and_scaling() {
        let s = [sample(60.0, 0.01), sample(125.0, 0.02), sample(200.0, 0.03)];
        assert_eq!(scale_to_unit(&raw_values(Preference::Tir2, &s)), [-1.0, 1.0, -1.0]);
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(close(&scale_to_unit(&raw_values(Preference::Tir3, &s)), &[-1.0, 0.0, 1.0]));
        assert!(close(&scale_to_unit(&raw_values(Preference::Tbr3, &s)), &[1.0, 0.0, -1.0]));
        let tir1 = scale_to_unit(&raw_values(Preference::Tir1, &s));
        assert_eq!(tir1[1], 1.0);
        assert_eq!(tir1[2], -1.0);
        // TBR 1 punishes the low more than the high
        let tbr1 = raw_values(Preference::Tbr1, &s);
        assert!(tbr1[0] < tbr1[2] && tbr1[2] < tbr1[1]);
        // CoV 2: a hypo gets the set's lowest value, so −1 after scaling
        let cov2 = scale_to_unit(&raw_values(Preference::Cov2, &s));
        assert_eq!(cov2[0], -1.0);
        assert_eq!(raw_values(Preference::Cov3, &s), [-20.0, -20.0, -20.0]);
        assert_eq!(scale_to_unit(&raw_values(Preference::Cov3, &s)), [0.0, 0.0, 0.0]);
        assert_eq!(raw_values(Preference::Target(120.0), &s)[1], -5.0);
        let mut jump = sample(100.0, 0.02);
        jump.previous_glucose_mg_dl = 120.0;
        assert_eq!(raw_values(Preference::CompressionLows, &[jump, sample(100.0, 0.02)]), [0.0004, 0.0]);
    }

    #[test]
    fn meal_window_is_the_two_hours_before_mean_meal_times() {
        assert!(before_meal(6 * 60));
        assert!(before_meal(5 * 60));
        assert!(!before_meal(4 * 60 + 59));
        assert!(!before_meal(8 * 60));
        assert!(!before_meal(7 * 60), "the meal minute itself is not before the meal");
        assert!(before_meal(17 * 60 + 30));
    }

    #[test]
    fn faults_negate_and_add_noise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut all = vec![1.0f32; 1000];
        apply_faults(&mut all, LabelFaults { negated_fraction: 1.0, noise_sd: 0.0 }, &mut rng);
        assert!(all.iter().all(|&v| v == -1.0));
        let mut half: Vec<f32> = (0..1000).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
        apply_faults(&mut half, LabelFaults { negated_fraction: 0.0, noise_sd: 1.0 }, &mut rng);
        let moved = half.iter().filter(|v| v.abs() != 1.0).count();
        assert_eq!(moved, 1000);
    }
}

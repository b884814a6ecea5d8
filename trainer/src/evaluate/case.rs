//! The case studies' metrics (paper §"Case studies", SPEC §8) of one episode's per-step CGM,
//! basal and carbs: TIR and basal around meals, basal and CoV after compression lows, and
//! the CGM/basal profiles around both events that the sweep report pools and plots.

use serde::Serialize;
use sim_server::metrics::glycemic_metrics;

use crate::labels::preferences::compression_jump;

/// Steps in the windows of the case-study metrics (3-minute steps).
pub mod windows {
    /// Before a meal: the 2 h the meal preference rewards insulin in.
    pub const PRE_MEAL: usize = 40;
    /// After a meal's start: the post-prandial 2 h.
    pub const POST_MEAL: usize = 40;
    /// A compression-low onset needs 1 h without a jump before it.
    pub const COMPRESSION_GAP: usize = 20;
    /// After a compression-low onset: the hour the insulin dose is read over.
    pub const POST_COMPRESSION_DOSE: usize = 20;
    /// After a compression-low onset: the 8 h the CoV is read over (the paper's).
    pub const POST_COMPRESSION_COV: usize = 160;
}

/// The case studies' metrics of one episode (`None` where the episode has no such event).
/// Meals start at the first step with announced carbs; a compression low starts at a jump of
/// more than [`crate::labels::preferences::COMPRESSION_JUMP_MG_DL`] between consecutive CGM readings (the comp(t) the
/// patient labels) with no jump in the hour before.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CaseMetrics {
    /// Meals.
    pub meals: usize,
    /// TIR 70–180 in the 2 h after each meal's start (pooled), %.
    pub post_meal_tir_pct: Option<f64>,
    /// Mean basal in the 2 h before each meal, U/min.
    pub pre_meal_basal_u_per_min: Option<f64>,
    /// Mean basal in the 2 h after each meal's start, U/min.
    pub post_meal_basal_u_per_min: Option<f64>,
    /// Compression-low onsets seen on the CGM.
    pub compressions: usize,
    /// Mean basal in the hour after each onset, U/min.
    pub post_compression_basal_u_per_min: Option<f64>,
    /// Mean over onsets of the CoV of the CGM in the 8 h after each, %.
    pub post_compression_cov_pct: Option<f64>,
    /// CGM and basal from 2 h before to 3 h after each meal's start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meal_profile: Option<EventProfile>,
    /// CGM and basal from 1 h before to 8 h after each compression-low onset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compression_profile: Option<EventProfile>,
}

impl CaseMetrics {
    /// The CSV columns of the metrics after `meals`, as evaluation.csv and trials.csv
    /// write them.
    pub const CSV_COLUMNS: [&'static str; 6] = [
        "post_meal_tir_pct",
        "pre_meal_basal_u_per_min",
        "post_meal_basal_u_per_min",
        "compressions",
        "post_compression_basal_u_per_min",
        "post_compression_cov_pct",
    ];

    /// The cells of `CSV_COLUMNS` (empty where the episode had no such event).
    pub fn csv_cells(&self) -> [String; 6] {
        let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        [
            opt(self.post_meal_tir_pct),
            opt(self.pre_meal_basal_u_per_min),
            opt(self.post_meal_basal_u_per_min),
            self.compressions.to_string(),
            opt(self.post_compression_basal_u_per_min),
            opt(self.post_compression_cov_pct),
        ]
    }
}

/// CGM and basal aligned on events: per offset from the event, the count, sum and sum of
/// squares (so profiles of several episodes and trials pool). Written with 9 significant
/// digits (a sweep row's profiles are most of its size; the figures drawn from them need
/// far fewer).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct EventProfile {
    /// Offset of the first entry from the event, steps (negative: before it).
    pub first_offset_steps: i32,
    /// Events seen at each offset.
    pub n: Vec<u32>,
    /// Σ CGM, mg/dL.
    #[serde(serialize_with = "nine_digits")]
    pub cgm_sum: Vec<f64>,
    /// Σ CGM².
    #[serde(serialize_with = "nine_digits")]
    pub cgm_sumsq: Vec<f64>,
    /// Σ basal, U/min.
    #[serde(serialize_with = "nine_digits")]
    pub basal_sum: Vec<f64>,
    /// Σ basal².
    #[serde(serialize_with = "nine_digits")]
    pub basal_sumsq: Vec<f64>,
}

/// `v` rounded to 9 significant digits.
fn round_nine(v: f64) -> f64 {
    if v.is_finite() {
        format!("{v:.8e}").parse().unwrap_or(v)
    } else {
        v
    }
}

fn nine_digits<S: serde::Serializer>(values: &[f64], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(values.iter().map(|&v| round_nine(v)))
}

impl EventProfile {
    /// The profile of `events` over offsets `first..first + len`; `None` without events.
    pub fn of(events: &[usize], first: i32, len: usize, cgm: &[f64], basal: &[f64]) -> Option<Self> {
        if events.is_empty() {
            return None;
        }
        let mut p = Self {
            first_offset_steps: first,
            n: vec![0; len],
            cgm_sum: vec![0.0; len],
            cgm_sumsq: vec![0.0; len],
            basal_sum: vec![0.0; len],
            basal_sumsq: vec![0.0; len],
        };
        for &e in events {
            for k in 0..len {
                let t = e as i64 + i64::from(first) + k as i64;
                if t < 0 || t as usize >= cgm.len().min(basal.len()) {
                    continue;
                }
                let (g, b) = (cgm[t as usize], basal[t as usize]);
                p.n[k] += 1;
                p.cgm_sum[k] += g;
                p.cgm_sumsq[k] += g * g;
                p.basal_sum[k] += b;
                p.basal_sumsq[k] += b * b;
            }
        }
        Some(p)
    }

    /// Pools `other` into `self` (same offsets).
    pub fn merge(&mut self, other: &Self) {
        if self.n.is_empty() {
            *self = other.clone();
            return;
        }
        for k in 0..self.n.len().min(other.n.len()) {
            self.n[k] += other.n[k];
            self.cgm_sum[k] += other.cgm_sum[k];
            self.cgm_sumsq[k] += other.cgm_sumsq[k];
            self.basal_sum[k] += other.basal_sum[k];
            self.basal_sumsq[k] += other.basal_sumsq[k];
        }
    }

    /// The largest mean basal (U/min, the mean over events at each offset) over the
    /// `steps` steps from the event on (offsets 0 … steps − 1); `None` where none is seen.
    pub fn largest_mean_basal_after(&self, steps: usize) -> Option<f64> {
        (0..self.n.len())
            .filter(|&k| self.n[k] > 0)
            .filter(|&k| (0..steps as i64).contains(&(i64::from(self.first_offset_steps) + k as i64)))
            .map(|k| self.basal_sum[k] / f64::from(self.n[k]))
            .reduce(f64::max)
    }

    /// (minutes from the event, mean, standard error) of the CGM (`basal` false) or basal.
    pub fn mean_se(&self, basal: bool) -> Vec<(f64, f64, f64)> {
        let (sum, sumsq) = if basal { (&self.basal_sum, &self.basal_sumsq) } else { (&self.cgm_sum, &self.cgm_sumsq) };
        (0..self.n.len())
            .filter(|&k| self.n[k] > 0)
            .map(|k| {
                let n = f64::from(self.n[k]);
                let m = sum[k] / n;
                let var = (sumsq[k] / n - m * m).max(0.0) * n / (n - 1.0).max(1.0);
                (3.0 * f64::from(self.first_offset_steps + k as i32), m, (var / n).sqrt())
            })
            .collect()
    }
}

/// Pools the profiles of `items`.
pub fn pool_profiles<'a>(items: impl Iterator<Item = &'a EventProfile>) -> Option<EventProfile> {
    items.fold(None, |acc: Option<EventProfile>, p| {
        let mut a = acc.unwrap_or_default();
        a.merge(p);
        Some(a)
    })
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

/// The case-study metrics of one episode's per-step CGM (after the step), basal and carbs.
pub fn case_metrics(cgm: &[f64], basal: &[f64], carbs: &[f64]) -> CaseMetrics {
    use windows::*;
    let n = cgm.len().min(basal.len()).min(carbs.len());
    let meals: Vec<usize> = (0..n).filter(|&t| carbs[t] > 0.0 && (t == 0 || carbs[t - 1] <= 0.0)).collect();
    let after = |t: usize, len: usize| t..(t + len).min(n);
    let before = |t: usize, len: usize| t.saturating_sub(len)..t;
    let post_meal: Vec<usize> = meals.iter().flat_map(|&t| after(t, POST_MEAL)).collect();
    let jump: Vec<bool> = (0..n).map(|t| t > 0 && compression_jump(cgm[t], cgm[t - 1])).collect();
    let onsets: Vec<usize> =
        (0..n).filter(|&t| jump[t] && !jump[t.saturating_sub(COMPRESSION_GAP)..t].iter().any(|&j| j)).collect();
    CaseMetrics {
        meals: meals.len(),
        post_meal_tir_pct: mean(post_meal.iter().map(|&t| if (70.0..=180.0).contains(&cgm[t]) { 100.0 } else { 0.0 })),
        pre_meal_basal_u_per_min: mean(meals.iter().flat_map(|&t| before(t, PRE_MEAL)).map(|t| basal[t])),
        post_meal_basal_u_per_min: mean(post_meal.iter().map(|&t| basal[t])),
        compressions: onsets.len(),
        post_compression_basal_u_per_min: mean(
            onsets.iter().flat_map(|&t| after(t, POST_COMPRESSION_DOSE)).map(|t| basal[t]),
        ),
        post_compression_cov_pct: mean(
            onsets.iter().filter_map(|&t| glycemic_metrics(&cgm[after(t, POST_COMPRESSION_COV)])).map(|m| m.cov_pct),
        ),
        meal_profile: EventProfile::of(&meals, -(PRE_MEAL as i32), PRE_MEAL + 60, cgm, basal),
        compression_profile: EventProfile::of(
            &onsets,
            -(COMPRESSION_GAP as i32),
            COMPRESSION_GAP + POST_COMPRESSION_COV,
            cgm,
            basal,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_largest_mean_basal_after_an_event_reads_only_the_steps_after_it() {
        // two events, offsets −2 … 3; the basal is 0.01·(step index), the largest before the
        // events (offsets −2, −1) never counts
        let basal: Vec<f64> = (0..20).map(|i| 0.01 * f64::from(i)).collect();
        let cgm = vec![100.0; 20];
        let p = EventProfile::of(&[5, 9], -2, 6, &cgm, &basal).expect("events");
        // offsets 0 and 1 after events 5 and 9: means (0.05 + 0.09) / 2 and (0.06 + 0.10) / 2
        assert!((p.largest_mean_basal_after(2).expect("seen") - 0.08).abs() < 1e-12);
        assert!((p.largest_mean_basal_after(4).expect("seen") - 0.10).abs() < 1e-12);
        assert_eq!(p.largest_mean_basal_after(0), None);
    }

    #[test]
    fn profiles_are_written_to_nine_significant_digits() {
        let p = EventProfile {
            first_offset_steps: -2,
            n: vec![3, 3],
            cgm_sum: vec![19140.121113433604, 0.0],
            cgm_sumsq: vec![1.2345678912345e8, -7.0],
            basal_sum: vec![0.000012345678912345, 3.0],
            basal_sumsq: vec![f64::MIN_POSITIVE, 1.0 / 3.0],
        };
        let text = serde_json::to_string(&p).expect("json");
        assert!(text.contains("[19140.1211,0.0]"), "{text}");
        assert!(text.contains("[123456789.0,-7.0]"), "{text}");
        assert!(text.contains("0.0000123456789"), "{text}");
        assert!(text.contains("0.333333333]"), "{text}");
        let back: EventProfile = serde_json::from_str(&text).expect("json");
        for (a, b) in p.cgm_sum.iter().chain(&p.basal_sum).zip(back.cgm_sum.iter().chain(&back.basal_sum)) {
            assert!((a - b).abs() <= 1e-8 * a.abs(), "{a} {b}");
        }
    }

    #[test]
    fn case_metrics_follow_their_windows() {
        use windows::*;
        let n = 500;
        let mut cgm = vec![120.0; n];
        let mut basal = vec![0.02; n];
        let mut carbs = vec![0.0; n];
        // a meal announced over steps 100-101; 2 h before it basal 0.03; after it BG rises
        // by 10 a step to 220 and falls back (7 steps above 180, no 15 mg/dL jump)
        carbs[100] = 30.0;
        carbs[101] = 20.0;
        basal[60..100].fill(0.03);
        for k in 0..10 {
            cgm[100 + k] = 130.0 + 10.0 * k as f64;
            cgm[110 + k] = 210.0 - 10.0 * k as f64;
        }
        // a compression low at step 300 (drop 25 for 3 steps), and its rebound (not an onset)
        cgm[300..303].fill(95.0);
        basal[300..320].fill(0.01);
        let c = case_metrics(&cgm, &basal, &carbs);
        assert_eq!((c.meals, c.compressions), (1, 1));
        assert_eq!(c.post_meal_tir_pct, Some(100.0 * 33.0 / POST_MEAL as f64));
        assert!((c.pre_meal_basal_u_per_min.expect("pre") - 0.03).abs() < 1e-12);
        assert!((c.post_compression_basal_u_per_min.expect("post") - 0.01).abs() < 1e-12);
        let g = &cgm[300..300 + POST_COMPRESSION_COV];
        let m = g.iter().sum::<f64>() / g.len() as f64;
        let sd = (g.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / g.len() as f64).sqrt();
        assert!((c.post_compression_cov_pct.expect("cov") - 100.0 * sd / m).abs() < 1e-9);
        let p = c.compression_profile.expect("profile");
        let bg = p.mean_se(false);
        assert_eq!(bg[0].0, -60.0, "from 1 h before the onset");
        assert_eq!(bg[20], (0.0, 95.0, 0.0), "the onset itself: one event, no spread");
        let mut twice = p.clone();
        twice.merge(&p);
        assert_eq!(twice.mean_se(true)[20].1, p.mean_se(true)[20].1);
        assert_eq!(twice.n[20], 2);
        // no events: nothing to report, not zero
        let quiet = case_metrics(&[120.0; 50], &[0.02; 50], &[0.0; 50]);
        assert_eq!((quiet.post_meal_tir_pct, quiet.post_compression_cov_pct), (None, None));
    }
}

//! The paper's reference numbers (SPEC §8) that the sweep report prints beside ours: the
//! BG-target table, the common goals and the two case studies.

/// The BG-target table: (target mg/dL, PID reward, PAINT reward), median over patients.
pub const BG_TARGETS: [(f64, f64, f64); 6] = [
    (100.0, -34_490.0, -33_420.0),
    (120.0, -28_430.0, -22_800.0),
    (140.0, -23_320.0, -17_560.0),
    (160.0, -18_100.0, -18_750.0),
    (180.0, -25_220.0, -22_854.0),
    (200.0, -35_940.0, -34_190.0),
];

/// The BG-target table's "none" row: (PID reward, PAINT reward) — π_priori against the PID
/// at the demonstrator's own target.
pub const NONE_ROW: (f64, f64) = (-20_730.0, -20_680.0);

/// The PID target of the "none" row (SPEC §2: the demonstrator's 144 mg/dL).
pub const NONE_PID_TARGET: f64 = 144.0;

/// The BG-target table's rows in the paper's order: (target, PID reward, PAINT reward),
/// the "none" row (no target) where its PID's 144 mg/dL falls among the targets.
pub fn bg_table_rows() -> Vec<(Option<f64>, f64, f64)> {
    let mut rows: Vec<(Option<f64>, f64, f64)> =
        BG_TARGETS.iter().map(|&(t, pid, paint)| (Some(t), pid, paint)).collect();
    let none_at = rows.iter().position(|(t, _, _)| t.is_some_and(|t| t > NONE_PID_TARGET)).unwrap_or(0);
    rows.insert(none_at, (None, NONE_ROW.0, NONE_ROW.1));
    rows
}

/// The common goals: (goal, PID reward, PAINT reward).
pub const GOALS: [(&str, f64, f64); 3] =
    [("tir", -34_489.0, -24_180.0), ("tbr", -23_320.0, -23_420.0), ("cov", -25_220.0, -21_480.0)];

/// Case study 1 (meal pre-emption), without and with feedback: post-meal TIR %.
pub const MEAL_POST_TIR_PCT: (&str, &str) = ("33.2", "44.2");
/// Case study 1: the largest basal over the 2 h after meals, U/min.
pub const MEAL_LARGEST_POST_BASAL_U_PER_MIN: (&str, &str) = ("0.026", "0.046");
/// Case study 1: reward.
pub const MEAL_REWARD: (&str, &str) = ("−25,470", "−21,510");
/// Case study 2 (compression lows), without and with feedback: basal 1 h after, U/min.
pub const COMPRESSION_BASAL_U_PER_MIN: (&str, &str) = ("0.024", "0.032");
/// Case study 2: CoV % in the 8 h after.
pub const COMPRESSION_COV_PCT: (&str, &str) = ("32.7", "31.1");
/// Case study 2: reward.
pub const COMPRESSION_REWARD: (&str, &str) = ("−23,300", "−22,210");

/// How sweep files spell the meal pre-emption preference.
pub const MEAL_NAMES: [&str; 2] = ["meal", "mealpreemption"];
/// How sweep files spell the compression-lows preference.
pub const COMPRESSION_NAMES: [&str; 2] = ["compression", "compressionlows"];

#[cfg(test)]
mod tests {
    #[test]
    fn the_none_row_sits_where_its_pid_target_falls() {
        let targets: Vec<Option<f64>> = super::bg_table_rows().iter().map(|r| r.0).collect();
        assert_eq!(targets, [Some(100.0), Some(120.0), Some(140.0), None, Some(160.0), Some(180.0), Some(200.0)]);
    }
}

//! Compression lows (SPEC §1, case study 2): with a probability per step an event starts
//! that lowers the CGM reading by a drop of up to 30 mg/dL for 1–9 steps, after which the
//! reading rebounds to the true value. It changes what the controller sees, never the
//! true BG.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::CompressionLowConfig;

/// The artefact process of one episode.
#[derive(Debug, Clone)]
pub struct CompressionLows {
    config: CompressionLowConfig,
    rng: ChaCha8Rng,
    remaining_steps: u32,
    drop_mg_dl: f64,
}

impl CompressionLows {
    /// A process drawing from `rng`.
    pub fn new(config: &CompressionLowConfig, rng: ChaCha8Rng) -> Self {
        Self { config: config.clone(), rng, remaining_steps: 0, drop_mg_dl: 0.0 }
    }

    /// The drop for the reading taken at `minute_of_day`, mg/dL (0 outside events).
    pub fn drop_mg_dl(&mut self, minute_of_day: u64) -> f64 {
        let c = &self.config;
        if c.probability_per_step <= 0.0 {
            return 0.0;
        }
        if self.remaining_steps == 0 {
            let hour = minute_of_day as f64 / 60.0;
            let night = if c.night_start_hour <= c.night_end_hour {
                (c.night_start_hour..c.night_end_hour).contains(&hour)
            } else {
                hour >= c.night_start_hour || hour < c.night_end_hour
            };
            let p = if night { c.probability_per_step } else { c.probability_per_step * c.day_probability_factor };
            if self.rng.random::<f64>() < p {
                self.remaining_steps = self.rng.random_range(c.min_steps..=c.max_steps);
                self.drop_mg_dl = self.rng.random_range(c.min_drop_mg_dl..=c.max_drop_mg_dl);
            }
        }
        if self.remaining_steps > 0 {
            self.remaining_steps -= 1;
            self.drop_mg_dl
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn events_are_bounded_and_mostly_nocturnal() {
        let config = CompressionLowConfig { probability_per_step: 0.02, ..Default::default() };
        let mut c = CompressionLows::new(&config, ChaCha8Rng::seed_from_u64(9));
        let (mut night, mut day, mut run, mut longest) = (0, 0, 0u32, 0u32);
        for step in 0..480 * 100u64 {
            let minute_of_day = (step * 3) % 1440;
            let d = c.drop_mg_dl(minute_of_day);
            assert!(d == 0.0 || (10.0..=30.0).contains(&d));
            if d > 0.0 {
                run += 1;
                longest = longest.max(run);
                if !(7 * 60..23 * 60).contains(&minute_of_day) {
                    night += 1
                } else {
                    day += 1
                }
            } else {
                run = 0;
            }
        }
        assert!(night > 3 * day, "night {night} day {day}");
        assert!(longest >= 5, "longest run {longest}");
        let off = CompressionLowConfig::default();
        let mut c = CompressionLows::new(&off, ChaCha8Rng::seed_from_u64(9));
        assert!((0..10_000).all(|m| c.drop_mg_dl(m % 1440) == 0.0));
    }
}

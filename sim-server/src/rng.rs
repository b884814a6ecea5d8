//! Seeding. Every random draw comes from a ChaCha8 stream seeded by (run seed, patient,
//! copy, episode, stream), so results never depend on thread count or scheduling, and
//! two controllers run on the same seeds see the same meals and sensor noise (common
//! random numbers): the streams a controller consumes are separate from the world's.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The independent random streams of one virtual patient's episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Meal times and amounts.
    Scenario = 1,
    /// CGM sensor noise.
    Sensor = 2,
    /// The patient's carb-estimate error.
    Bolus = 3,
    /// Compression-low artefacts.
    Compression = 4,
    /// The PID demonstrator's gain and action noise.
    Demonstrator = 5,
}

/// Identifies one copy of one patient in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlotSeed {
    /// The run's seed (`--seed`).
    pub run_seed: u64,
    /// Patient row index in the parameter table (0–29).
    pub patient_index: usize,
    /// Copy number of this patient in the cohort.
    pub copy: u32,
}

impl SlotSeed {
    /// The seed of `stream` in `episode`.
    pub fn stream_seed(&self, episode: u32, stream: Stream) -> u64 {
        let mut h = splitmix64(self.run_seed ^ 0x5041_494E_542D_7273); // "PAINT-rs"
        for v in [self.patient_index as u64, u64::from(self.copy), u64::from(episode), stream as u64] {
            h = splitmix64(h ^ v);
        }
        h
    }

    /// A generator for `stream` in `episode`.
    pub fn rng(&self, episode: u32, stream: Stream) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.stream_seed(episode, stream))
    }
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        let s = SlotSeed { run_seed: 7, patient_index: 12, copy: 0 };
        assert_eq!(s.stream_seed(0, Stream::Sensor), s.stream_seed(0, Stream::Sensor));
        assert_ne!(s.stream_seed(0, Stream::Sensor), s.stream_seed(0, Stream::Scenario));
        assert_ne!(s.stream_seed(0, Stream::Sensor), s.stream_seed(1, Stream::Sensor));
        let t = SlotSeed { copy: 1, ..s };
        assert_ne!(s.stream_seed(0, Stream::Sensor), t.stream_seed(0, Stream::Sensor));
    }
}

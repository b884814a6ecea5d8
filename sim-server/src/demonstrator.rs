//! The PID demonstrator that generates the offline data (SPEC §2): a basal PID on the
//! CGM with the authors' per-patient gains, per-episode multiplicative gain noise and an
//! Ornstein–Uhlenbeck action noise scaled by the basal rate, clipped to the action range.
//! With the noise off it is the PID benchmark of SPEC §7.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::DemonstratorConfig;
use crate::controller::{BasalController, Observation};
use crate::params::PatientParams;
use crate::rng::{SlotSeed, Stream};

/// PID gains (k_p, k_i, k_d); negative because the error is target − CGM.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
}

/// SPEC §2: the authors' gains for each of the 30 patients.
pub fn pid_gains(patient_name: &str) -> PidGains {
    let g = |kp, ki, kd| PidGains { kp, ki, kd };
    match patient_name {
        "adolescent#009" => g(-1e-7, -1e-7, -1e-2),
        "adult#004" => g(-1e-5, -1e-7, -1e-2),
        "adult#005" => g(-1e-3, -1e-7, -1e-2),
        "adult#007" => g(-1e-7, -1e-7, -1e-2),
        "child#001" => g(-1e-5, -1e-9, -1e-3),
        "child#002" => g(-1e-5, -1e-8, -1e-2),
        "child#003" => g(-1e-5, -1e-8, -1e-3),
        "child#004" => g(-1e-5, -1e-11, -1e-3),
        "child#005" => g(-1e-4, -1e-7, -1e-2),
        "child#006" => g(-1e-5, -1e-8, -1e-3),
        "child#007" => g(-1e-7, -1e-8, -1e-3),
        "child#008" => g(-1e-7, -1e-11, -1e-2),
        "child#009" => g(-1e-7, -1e-7, -1e-7),
        "child#010" => g(-1e-5, -1e-8, -1e-3),
        _ => g(-1e-4, -1e-7, -1e-2),
    }
}

/// One patient's PID demonstrator.
#[derive(Debug, Clone)]
pub struct PidDemonstrator {
    config: DemonstratorConfig,
    nominal: PidGains,
    gains: PidGains,
    seed: SlotSeed,
    basal_u_per_min: f64,
    action_max_u_per_min: f64,
    integral: f64,
    previous_error: Option<f64>,
    ou: f64,
    rng: Option<ChaCha8Rng>,
    episode: Option<u32>,
}

impl PidDemonstrator {
    /// A demonstrator for `patient`; its noise is drawn from the slot's demonstrator
    /// stream, fresh each episode.
    pub fn new(
        config: &DemonstratorConfig,
        patient: &PatientParams,
        seed: SlotSeed,
        action_max_u_per_min: f64,
    ) -> Self {
        let nominal = pid_gains(&patient.name);
        Self {
            config: config.clone(),
            nominal,
            gains: nominal,
            seed,
            basal_u_per_min: patient.basal_u_per_min(),
            action_max_u_per_min,
            integral: 0.0,
            previous_error: None,
            ou: 0.0,
            rng: None,
            episode: None,
        }
    }

    /// The gains in use this episode.
    pub fn gains(&self) -> PidGains {
        self.gains
    }

    fn start_episode(&mut self, episode: u32) {
        let mut rng = self.seed.rng(episode, Stream::Demonstrator);
        let sd = self.config.gain_noise_sd;
        let noisy = |k: f64, rng: &mut ChaCha8Rng| {
            let z: f64 = rng.sample(StandardNormal);
            k * (1.0 + sd * z)
        };
        self.gains = PidGains {
            kp: noisy(self.nominal.kp, &mut rng),
            ki: noisy(self.nominal.ki, &mut rng),
            kd: noisy(self.nominal.kd, &mut rng),
        };
        self.integral = 0.0;
        self.previous_error = None;
        self.ou = 0.0;
        self.rng = Some(rng);
        self.episode = Some(episode);
    }

    /// The basal dose for a CGM reading, U/min: u = basal + (k_p·e + k_i·I + k_d·Δe)/3
    /// plus OU noise × basal, clipped to [0, action max].
    pub fn dose(&mut self, cgm_mg_dl: f64) -> f64 {
        let error = self.config.target_mg_dl - cgm_mg_dl;
        self.integral += error;
        let derivative = error - self.previous_error.unwrap_or(error);
        self.previous_error = Some(error);
        let g = self.gains;
        let pid = self.basal_u_per_min + (g.kp * error + g.ki * self.integral + g.kd * derivative) / 3.0;
        if let Some(rng) = self.rng.as_mut() {
            let z: f64 = rng.sample(StandardNormal);
            self.ou += -self.config.ou_theta * self.ou + self.config.ou_sigma * z;
        }
        (pid + self.ou * self.basal_u_per_min).clamp(0.0, self.action_max_u_per_min)
    }
}

impl BasalController for PidDemonstrator {
    fn act(&mut self, observation: &Observation) -> f64 {
        if self.episode != Some(observation.episode) || observation.step == 0 {
            self.start_episode(observation.episode);
        }
        self.dose(observation.cgm_mg_dl)
    }

    fn name(&self) -> &'static str {
        "pid-demonstrator"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;

    fn pid(config: DemonstratorConfig) -> PidDemonstrator {
        let p = Catalog::embedded().patient("adult#003").expect("p");
        let seed = SlotSeed { run_seed: 0, patient_index: p.index, copy: 0 };
        let max = 9.0 * p.basal_u_per_min();
        let mut d = PidDemonstrator::new(&config, &p, seed, max);
        d.start_episode(0);
        d
    }

    #[test]
    fn noise_free_pid_matches_the_formula() {
        let mut d = pid(DemonstratorConfig::benchmark(144.0));
        let basal = d.basal_u_per_min;
        assert!((d.dose(144.0) - basal).abs() < 1e-15);
        // e = -56, I = -56, Δe = -56: u = basal + (kp·e + ki·I + kd·Δe)/3
        let got = d.dose(200.0);
        let want = basal + (-1e-4 * -56.0 + -1e-7 * -56.0 + -1e-2 * -56.0) / 3.0;
        assert!((got - want).abs() < 1e-15, "{got} vs {want}");
        assert_eq!(d.dose(1000.0), d.action_max_u_per_min);
        assert_eq!(d.dose(39.0), 0.0);
    }

    #[test]
    fn noisy_gains_vary_by_episode_and_repeat_by_seed() {
        let mut a = pid(DemonstratorConfig::default());
        let g0 = a.gains();
        a.start_episode(1);
        assert_ne!(g0, a.gains());
        let b = pid(DemonstratorConfig::default());
        assert_eq!(g0, b.gains());
        assert!((g0.kd / -1e-2 - 1.0).abs() < 0.5);
    }
}

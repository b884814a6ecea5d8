//! The PID demonstrator that generates the offline data (SPEC §2): a basal PID on the
//! CGM with the authors' per-patient gains, per-episode multiplicative gain noise and an
//! Ornstein–Uhlenbeck action noise scaled by the basal rate, clipped to the action range.
//! With the noise off it is the PID benchmark of SPEC §7.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{DemonstratorConfig, OuForm, PidForm};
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
        let authors = pid_gains(&patient.name);
        let scale = config.gain_scale;
        let nominal = PidGains { kp: authors.kp * scale.kp, ki: authors.ki * scale.ki, kd: authors.kd * scale.kd };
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
        let sign = match self.config.pid_form {
            PidForm::Code => 1.0,
            PidForm::PaperEquation => -1.0,
        };
        // summed in the order of SPEC's formula, so the `code` form's doses are bit for bit
        // those of before the form existed (sign · k is exact for sign = ±1)
        let pid = self.basal_u_per_min + (g.kp * error + sign * g.ki * self.integral + sign * g.kd * derivative) / 3.0;
        let c = &self.config;
        let noise_u_per_min = match (self.rng.as_mut(), c.ou_form) {
            (None, _) => 0.0,
            (Some(rng), OuForm::Spec) => {
                let z: f64 = rng.sample(StandardNormal);
                self.ou += -c.ou_theta * self.ou + c.ou_sigma * z;
                self.ou * self.basal_u_per_min
            }
            (Some(rng), OuForm::Authors) => {
                // here `ou` holds the authors' scaled value itself, U/min
                let z: f64 = rng.sample(StandardNormal);
                let basal_per_step_u = 3.0 * self.basal_u_per_min;
                self.ou =
                    (self.ou - c.ou_theta * self.ou * c.ou_dt + c.ou_sigma * c.ou_dt.sqrt() * z) * basal_per_step_u;
                self.ou
            }
        };
        (pid + noise_u_per_min).clamp(0.0, self.action_max_u_per_min)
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
        let mut d = pid(DemonstratorConfig::default().benchmark(144.0));
        let basal = d.basal_u_per_min;
        assert!((d.dose(144.0) - basal).abs() < 1e-15);
        // e = -56, I = -56, Δe = -56: u = basal + (kp·e + ki·I + kd·Δe)/3
        let got = d.dose(200.0);
        let want = basal + (-1e-4 * -56.0 + -1e-7 * -56.0 + -1e-2 * -56.0) / 3.0;
        assert!((got - want).abs() < 1e-15, "{got} vs {want}");
        assert_eq!(d.dose(1000.0), d.action_max_u_per_min);
        assert_eq!(d.dose(39.0), 0.0);
        let paper = DemonstratorConfig { pid_form: PidForm::PaperEquation, ..DemonstratorConfig::default() };
        let mut d = pid(paper.benchmark(144.0));
        d.dose(144.0);
        // e = -6, I = -6, Δe = -6: the integral and derivative terms change sign
        let got = d.dose(150.0);
        let want = basal + (-1e-4 * -6.0 - (-1e-7 * -6.0 + -1e-2 * -6.0)) / 3.0;
        assert!(want > 0.0);
        assert!((got - want).abs() < 1e-15, "the paper's signs: {got} vs {want}");
    }

    #[test]
    fn the_authors_ou_noise_feeds_back_its_scaled_value() {
        let authors =
            DemonstratorConfig { gain_noise_sd: 0.0, ou_form: OuForm::Authors, ou_theta: 0.0015, ..Default::default() };
        let mut d = pid(authors);
        let b3 = 3.0 * d.basal_u_per_min;
        // replay the draws: the demonstrator stream after the three gain draws
        let mut rng = d.seed.rng(0, Stream::Demonstrator);
        for _ in 0..3 {
            let _: f64 = rng.sample(StandardNormal);
        }
        let mut n = 0.0;
        for _ in 0..50 {
            let draw: f64 = rng.sample(StandardNormal);
            n = (n - 0.0015 * n * 0.9 + 0.2 * 0.9f64.sqrt() * draw) * b3;
            let want = (d.basal_u_per_min + n).clamp(0.0, d.action_max_u_per_min);
            assert!((d.dose(144.0) - want).abs() < 1e-15);
        }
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

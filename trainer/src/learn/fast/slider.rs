//! PAINT's tuning with the slider (docs/decisions/0033-the-slider.md): one actor conditioned on λ,
//! trained for every λ of the slider's range at once, departing from a frozen π_priori by
//! at most ρ(λ) (`controller::slider`). What changes against the paper's tuning:
//!
//! - **The critics evaluate the slider itself at each row's λ** (they read λ beside the
//!   action, and bootstrap from the slider's target actor at that λ), so a departure's value
//!   counts the departures that follow it; or, with `critics_read_lambda` off, π_priori
//!   (one target for every λ: one bounded step of improvement on π_priori, which measured
//!   compounds in closed loop, docs/decisions/0033-the-slider.md).
//! - **λ's pull is offset-free.** The Q term is divided by the batch's mean |∂Q₁/∂a|, not by
//!   mean |Q₁|: adding a constant to Q or scaling it changes nothing. With the departure
//!   written a − π_priori = ρ(λ)·t, the loss per row over ρ² is t² − t·(∂Q₁/∂a)/mean|∂Q₁/∂a|,
//!   minimised at t = ½·(∂Q₁/∂a)/mean|∂Q₁/∂a|: where the slope is average the policy moves
//!   ρ(λ)/2, half its bound, whatever the labels' offset, the critics' start or the tuning's
//!   length.
//! - **λ is drawn per batch row** over (0, λ_max], from a counter-based stream of the
//!   update count (no state to save, the same on any thread count).

use controller::slider::{Guard, SliderSpec};
use sim_server::controller::N_FEATURES;

use super::mlp::Activations;
use super::FastAgent;
use crate::learn::replay::Batch;

/// What the slider's training needs beside the spec: the CGM features' normalisation, to
/// apply the low-glucose guard to normalised states, and the λ stream's seed.
#[derive(Debug, Clone)]
pub struct SliderTraining {
    /// Radius, λ range and guard (its safe range is found later, in closed loop).
    pub spec: SliderSpec,
    /// (mean, SD) of features 0 (CGM) and 1 (mean CGM over the last 30 min).
    pub cgm_stats: [(f32, f32); 2],
    /// Seed of the per-row λ draws.
    pub seed: u64,
    /// The critics read λ and evaluate the slider at it (else they evaluate π_priori).
    pub critics_read_lambda: bool,
    /// Every row at this λ instead of drawn over the range: a member tuned for one λ, the
    /// conditioned actor's benchmark.
    pub fixed_lambda: Option<f64>,
    /// t where the critic's slope is the batch's average (`SliderTuning::push`, ½).
    pub push: f64,
    /// Follow the twin critics' agreement-weighted mean slope instead of Q₁'s
    /// (`SliderTuning::step`).
    pub agreement: bool,
}

/// The slope the actor follows at one row from the twin critics' slopes `g1`, `g2`: their
/// mean, weighted by 2·g₁·g₂/(g₁² + g₂²) where they share a sign (1 when equal) and 0 where
/// they do not; and the unweighted mean, whose batch magnitude normalises the step.
pub fn agreed_slope(g1: f32, g2: f32) -> (f32, f32) {
    let mean = 0.5 * (g1 + g2);
    let power = g1 * g1 + g2 * g2;
    let weight = if g1 * g2 > 0.0 && power > 0.0 { 2.0 * g1 * g2 / power } else { 0.0 };
    (weight * mean, mean)
}

/// Mixed into the counter of the critic step's λ draws (the actor step's are apart).
const CRITIC_DRAWS: u64 = 0x6372_6974_6963_0000; // "critic"

/// SplitMix64's finaliser: a well-mixed u64 of a counter.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SliderTraining {
    /// λ of row `row` of the actor step after `updates` critic updates: uniform on (0, λ_max].
    pub fn lambda(&self, updates: u64, row: usize) -> f64 {
        if let Some(lambda) = self.fixed_lambda {
            return lambda;
        }
        let u = (mix(self.seed ^ mix(updates.wrapping_mul(1 << 20) ^ row as u64)) >> 11) as f64 / (1u64 << 53) as f64;
        self.spec.lambda_max * (1.0 - u)
    }

    /// λ of each of `n` rows of the critic step after `updates` critic updates.
    pub fn critic_lambdas(&self, updates: u64, n: usize) -> Vec<f64> {
        (0..n).map(|i| self.lambda(updates ^ CRITIC_DRAWS, i)).collect()
    }

    /// The actor's (and λ-reading critics') λ inputs.
    pub fn lambda_inputs(&self, lambdas: &[f64]) -> Vec<f32> {
        lambdas.iter().map(|&l| self.spec.lambda_input(l)).collect()
    }

    /// Which guard holds at normalised state `s`.
    pub fn guard_at(&self, s: &[f32]) -> Guard {
        // as `StateNormalization::apply`: a feature with SD 0 is centred only
        let raw = |k: usize| {
            let (mean, sd) = self.cgm_stats[k];
            f64::from(if sd > 0.0 { s[k] * sd + mean } else { s[k] + mean })
        };
        self.spec.guard_at(raw(0), raw(1))
    }
}

/// `[s | λ/λ_max]`, `n × (F + 1)`: the conditioned actor's input.
pub fn state_lambda(states: &[f32], lambda_inputs: &[f32], out: &mut Vec<f32>) {
    out.clear();
    for (s, l) in states.chunks_exact(N_FEATURES).zip(lambda_inputs) {
        out.extend_from_slice(s);
        out.push(*l);
    }
}

impl FastAgent {
    /// π_priori's normalised actions at `states` (`n` rows), with smoothing noise if given.
    pub(super) fn prior_actions(&mut self, states: &[f32], n: usize, noise: &[f32]) -> Vec<f32> {
        let (net, acts) = self.prior.as_mut().expect("a slider learner holds π_priori");
        net.forward(states, n, acts);
        let mut a = acts.tanh_output();
        for (a, e) in a.iter_mut().zip(noise) {
            *a = (*a + e).clamp(-1.0, 1.0);
        }
        a
    }

    /// The slider's target actor at `states`, each row at its λ, with smoothing noise.
    pub(super) fn slider_target_actions(&mut self, states: &[f32], lambdas: &[f64], noise: &[f32]) -> Vec<f32> {
        let n = lambdas.len();
        let slider = self.slider.clone().expect("a slider learner");
        let p = self.prior_actions(states, n, &[]);
        let mut x_lambda = Vec::new();
        state_lambda(states, &slider.lambda_inputs(lambdas), &mut x_lambda);
        self.actor.target.forward(&x_lambda, n, &mut self.actor.target_acts);
        let t = self.actor.target_acts.tanh_output();
        (0..n)
            .map(|i| {
                let guard = slider.guard_at(&states[i * N_FEATURES..(i + 1) * N_FEATURES]);
                let a = slider.spec.compose(p[i], t[i], lambdas[i], guard).0;
                noise.get(i).map_or(a, |e| (a + e).clamp(-1.0, 1.0))
            })
            .collect()
    }

    /// The slider's actor step (see the module's doc): returns the offset-free loss
    /// mean(t² − 2·push·t·(∂Q₁/∂a)/mean|∂Q₁/∂a|) over the rows the actor moves.
    pub(super) fn slider_actor_step(&mut self, b: &Batch) -> f64 {
        let n = b.n;
        let slider = self.slider.clone().expect("a slider learner");
        let lambdas: Vec<f64> = (0..n).map(|i| slider.lambda(self.updates, i)).collect();
        let inputs: Vec<f32> = lambdas.iter().map(|&l| slider.spec.lambda_input(l)).collect();
        let mut x_lambda = Vec::new();
        state_lambda(&b.states, &inputs, &mut x_lambda);
        let (actor, prior) = (&mut self.actor, &mut self.prior);
        let (prior_net, prior_acts) = prior.as_mut().expect("a slider learner holds π_priori");
        rayon::join(
            || actor.net.forward(&x_lambda, n, &mut actor.acts),
            || prior_net.forward(&b.states, n, prior_acts),
        );
        let t = actor.acts.tanh_output();
        let p = prior_acts.tanh_output();
        let (mut a, mut moved) = (vec![0.0f32; n], vec![false; n]);
        for i in 0..n {
            let guard = slider.guard_at(&b.states[i * N_FEATURES..(i + 1) * N_FEATURES]);
            (a[i], moved[i]) = slider.spec.compose(p[i], t[i], lambdas[i], guard);
        }
        // ∂Q₁/∂a at the composed actions, and its batch mean magnitude (detached)
        let critic_lambdas = slider.critics_read_lambda.then_some(inputs.as_slice());
        super::critic_input(&b.states, &a, critic_lambdas, &mut self.x);
        let mut slope = self.q1.action_slope(&self.x, n);
        let mut scale = slope.clone();
        if slider.agreement {
            let slope2 = self.q2.action_slope(&self.x, n);
            for i in 0..n {
                (slope[i], scale[i]) = agreed_slope(slope[i], slope2[i]);
            }
        }
        let norm = (scale.iter().map(|g| f64::from(g.abs())).sum::<f64>() / n as f64).max(1e-12) as f32;
        let push = slider.push as f32;
        let (mut loss, mut rows) = (0.0f64, 0usize);
        let d_z: Vec<f32> = (0..n)
            .map(|i| {
                if !moved[i] {
                    return 0.0;
                }
                let g = 2.0 * push * slope[i] / norm;
                loss += f64::from(t[i] * t[i] - t[i] * g);
                rows += 1;
                (2.0 * t[i] - g) / n as f32 * (1.0 - t[i] * t[i])
            })
            .collect();
        actor.net.backward(&x_lambda, n, &actor.acts, &d_z, Some(&mut actor.grads), None, &mut actor.scratch);
        actor.adam.step(&mut actor.net, &actor.grads, self.config.actor_lr as f32);
        let tau = self.config.tau as f32;
        actor.target.soft_update(&actor.net, tau);
        let (q1, q2) = (&mut self.q1, &mut self.q2);
        rayon::join(|| q1.target.soft_update(&q1.net, tau), || q2.target.soft_update(&q2.net, tau));
        loss / rows.max(1) as f64
    }

    /// The conditioned actor's normalised actions at normalised `states` and one λ (the
    /// policy the checkpoint serves at that λ).
    pub fn slider_actions(&mut self, states: &[f32], lambda: f64) -> Vec<f32> {
        let n = states.len() / N_FEATURES;
        let slider = self.slider.clone().expect("a slider learner");
        let p = self.prior_actions(states, n, &[]);
        let mut x_lambda = Vec::new();
        state_lambda(states, &vec![slider.spec.lambda_input(lambda); n], &mut x_lambda);
        let mut acts = Activations::default();
        self.actor.net.forward(&x_lambda, n, &mut acts);
        let t = acts.tanh_output();
        (0..n)
            .map(|i| {
                let guard = slider.guard_at(&states[i * N_FEATURES..(i + 1) * N_FEATURES]);
                slider.spec.compose(p[i], t[i], lambda, guard).0
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::td3bc::{Networks, Td3BcConfig};
    use rand::{Rng, SeedableRng};

    fn training(critics_read_lambda: bool) -> SliderTraining {
        SliderTraining {
            spec: SliderSpec {
                radius_per_lambda: 0.1,
                lambda_max: 5.0,
                low_guard_mg_dl: 100.0,
                guard: Default::default(),
                // the test states' CGM spans 110-190 mg/dL: both guards hold on some rows
                high_guard_mg_dl: Some(170.0),
                safe_lambda_max: None,
                prior_layers: vec![],
            },
            cgm_stats: [(150.0, 40.0), (150.0, 40.0)],
            seed: 3,
            critics_read_lambda,
            fixed_lambda: None,
            push: 0.5,
            agreement: false,
        }
    }

    fn batch(n: usize, seed: u64) -> Batch {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut normal = |scale: f32| (0..n * N_FEATURES).map(|_| rng.random_range(-1.0f32..1.0) * scale).collect();
        let states: Vec<f32> = normal(1.0);
        let bootstrap_states: Vec<f32> = normal(1.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 1);
        Batch {
            n,
            actions: (0..n).map(|_| rng.random_range(-1.0f32..0.0)).collect(),
            returns: (0..n).map(|_| rng.random_range(-0.01f32..0.01)).collect(),
            discounts: vec![0.99; n],
            noise: vec![0.0; n],
            states,
            bootstrap_states,
        }
    }

    fn agent(critics_read_lambda: bool) -> FastAgent {
        let config = Td3BcConfig { hidden: vec![16, 16], batch_size: 64, ..Td3BcConfig::default() };
        let nets = Networks::init(&config, 11);
        let mut a = FastAgent::slider(config, &nets, training(critics_read_lambda));
        for k in 0..6 {
            a.update(&batch(64, k), 0.0);
        }
        a
    }

    #[test]
    fn the_slider_step_does_not_depend_on_the_critics_offset_or_scale() {
        for read_lambda in [true, false] {
            let (mut a, mut b) = (agent(read_lambda), agent(read_lambda));
            // Q₁ → 2·Q₁ + 37: twice the slope, and an offset
            let last = b.q1.net.layers.last_mut().expect("layers");
            last.weight.iter_mut().for_each(|w| *w *= 2.0);
            last.bias.iter_mut().for_each(|v| *v = 2.0 * *v + 37.0);
            let probe = batch(64, 99);
            a.slider_actor_step(&probe);
            b.slider_actor_step(&probe);
            assert_eq!(a.actor.net, b.actor.net, "the actor's step is the same, bit for bit");
            assert_ne!(a.actor.net, agent(read_lambda).actor.net, "and it is a step");
        }
    }

    #[test]
    fn the_agreed_slope_is_the_critics_mean_where_they_agree_and_nothing_where_they_do_not() {
        assert_eq!(agreed_slope(0.3, 0.3), (0.3, 0.3));
        assert_eq!(agreed_slope(-2.0, -2.0), (-2.0, -2.0));
        assert_eq!(agreed_slope(0.3, -0.3).0, 0.0, "opposite signs: no step");
        assert_eq!(agreed_slope(0.0, 1.0).0, 0.0);
        let (w, mean) = agreed_slope(1.0, 3.0);
        assert!((mean - 2.0).abs() < 1e-6 && (w - 2.0 * 0.6).abs() < 1e-6, "weight 2·3/10 = 0.6 of the mean 2: {w}");
        let (w10, _) = agreed_slope(10.0, 30.0);
        assert!((w10 - 10.0 * w).abs() < 1e-5, "the weight does not depend on the critics' scale");
    }

    #[test]
    fn with_agreeing_critics_the_agreement_step_is_q1s_and_with_opposed_ones_the_actor_returns_to_the_prior() {
        let with_agreement = |q2_sign: f32| {
            let mut a = agent(true);
            a.slider.as_mut().expect("slider").agreement = true;
            a.q2.net = a.q1.net.clone();
            let last = a.q2.net.layers.last_mut().expect("layers");
            last.weight.iter_mut().for_each(|w| *w *= q2_sign);
            a
        };
        let probe = batch(64, 99);
        let (mut plain, mut agreed) = (agent(true), with_agreement(1.0));
        plain.slider_actor_step(&probe);
        agreed.slider_actor_step(&probe);
        assert_eq!(plain.actor.net, agreed.actor.net, "identical critics: Q₁'s step, bit for bit");
        // first moved off π_priori along Q₁, then the critics disagree everywhere
        let mut opposed = agent(true);
        for _ in 0..300 {
            opposed.slider_actor_step(&probe);
        }
        let prior = opposed.prior_actions(&probe.states, 64, &[]);
        let gap = |a: &mut FastAgent| {
            let moved = a.slider_actions(&probe.states, 5.0);
            moved.iter().zip(&prior).map(|(m, p)| (m - p).abs()).fold(0.0f32, f32::max)
        };
        let before = gap(&mut opposed);
        let negated = with_agreement(-1.0);
        opposed.slider.as_mut().expect("slider").agreement = true;
        opposed.q1.net = negated.q1.net.clone();
        opposed.q2.net = negated.q2.net.clone();
        for _ in 0..300 {
            opposed.slider_actor_step(&probe);
        }
        let after = gap(&mut opposed);
        assert!(
            before > 0.01 && after < 0.2 * before,
            "critics that disagree everywhere pull it back to π_priori: {before} → {after}"
        );
    }

    #[test]
    fn lambda_zero_is_the_prior_and_every_lambda_stays_within_its_radius_and_the_guard() {
        let mut a = agent(true);
        let probe = batch(256, 5);
        let prior = a.prior_actions(&probe.states, 256, &[]);
        assert_eq!(a.slider_actions(&probe.states, 0.0), prior, "λ = 0 is π_priori, bit for bit");
        let s = training(true);
        let moved = a.slider_actions(&probe.states, 3.0);
        assert!(moved.iter().zip(&prior).any(|(m, p)| m != p), "λ = 3 moves it");
        let mut held = [0usize; 2];
        for (i, (m, p)) in moved.iter().zip(&prior).enumerate() {
            assert!((m - p).abs() <= 0.3 + 1e-6, "row {i}: {m} vs π_priori's {p}, beyond ρ(3) = 0.3");
            match s.guard_at(&probe.states[i * N_FEATURES..(i + 1) * N_FEATURES]) {
                Guard::Low => {
                    held[0] += 1;
                    assert!(m <= p, "row {i} is guarded low: no more insulin than π_priori");
                }
                Guard::High => {
                    held[1] += 1;
                    assert!(m >= p, "row {i} is guarded high: no less insulin than π_priori");
                }
                Guard::Off => {}
            }
        }
        assert!(held[0] > 0 && held[1] > 0, "both guards held on some rows: {held:?}");
    }

    #[test]
    fn lambda_draws_cover_the_range_and_repeat() {
        let s = SliderTraining { seed: 7, ..training(true) };
        let draws: Vec<f64> = (0..4000).map(|i| s.lambda(2, i)).collect();
        assert!(draws.iter().all(|&l| l > 0.0 && l <= 5.0));
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        assert!((mean - 2.5).abs() < 0.1, "uniform on (0, 5]: mean {mean}");
        assert_eq!(s.lambda(2, 17), draws[17], "a counter, not a stream: the same draw again");
        assert_ne!(s.lambda(4, 17), draws[17], "another update, another draw");
        // the guard reads the raw CGM back from the normalised state
        let mut st = vec![0.0f32; N_FEATURES];
        st[0] = (95.0 - 150.0) / 40.0;
        st[1] = (95.0 - 150.0) / 40.0;
        assert_eq!(s.guard_at(&st), Guard::Low);
        st[0] = 0.4;
        st[1] = 0.0;
        assert_eq!(s.guard_at(&st), Guard::Off, "166 and rising, below the high guard");
        st[0] = 0.75;
        assert_eq!(s.guard_at(&st), Guard::High, "180 and rising");
    }
}

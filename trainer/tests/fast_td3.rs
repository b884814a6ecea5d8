//! The hand-written TD3+BC update against burn's autodiff reference: the same initial
//! weights, the same batches (sampled from a replay of real demonstrator data) and the same
//! target-policy noise, in π_priori mode and in tuning mode; and the hand-written update
//! gives the same bits on one and on two threads.
//!
//! Training in f32 amplifies rounding: burn started from its own weights perturbed by half
//! an ulp (6e-8 relative, at random) ends 200 updates about 6e-4 away from itself in
//! relative L2 on an AVX-512 CPU, 1.1e-3 on an AVX2 one (docs/decisions/0010-the-td3bc-engine.md).
//! No second implementation can be closer to burn than that, so the tests pin
//! the fast update to burn at 1e-4 where the rounding has not yet grown (every loss over
//! the first 100 updates), every weight tensor after 100 updates to 1e-4 or, where burn's
//! own spread has already passed that (1.8e-4 in tuning mode on the AVX2 CPU), to within
//! 3× that spread, and after 200 updates to within 3× burn's own distance from its
//! perturbed twin. A wrong term (a factor, a bias correction, a missing anchor) is off by
//! far more than 1e-4 within a few updates.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use trainer::learn::bench::{bench_replay, synthetic_batches, Engine};
use trainer::learn::replay::Batch;
use trainer::learn::td3bc::{Networks, Td3BcConfig};
use trainer::learn::PRIOR_ALPHA;

/// Updates compared at 1e-4.
const CLOSE: usize = 100;
/// Updates in all.
const UPDATES: usize = 200;

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-12)
}

/// The largest relative L2 distance ‖a − b‖ / ‖b‖ over the weight and bias tensors.
fn distance(a: &Networks, b: &Networks) -> f64 {
    let mut worst = 0.0f64;
    for (x, y) in [(&a.actor, &b.actor), (&a.q1, &b.q1), (&a.q2, &b.q2)] {
        for (l, m) in x.iter().zip(y) {
            for (p, q) in [(&l.weight, &m.weight), (&l.bias, &m.bias)] {
                let diff: f64 = p.iter().zip(q).map(|(u, v)| f64::from(u - v).powi(2)).sum();
                let norm: f64 = q.iter().map(|v| f64::from(*v).powi(2)).sum();
                worst = worst.max((diff / norm.max(1e-30)).sqrt());
            }
        }
    }
    worst
}

/// `nets` with every parameter scaled by 1 + u·6e-8, u uniform in [−1, 1] (seeded).
fn half_ulp_perturbed(nets: &Networks) -> Networks {
    let mut out = nets.clone();
    let mut k = 0x9e37_79b9_7f4a_7c15u64;
    for net in [&mut out.actor, &mut out.q1, &mut out.q2] {
        for layer in net.iter_mut() {
            for w in layer.weight.iter_mut().chain(layer.bias.iter_mut()) {
                k = k.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                let u = (k >> 40) as f64 / f64::from(1u32 << 24) * 2.0 - 1.0;
                *w *= 1.0 + (u * 6e-8) as f32;
            }
        }
    }
    out
}

/// `count` training-loop batches of the bench replay (real data), with their noise.
fn real_batches(config: &Td3BcConfig, count: usize, seed: u64) -> Vec<Batch> {
    let replay = bench_replay(config).expect("bench replay");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut b = replay.sample(config.batch_size, &mut rng);
            b.noise = config.target_noise(b.n, &mut rng);
            b
        })
        .collect()
}

/// How far the fast update may be from burn, given burn's distance `own` from its half-ulp
/// twin at the same update: 3× that spread, and never less than 1e-4.
fn spread_bound(own: f64) -> f64 {
    (3.0 * own).max(1e-4)
}

fn compare(start: &Networks, batches: &[Batch], tune: bool, q_weight: f64) {
    let config = Td3BcConfig::default();
    let mut fast = Engine::Fast.learner(config.clone(), start, tune);
    let mut burn = Engine::Burn.learner(config.clone(), start, tune);
    let mut twin = Engine::Burn.learner(config, &half_ulp_perturbed(start), tune);
    for (k, b) in batches.iter().enumerate() {
        let (lf, lb) = (fast.update(b, q_weight), burn.update(b, q_weight));
        twin.update(b, q_weight);
        assert_eq!(lf.actor.is_some(), lb.actor.is_some(), "update {k}: the actor steps on the same updates");
        if k < CLOSE {
            let pairs = [
                ("critic loss", Some(lf.critic), Some(lb.critic)),
                ("mean |Q|", Some(lf.mean_abs_q), Some(lb.mean_abs_q)),
                ("actor loss", lf.actor, lb.actor),
            ];
            for (what, f, r) in pairs {
                if let (Some(f), Some(r)) = (f, r) {
                    let d = relative(f64::from(f), f64::from(r));
                    assert!(d < 1e-4, "update {k}: {what} {f} (fast) vs {r} (burn), relative {d:e}");
                }
            }
        }
        if k + 1 == CLOSE {
            let d = distance(&fast.networks(), &burn.networks());
            let own = distance(&twin.networks(), &burn.networks());
            eprintln!("after {CLOSE} updates: fast vs burn {d:e}, burn vs its half-ulp twin {own:e}");
            assert!(
                d < spread_bound(own),
                "after {CLOSE} updates the weights are {d:e} apart (relative L2), burn's own rounding spread {own:e}"
            );
        }
    }
    let (nf, nb) = (fast.networks(), burn.networks());
    assert_ne!(nf, *start, "training moved the weights");
    let (d, own) = (distance(&nf, &nb), distance(&twin.networks(), &nb));
    eprintln!("after {UPDATES} updates: fast vs burn {d:e}, burn vs its half-ulp twin {own:e}");
    assert!(d <= spread_bound(own), "after {UPDATES} updates: fast vs burn {d:e}, burn's own rounding spread {own:e}");
}

#[test]
fn the_fast_update_matches_burn_in_prior_mode() {
    let config = Td3BcConfig::default();
    compare(&Networks::init(&config, 3), &real_batches(&config, UPDATES, 5), false, PRIOR_ALPHA);
}

#[test]
fn the_fast_update_matches_burn_in_tuning_mode() {
    // Tuning starts from trained networks: 300 π_priori updates stand in for them.
    let config = Td3BcConfig::default();
    let batches = real_batches(&config, 300 + UPDATES, 6);
    let mut prior = Engine::Fast.learner(config.clone(), &Networks::init(&config, 4), false);
    for b in &batches[..300] {
        prior.update(b, PRIOR_ALPHA);
    }
    compare(&prior.networks(), &batches[300..], true, 1.0);
}

#[test]
fn a_wrong_update_is_caught() {
    // The comparison has teeth: burn against itself with a different Q weight.
    let config = Td3BcConfig::default();
    let start = Networks::init(&config, 3);
    let batches = synthetic_batches(&config, 4, 1);
    let (mut a, mut b) =
        (Engine::Burn.learner(config.clone(), &start, false), Engine::Burn.learner(config, &start, false));
    for batch in &batches {
        a.update(batch, PRIOR_ALPHA);
        b.update(batch, PRIOR_ALPHA * 1.01);
    }
    assert!(distance(&a.networks(), &b.networks()) > 1e-4);
}

#[test]
fn the_fast_update_gives_the_same_bits_on_one_and_two_threads() {
    let config = Td3BcConfig::default();
    let start = Networks::init(&config, 8);
    let batches = synthetic_batches(&config, 40, 9);
    let run = |threads: usize, tune: bool| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| {
            let mut agent = Engine::Fast.learner(config.clone(), &start, tune);
            let losses: Vec<_> = batches.iter().map(|b| agent.update(b, 2.5)).collect();
            (losses, agent.networks())
        })
    };
    for tune in [false, true] {
        let (one, two) = (run(1, tune), run(2, tune));
        assert_eq!(one.0, two.0, "losses");
        assert!(one.1 == two.1, "weights differ between 1 and 2 threads");
    }
}

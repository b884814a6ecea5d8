//! n-step targets (SPEC §5: n = 10, γ = 0.999), cut at episode ends. For each transition t
//! the return Σ_{k<m} γ^k r_{t+k} runs until n steps, the episode's termination or its
//! truncation (bootstrap from the last next state), whichever is first.
//!
//! A termination (BG < 10 or > 1000 mg/dL) is an absorbing state whose every later step
//! costs the worst reward of the data, r_min (for the Magni reward, about the terminal
//! step's own: the CGM's floor of 39 mg/dL): the return adds γ^m·r_min·H with
//! H = 1/(1 − γ) (for γ = 1, the 4,800 steps of a 10-day episode), and nothing is
//! bootstrapped. Using the data's worst reward rather than the terminal row's own keeps a
//! learned reward (labels in [−1, 1], possibly noisy or negated at the fatal step) from
//! ever paying for dying. SPEC §5's "terminal:
//! no bootstrap" alone makes dying the best outcome when every reward is negative (the
//! Magni reward always is): the critic learns that a trajectory into a fatal low costs a few
//! steps' risk where living costs risk/(1 − γ), and π_priori learns to kill — child#004's
//! curve diverged to failing every episode that way
//! (docs/decisions/0011-the-critics-target-at-a-termination.md). The tail is the
//! evaluation's own rule, "an episode that terminates early counts its remaining steps at
//! the terminal step's risk, so failing is never rewarded" (SPEC §3), in discounted form.

/// Steps the absorbing tail of a termination counts without discounting (γ = 1): one
/// 10-day episode.
pub const UNDISCOUNTED_TERMINAL_STEPS: f64 = 4800.0;

/// H of the absorbing tail: Σ_{j≥0} γ^j = 1/(1 − γ), or [`UNDISCOUNTED_TERMINAL_STEPS`]
/// for γ = 1.
pub fn terminal_horizon(gamma: f64) -> f64 {
    if gamma < 1.0 {
        1.0 / (1.0 - gamma)
    } else {
        UNDISCOUNTED_TERMINAL_STEPS
    }
}

/// The n-step view of one transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NStep {
    /// Σ_{k<m} γ^k r_{t+k}, plus the absorbing tail γ^m·r_min·H when the episode terminated
    /// within the m steps.
    pub discounted_return: f32,
    /// Row whose `next_state` is bootstrapped from.
    pub bootstrap_row: usize,
    /// γ^m, or 0 when the episode terminated within the m steps (no bootstrap).
    pub bootstrap_discount: f32,
    /// Steps summed.
    pub steps: usize,
}

/// n-step targets for rows in episode order (rows of one episode are consecutive; the last
/// row of each episode is terminated or truncated, as the writers guarantee), with
/// `absorbing` the reward of every step after a termination (the data's worst).
pub fn n_step(
    rewards: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    n: usize,
    gamma: f64,
    absorbing: f32,
) -> Vec<NStep> {
    assert!(n >= 1);
    let len = rewards.len();
    let horizon = terminal_horizon(gamma);
    (0..len)
        .map(|t| {
            let mut ret = 0.0f64;
            let mut discount = 1.0f64;
            let mut k = 0;
            loop {
                let i = t + k;
                ret += discount * f64::from(rewards[i]);
                discount *= gamma;
                k += 1;
                if terminated[i] {
                    // the absorbing state: the worst reward at every later step
                    ret += discount * f64::from(absorbing) * horizon;
                    return NStep {
                        discounted_return: ret as f32,
                        bootstrap_row: i,
                        bootstrap_discount: 0.0,
                        steps: k,
                    };
                }
                if truncated[i] || k == n || i + 1 == len {
                    return NStep {
                        discounted_return: ret as f32,
                        bootstrap_row: i,
                        bootstrap_discount: discount as f32,
                        steps: k,
                    };
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_built_trajectory_with_a_terminal_and_a_truncation() {
        // Episode A: rows 0..=3, terminated at 3. Episode B: rows 4..=6, truncated at 6.
        let r = [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0];
        let term = [false, false, false, true, false, false, false];
        let trunc = [false, false, false, false, false, false, true];
        let g = 0.5;
        let h = terminal_horizon(g);
        assert_eq!(h, 2.0);
        // the absorbing reward 4 (the test's rewards are positive costs; any value will do)
        let v = n_step(&r, &term, &trunc, 2, g, 4.0);
        // row 0: 1 + 0.5·2, bootstrap from row 1's next state with 0.25
        assert_eq!(v[0], NStep { discounted_return: 2.0, bootstrap_row: 1, bootstrap_discount: 0.25, steps: 2 });
        // row 2: 3 + 0.5·4, terminal inside: no bootstrap, the absorbing tail 0.25·4·H
        assert_eq!(
            v[2],
            NStep { discounted_return: 5.0 + 0.25 * 4.0 * 2.0, bootstrap_row: 3, bootstrap_discount: 0.0, steps: 2 }
        );
        // row 3: the terminal itself, and its tail 0.5·4·H
        assert_eq!(
            v[3],
            NStep { discounted_return: 4.0 + 0.5 * 4.0 * 2.0, bootstrap_row: 3, bootstrap_discount: 0.0, steps: 1 }
        );
        // row 5: 20 + 0.5·30, truncated at 6: bootstrap from row 6 with 0.25
        assert_eq!(v[5], NStep { discounted_return: 35.0, bootstrap_row: 6, bootstrap_discount: 0.25, steps: 2 });
        // row 6: truncated itself: one step, bootstrap 0.5
        assert_eq!(v[6], NStep { discounted_return: 30.0, bootstrap_row: 6, bootstrap_discount: 0.5, steps: 1 });
        // the episode boundary is never crossed: row 3 (A's end) never reaches into B
        let v10 = n_step(&r, &term, &trunc, 10, g, 4.0);
        assert_eq!(v10[0].steps, 4);
        assert_eq!(v10[0].discounted_return, 1.0 + 0.5 * 2.0 + 0.25 * 3.0 + 0.125 * 4.0 + 0.0625 * 4.0 * 2.0);
        assert_eq!(v10[4].bootstrap_row, 6);
    }

    #[test]
    fn dying_never_beats_living_at_a_cost() {
        // Every step costs 1 (the worst reward); a trajectory that terminates is worth no
        // more than one that goes on: the absorbing tail makes them equal.
        let g = 0.9;
        let alive = n_step(&[-1.0; 5], &[false; 5], &[false, false, false, false, true], 2, g, -1.0);
        let dead = n_step(&[-1.0, -1.0], &[false, true], &[false, false], 2, g, -1.0);
        let h = terminal_horizon(g);
        let value_alive = f64::from(alive[0].discounted_return) + f64::from(alive[0].bootstrap_discount) * (-h);
        let value_dead = f64::from(dead[0].discounted_return);
        assert!((value_alive - value_dead).abs() < 1e-5, "{value_alive} vs {value_dead}");
        assert!((terminal_horizon(0.999) - 1000.0).abs() < 1e-6);
        assert_eq!(terminal_horizon(1.0), UNDISCOUNTED_TERMINAL_STEPS);
    }
}

//! n-step targets (SPEC §5: n = 10, γ = 0.999), cut at episode ends. For each transition t
//! the return Σ_{k<m} γ^k r_{t+k} runs until n steps, the episode's termination (no
//! bootstrap) or its truncation (bootstrap from the last next state), whichever is first.

/// The n-step view of one transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NStep {
    /// Σ_{k<m} γ^k r_{t+k}.
    pub discounted_return: f32,
    /// Row whose `next_state` is bootstrapped from.
    pub bootstrap_row: usize,
    /// γ^m, or 0 when the episode terminated within the m steps (no bootstrap).
    pub bootstrap_discount: f32,
    /// Steps summed.
    pub steps: usize,
}

/// n-step targets for rows in episode order (rows of one episode are consecutive; the last
/// row of each episode is terminated or truncated, as the writers guarantee).
pub fn n_step(rewards: &[f32], terminated: &[bool], truncated: &[bool], n: usize, gamma: f64) -> Vec<NStep> {
    assert!(n >= 1);
    let len = rewards.len();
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
        let v = n_step(&r, &term, &trunc, 2, g);
        // row 0: 1 + 0.5·2, bootstrap from row 1's next state with 0.25
        assert_eq!(v[0], NStep { discounted_return: 2.0, bootstrap_row: 1, bootstrap_discount: 0.25, steps: 2 });
        // row 2: 3 + 0.5·4, terminal inside: no bootstrap
        assert_eq!(v[2], NStep { discounted_return: 5.0, bootstrap_row: 3, bootstrap_discount: 0.0, steps: 2 });
        // row 3: the terminal itself
        assert_eq!(v[3], NStep { discounted_return: 4.0, bootstrap_row: 3, bootstrap_discount: 0.0, steps: 1 });
        // row 5: 20 + 0.5·30, truncated at 6: bootstrap from row 6 with 0.25
        assert_eq!(v[5], NStep { discounted_return: 35.0, bootstrap_row: 6, bootstrap_discount: 0.25, steps: 2 });
        // row 6: truncated itself: one step, bootstrap 0.5
        assert_eq!(v[6], NStep { discounted_return: 30.0, bootstrap_row: 6, bootstrap_discount: 0.5, steps: 1 });
        // the episode boundary is never crossed: row 3 (A's end) never reaches into B
        let v10 = n_step(&r, &term, &trunc, 10, g);
        assert_eq!(v10[0].steps, 4);
        assert_eq!(v10[0].discounted_return, 1.0 + 0.5 * 2.0 + 0.25 * 3.0 + 0.125 * 4.0);
        assert_eq!(v10[4].bootstrap_row, 6);
    }
}

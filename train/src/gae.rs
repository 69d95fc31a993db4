//! Generalised advantage estimation over a time-major rollout.

/// GAE(γ, λ) for a rollout stored time-major (`index = t · num_envs + env`).
///
/// - `next_values[i]` is V(s_{t+1}) of step `i`'s next state: the value of the real last
///   observation when the episode was *truncated* there (bootstrapping, since the MDP goes on),
///   ignored when it *terminated*: the next state is then the absorbing state, of value
///   `terminal_value` (0 in the usual convention; see [`crate::Absorbing`]).
/// - `ended[i]`: the episode ended at step `i` (terminated or truncated), so no advantage flows
///   back across it from the next episode.
///
/// Writes advantages and returns (`advantage + value`).
#[allow(clippy::too_many_arguments)]
pub fn compute_gae(
    num_envs: usize,
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    ended: &[bool],
    terminal_value: f32,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = rewards.len();
    debug_assert!(num_envs > 0 && n.is_multiple_of(num_envs));
    let steps = n / num_envs;
    for e in 0..num_envs {
        let mut last = 0.0f32;
        for t in (0..steps).rev() {
            let i = t * num_envs + e;
            let nv = if terminated[i] {
                terminal_value
            } else {
                next_values[i]
            };
            let delta = rewards[i] + gamma * nv - values[i];
            let carry = if ended[i] { 0.0 } else { last };
            last = delta + gamma * lambda * carry;
            advantages[i] = last;
            returns[i] = last + values[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_hand_computed_example() {
        // One env, four steps, γ = 0.5, λ = 0.5 (so γλ = 0.25):
        // t=0 r=1 v=1, t=1 r=0 v=2 truncated with V(final)=4, t=2 r=2 v=1 terminated,
        // t=3 r=1 v=0, rollout cut with V(s_4)=2.
        let gae = |terminal_value: f32| {
            let mut adv = [0.0; 4];
            let mut ret = [0.0; 4];
            compute_gae(
                1,
                &[1.0, 0.0, 2.0, 1.0],
                &[1.0, 2.0, 1.0, 0.0],
                &[2.0, 4.0, 123.0, 2.0],
                &[false, false, true, false],
                &[false, true, true, false],
                terminal_value,
                0.5,
                0.5,
                &mut adv,
                &mut ret,
            );
            (adv, ret)
        };
        // δ3 = 1 + 0.5·2 − 0 = 2           A3 = 2
        // δ2 = 2 + 0 − 1 = 1 (terminal)    A2 = 1 (episode ends: no carry)
        // δ1 = 0 + 0.5·4 − 2 = 0 (trunc.)  A1 = 0 (no carry across the end)
        // δ0 = 1 + 0.5·2 − 1 = 1           A0 = 1 + 0.25·0 = 1
        let (adv, ret) = gae(0.0);
        assert_eq!(adv, [1.0, 0.0, 1.0, 2.0]);
        assert_eq!(ret, [2.0, 2.0, 2.0, 2.0]);
        // An absorbing state worth 10 after the termination, not the next_values entry
        // (123): δ2 = 2 + 0.5·10 − 1 = 6, and nothing else moves.
        assert_eq!(gae(10.0).0, [1.0, 0.0, 6.0, 2.0]);
    }

    #[test]
    fn carries_within_an_episode_and_separates_envs() {
        // Two envs interleaved; env 0 never ends, env 1 terminates at t=0.
        let rewards = [1.0, 5.0, 1.0, 0.0];
        let values = [0.0, 0.0, 0.0, 0.0];
        let next_values = [0.0, 0.0, 0.0, 0.0];
        let terminated = [false, true, false, false];
        let ended = [false, true, false, false];
        let mut adv = [0.0; 4];
        let mut ret = [0.0; 4];
        compute_gae(
            2,
            &rewards,
            &values,
            &next_values,
            &terminated,
            &ended,
            0.0,
            0.9,
            1.0,
            &mut adv,
            &mut ret,
        );
        assert!((adv[0] - (1.0 + 0.9 * 1.0)).abs() < 1e-6);
        assert_eq!(adv[1], 5.0);
        assert_eq!(adv[2], 1.0);
        assert_eq!(adv[3], 0.0);
    }
}

//! Hyperparameters ([`RewardConfig`]) and the reward methods ([`Method`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Result, RewardError};

/// Which reward a [`crate::RewardModel`] learns and returns.
///
/// Names (serde, [`FromStr`], [`Method::name`]) are kebab-case; snake_case spellings
/// (`mt_airl`, `disc_only`, ...) are accepted on input too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum Method {
    /// The paper's method: `d(s,a) + λ [p(s) − p(s')]`, demo-conditioned multi-task
    /// discriminator plus proximity with relabelling.
    #[default]
    #[serde(rename = "mpg")]
    Mpg,
    /// GAIL with the multi-task demos as extra negatives; reward `−ln(1 − D(s,a))`.
    #[serde(rename = "gail")]
    Gail,
    /// Demo-conditioned AIRL-style discriminator trained like MPG's; reward is the logit
    /// `ln d − ln(1 − d)` (the `f` term: the policy's `log π` is not passed to `score`).
    #[serde(rename = "mt-airl", alias = "mt_airl")]
    MtAirl,
    /// DVD: the multi-task discriminator trained on demos only during `pretrain`, then frozen;
    /// reward `d(s,a)`.
    #[serde(rename = "dvd")]
    Dvd,
    /// GoalPro: an ensemble of proximity regressors to `γ^(T−t)` on the target demos (policy
    /// states to 0); reward `p(s') − p(s) − c·std(s')`.
    #[serde(rename = "goalpro")]
    GoalPro,
    /// SQIL labels: 1 for a transition found in the target demos, 0 otherwise.
    #[serde(rename = "sqil")]
    Sqil,
    /// Ablation: the discriminator term alone, `d(s,a)`.
    #[serde(rename = "disc-only", alias = "disc_only")]
    DiscOnly,
    /// Ablation: the proximity term alone, `λ [p(s) − p(s')]` (no relabelling: there is no
    /// discriminator).
    #[serde(rename = "prox-only", alias = "prox_only")]
    ProxOnly,
    /// Ablation: MPG without the multi-task pool (target demos and policy samples only).
    #[serde(rename = "no-multitask", alias = "no_multitask")]
    NoMultitask,
    /// The paper's appendix analysis "GAIL + Proximity": GAIL's discriminator (plain, its
    /// gradient penalty) and reward `−ln(1 − D(s,a))`, trained without the multi-task data,
    /// plus MPG's proximity term `λ [p(s) − p(s')]` with relabelling by `D`.
    #[serde(rename = "gail-prox", alias = "gail_prox")]
    GailProx,
}

impl Method {
    /// Every method, in the paper's order.
    pub const ALL: [Method; 10] = [
        Method::Mpg,
        Method::Gail,
        Method::MtAirl,
        Method::Dvd,
        Method::GoalPro,
        Method::Sqil,
        Method::DiscOnly,
        Method::ProxOnly,
        Method::NoMultitask,
        Method::GailProx,
    ];

    /// The canonical (kebab-case) name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Mpg => "mpg",
            Method::Gail => "gail",
            Method::MtAirl => "mt-airl",
            Method::Dvd => "dvd",
            Method::GoalPro => "goalpro",
            Method::Sqil => "sqil",
            Method::DiscOnly => "disc-only",
            Method::ProxOnly => "prox-only",
            Method::NoMultitask => "no-multitask",
            Method::GailProx => "gail-prox",
        }
    }

    /// Whether the method has a discriminator (demo-conditioned or plain).
    pub fn has_discriminator(self) -> bool {
        !matches!(self, Method::GoalPro | Method::Sqil | Method::ProxOnly)
    }

    /// Whether the discriminator is conditioned on a demo (all but GAIL's).
    pub fn conditioned(self) -> bool {
        self.has_discriminator() && !matches!(self, Method::Gail | Method::GailProx)
    }

    /// Whether the method has the Lagrangian proximity function `p(s)`.
    pub fn has_proximity(self) -> bool {
        matches!(
            self,
            Method::Mpg | Method::ProxOnly | Method::NoMultitask | Method::GailProx
        )
    }

    /// Whether the multi-task pool is used at all.
    pub fn uses_pool(self) -> bool {
        !matches!(
            self,
            Method::NoMultitask | Method::GoalPro | Method::GailProx
        )
    }

    /// Whether `update` trains anything.
    pub fn trains_online(self) -> bool {
        !matches!(self, Method::Dvd | Method::Sqil)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = RewardError;
    fn from_str(s: &str) -> Result<Self> {
        let norm = s.trim().to_ascii_lowercase().replace('_', "-");
        Method::ALL
            .into_iter()
            .find(|m| m.name() == norm)
            .ok_or_else(|| RewardError::UnknownMethod(s.to_string()))
    }
}

/// Every hyperparameter of the reward, with the paper's defaults (appendix C and D; the
/// Maze2D/Block Stacking column where they differ: `c_thresh` = 0.9, FactorWorld uses 0.8).
///
/// Parses from JSON with unknown fields rejected; missing fields take their defaults:
/// ```
/// let c = mpg_reward::RewardConfig::from_json(r#"{"method": "gail", "lambda": 50}"#).unwrap();
/// assert_eq!(c.method, mpg_reward::Method::Gail);
/// assert_eq!(c.zeta, 0.001);
/// assert!(mpg_reward::RewardConfig::from_json(r#"{"lamda": 1}"#).is_err());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// The reward method.
    pub method: Method,
    /// Weight λ of the proximity improvement in the reward (100).
    pub lambda: f32,
    /// Temporal-consistency multiplier α of Eq. 3 (100).
    pub alpha: f32,
    /// Expert-anchor multiplier β of Eq. 3 (5).
    pub beta: f32,
    /// Cost ζ of one timestep in Eq. 3 (0.001).
    pub zeta: f32,
    /// Slack of the expert anchor, in units of ζ (0.5): the anchor term of Eq. 3 is
    /// `β·mean (p(e) − slack·ζ)⁺`, i.e. an expert state counts as anchored once it is within
    /// half a step of 0. With `0` this is the paper's `β·mean |p(e)|` (`p ≥ 0`).
    ///
    /// Why: a sigmoid never reaches 0, so the exact anchor pushes expert logits towards −∞
    /// for as long as it trains and drags the states the network cannot yet tell apart from
    /// them along, where `σ'(z) ≈ p` leaves their ordering to noise. With the slack the
    /// anchor stops pulling at `slack·ζ`: on the grid corners test the learned proximity's
    /// Spearman ρ against the exact LP went 0.83 → 0.91 (slack 0 → 0.5).
    pub expert_slack: f32,
    /// Relabel a policy state as expert when `d(s,a)` exceeds this (0.9).
    pub c_thresh: f32,
    /// Adam learning rate of the reward networks (1e-3).
    pub lr: f64,
    /// Minibatch size of every reward-network step (128).
    pub batch_size: usize,
    /// Width of the MLPs' two hidden layers (256).
    pub hidden: usize,
    /// Hidden size of the demo-encoder LSTM (128).
    pub lstm_hidden: usize,
    /// Layers of the demo-encoder LSTM (2).
    pub lstm_layers: usize,
    /// Steps each demo is resampled to before the LSTM reads it (50): evenly spaced steps,
    /// first and last included, i.e. a stride of about `len / demo_len` for long demos (short
    /// demos repeat steps).
    pub demo_len: usize,
    /// Distinct demos encoded per discriminator step (8); the batch's (s,a) rows share them,
    /// which is what keeps the LSTM affordable.
    pub demos_per_step: usize,
    /// Most target demos whose discriminator outputs are averaged when scoring (16).
    pub score_demos: usize,
    /// Capacity of the policy-transition buffers (100 000).
    pub buffer_capacity: usize,
    /// Fraction of the discriminator's negatives taken from policy samples once there are
    /// some (0.5); the rest are other-task demos.
    pub policy_negative_fraction: f32,
    /// Condition the demo-conditioned discriminator's policy negatives on target-task demos
    /// only (false: on any task's demo, as Eq. 2's `τ ∼ D`). The policy acts in the target
    /// task, so a policy row beside another task's demo is told apart by the scene alone and
    /// teaches `d(τ_target, ·)` nothing; with this on, every policy negative trains the
    /// target-conditioned output that the reward reads.
    pub policy_negatives_on_target: bool,
    /// Weight of a gradient penalty on the discriminator, `(‖∇ₓ logit‖ − 1)²` at
    /// interpolates of each positive row and its paired negative; it keeps the
    /// discriminator smooth in (s, a), so its reward varies gradually off the demos.
    /// `null` (the default) takes the method's own value, see
    /// [`RewardConfig::grad_penalty_weight`]; a number sets it for any method (0: off).
    pub grad_penalty: Option<f32>,
    /// GoalPro: ensemble size (5).
    pub goalpro_ensemble: usize,
    /// GoalPro: discount γ of the proximity labels `γ^(T−t)` (0.95).
    pub goalpro_gamma: f32,
    /// GoalPro: weight of the ensemble's standard deviation in the reward (0.01).
    pub goalpro_std_coef: f32,
    /// How the reward networks scale observations (`data`).
    pub obs_norm: ObsScaling,
    /// With `obs_norm: data`, divide each dimension by `sqrt(sd² + obs_std_floor²)` (in
    /// observation units) instead of its standard deviation alone, so that a dimension that
    /// barely moves in the demos (a resting block's orientation) is not blown up into a
    /// feature the discriminator can tell demos from policy by (0).
    pub obs_std_floor: f32,
    /// The proximity's output bound (`sigmoid`, the paper's).
    pub prox_head: ProxHead,
    /// Relabel the newly observed states (`d(s,a) > c_thresh` → expert) with the
    /// discriminator from before this update's steps (false: with the one just trained, as
    /// Algorithm 1 orders it). The discriminator's steps train on those very states as
    /// negatives, so after them it rarely scores one above the threshold; before them it
    /// reads each state as the reward that labelled its rollout did.
    pub relabel_before_update: bool,
    /// Rate of dual ascent on α (0, the default: α stays fixed, as in the paper). Above 0,
    /// each proximity step multiplies α by `exp(rate · clip(v/ε − 1, −1, 1))`, with `v` the
    /// step's mean violation `mean (p(s) − p(s') − ζ)⁺` and `ε` =
    /// `prox_dual_tolerance · ζ`: α grows while the constraint is broken by more than the
    /// tolerance and shrinks while it holds with room, as a Lagrange multiplier does
    /// (quasimetric RL's local constraint). α starts at `alpha` and, like the optimiser's
    /// moments, starts there again when a checkpoint is loaded.
    pub prox_dual_rate: f32,
    /// The mean violation dual ascent aims at, in units of ζ (0.1).
    pub prox_dual_tolerance: f32,
}

/// How the proximity network's output `z` is bounded to `p ∈ [0, 1]`.
///
/// The paper bounds `p` with a sigmoid. Every gradient of Eq. 3 then reaches the network
/// scaled by `σ'(z) = p(1 − p)`, which is ≈ `p` on the many states the objective wants
/// near 0: measured on Maze2D, the proximity falls to `p` ≈ 1e-6 on every policy state
/// within ten online iterations and cannot climb back (docs/RESULTS.md). The exact
/// solution of Eq. 3 (the LP of [`crate::oracle`]) is piecewise linear, with whole regions
/// at exactly 0 and 1, which a sigmoid reaches only at infinite logits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProxHead {
    /// `p = σ(z)` (the paper).
    #[default]
    Sigmoid,
    /// `p = clamp(z, 0, 1)`, with Eq. 3's gradient passed straight through wherever it
    /// leads back into [0, 1] (a state below 0 that the objective wants higher still rises,
    /// one above 1 that it wants lower still falls) and cut where it would push further
    /// out: no region of the map can fall asleep at `p` ≈ 0. Measured (docs/RESULTS.md):
    /// keeps the Maze2D proximity alive and scores better there, worse on DoorLock.
    Clamp,
}

impl ProxHead {
    /// `p` of one output `z`.
    #[inline]
    pub fn apply(self, z: f32) -> f32 {
        match self {
            ProxHead::Sigmoid => crate::fast::sigmoid(z),
            ProxHead::Clamp => z.clamp(0.0, 1.0),
        }
    }
}

/// How the reward networks scale observations before they read them.
///
/// The bounds of an observation space are often far wider than what the demos visit (a
/// maze's velocity bound, a box around the whole workspace), which leaves the networks
/// nearly constant functions of the state at initialisation: the proximity then collapses
/// to `p ≡ 0` under its expert anchor before it separates anything (measured on Maze2D:
/// `p` ≈ 1e-4 on target and pool states alike after 50 pretraining steps with `bounds`,
/// 0.0006 vs 0.55 with `data`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObsScaling {
    /// Z-score each dimension by the mean and standard deviation of the demos the model is
    /// built from (the target demos, and the pool where the method uses it); dimensions that
    /// are constant in the demos fall back to `bounds`. The statistics are a function of the
    /// demos, which checkpoints carry, so a loaded model scales exactly as the saved one.
    #[default]
    Data,
    /// Map the observation space's box to `[-1, 1]` per dimension.
    Bounds,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            method: Method::Mpg,
            lambda: 100.0,
            alpha: 100.0,
            beta: 5.0,
            zeta: 0.001,
            expert_slack: 0.5,
            c_thresh: 0.9,
            lr: 1e-3,
            batch_size: 128,
            hidden: 256,
            lstm_hidden: 128,
            lstm_layers: 2,
            demo_len: 50,
            demos_per_step: 8,
            score_demos: 16,
            buffer_capacity: 100_000,
            policy_negative_fraction: 0.5,
            policy_negatives_on_target: false,
            grad_penalty: None,
            goalpro_ensemble: 5,
            goalpro_gamma: 0.95,
            goalpro_std_coef: 0.01,
            obs_norm: ObsScaling::Data,
            obs_std_floor: 0.0,
            prox_head: ProxHead::Sigmoid,
            relabel_before_update: false,
            prox_dual_rate: 0.0,
            prox_dual_tolerance: 0.1,
        }
    }
}

impl RewardConfig {
    /// The discriminator's gradient-penalty weight: `grad_penalty` when set, else the
    /// method's. GAIL's is 10: the paper's GAIL baseline is the robot-learning code base's,
    /// run with its "default hyperparameters unless otherwise specified" (appendix), and that
    /// GAIL's `gail_grad_penalty_coeff` defaults to 10. The paper describes its own
    /// discriminators (MPG and its ablations, MT-AIRL, DVD) without one: 0.
    pub fn grad_penalty_weight(&self) -> f32 {
        self.grad_penalty.unwrap_or(match self.method {
            Method::Gail | Method::GailProx => 10.0,
            _ => 0.0,
        })
    }

    /// Parse from JSON (unknown fields are an error) and validate.
    pub fn from_json(json: &str) -> Result<Self> {
        let c: RewardConfig = mpg_envs::json::from_object_str(json)
            .map_err(|e| RewardError::InvalidConfig(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// As [`RewardConfig::from_json`], from an already parsed JSON value (an object).
    pub fn from_value(value: serde_json::Value) -> Result<Self> {
        let c: RewardConfig = mpg_envs::json::from_object_value(value)
            .map_err(|e| RewardError::InvalidConfig(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// The config as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Check every value's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(RewardError::InvalidConfig(m));
        let finite = [
            ("lambda", self.lambda),
            ("alpha", self.alpha),
            ("beta", self.beta),
            ("zeta", self.zeta),
            ("expert_slack", self.expert_slack),
            ("grad_penalty", self.grad_penalty_weight()),
            ("c_thresh", self.c_thresh),
            ("policy_negative_fraction", self.policy_negative_fraction),
            ("goalpro_gamma", self.goalpro_gamma),
            ("goalpro_std_coef", self.goalpro_std_coef),
            ("prox_dual_rate", self.prox_dual_rate),
            ("prox_dual_tolerance", self.prox_dual_tolerance),
        ];
        for (n, v) in finite {
            if !v.is_finite() {
                return bad(format!("{n} must be finite, got {v}"));
            }
        }
        if !(self.obs_std_floor.is_finite() && self.obs_std_floor >= 0.0) {
            return bad(format!(
                "obs_std_floor must be finite and >= 0, got {}",
                self.obs_std_floor
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be positive, got {}", self.lr));
        }
        if self.alpha < 0.0
            || self.beta < 0.0
            || self.zeta < 0.0
            || self.expert_slack < 0.0
            || self.grad_penalty_weight() < 0.0
        {
            return bad(
                "alpha, beta, zeta, expert_slack and grad_penalty must be non-negative".into(),
            );
        }
        if self.prox_dual_rate < 0.0 || self.prox_dual_rate > 1.0 {
            return bad(format!(
                "prox_dual_rate must lie in [0, 1], got {}",
                self.prox_dual_rate
            ));
        }
        if self.prox_dual_rate > 0.0 && !(self.prox_dual_tolerance > 0.0 && self.zeta > 0.0) {
            return bad(
                "dual ascent (prox_dual_rate > 0) needs prox_dual_tolerance > 0 and zeta > 0"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.c_thresh)
            || !(0.0..=1.0).contains(&self.policy_negative_fraction)
        {
            return bad("c_thresh and policy_negative_fraction must lie in [0, 1]".into());
        }
        if !(self.goalpro_gamma > 0.0 && self.goalpro_gamma <= 1.0) {
            return bad("goalpro_gamma must lie in (0, 1]".into());
        }
        let sizes = [
            ("batch_size", self.batch_size, 2, 1 << 20),
            ("hidden", self.hidden, 1, 1 << 14),
            ("lstm_hidden", self.lstm_hidden, 1, 1 << 13),
            ("lstm_layers", self.lstm_layers, 1, 8),
            ("demo_len", self.demo_len, 1, 1 << 14),
            ("demos_per_step", self.demos_per_step, 1, 1 << 12),
            ("score_demos", self.score_demos, 1, 1 << 12),
            ("buffer_capacity", self.buffer_capacity, 1, 1 << 28),
            ("goalpro_ensemble", self.goalpro_ensemble, 1, 64),
        ];
        for (n, v, lo, hi) in sizes {
            if v < lo || v > hi {
                return bad(format!("{n} must lie in {lo}..={hi}, got {v}"));
            }
        }
        Ok(())
    }
}

/// The most gradient steps one `pretrain` or `update` call of a front door may ask for.
///
/// A single call holds the model for its whole run, so an unbounded count is a way to hang a
/// server or a C program; longer training is several calls.
pub const MAX_TRAIN_STEPS: usize = 100_000;

/// The one rule every front door (C, Python, HTTP) applies to the step count of a
/// `pretrain` or `update` request: within `1..=MAX_TRAIN_STEPS`. A 0-step call would do
/// nothing and report success, so it is refused as the mistake it almost always is.
///
/// ```
/// assert!(mpg_reward::check_train_steps(10).is_ok());
/// assert!(mpg_reward::check_train_steps(0).is_err());
/// assert!(mpg_reward::check_train_steps(mpg_reward::MAX_TRAIN_STEPS + 1).is_err());
/// ```
pub fn check_train_steps(steps: usize) -> Result<usize> {
    if steps == 0 || steps > MAX_TRAIN_STEPS {
        return Err(RewardError::InvalidValue(format!(
            "steps must be within 1..={MAX_TRAIN_STEPS}, got {steps}"
        )));
    }
    Ok(steps)
}

/// The rule for an `update` with separate discriminator and proximity step counts
/// ([`crate::RewardModel::update_steps`]): each within `0..=MAX_TRAIN_STEPS`, not both 0.
///
/// ```
/// assert!(mpg_reward::check_update_steps(10, 40).is_ok());
/// assert!(mpg_reward::check_update_steps(0, 40).is_ok());
/// assert!(mpg_reward::check_update_steps(0, 0).is_err());
/// assert!(mpg_reward::check_update_steps(10, mpg_reward::MAX_TRAIN_STEPS + 1).is_err());
/// ```
pub fn check_update_steps(disc_steps: usize, prox_steps: usize) -> Result<(usize, usize)> {
    if disc_steps == 0 && prox_steps == 0 {
        return Err(RewardError::InvalidValue(
            "an update needs at least one discriminator or proximity step, got 0 and 0".into(),
        ));
    }
    for (name, n) in [("discriminator", disc_steps), ("proximity", prox_steps)] {
        if n > MAX_TRAIN_STEPS {
            return Err(RewardError::InvalidValue(format!(
                "{name} steps must be within 0..={MAX_TRAIN_STEPS}, got {n}"
            )));
        }
    }
    Ok((disc_steps, prox_steps))
}

/// The step counts of an `update` request that may name the proximity's apart: without
/// `prox_steps`, both networks take `steps` ([`check_train_steps`]); with it, `steps` is the
/// discriminator's ([`check_update_steps`]). The rule of the HTTP and Python doors.
///
/// ```
/// assert_eq!(mpg_reward::update_step_counts(10, None).unwrap(), (10, 10));
/// assert_eq!(mpg_reward::update_step_counts(0, Some(40)).unwrap(), (0, 40));
/// assert!(mpg_reward::update_step_counts(0, None).is_err());
/// ```
pub fn update_step_counts(steps: usize, prox_steps: Option<usize>) -> Result<(usize, usize)> {
    match prox_steps {
        None => check_train_steps(steps).map(|n| (n, n)),
        Some(p) => check_update_steps(steps, p),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
            let j = serde_json::to_string(&m).unwrap();
            assert_eq!(j, format!("\"{}\"", m.name()));
            assert_eq!(serde_json::from_str::<Method>(&j).unwrap(), m);
        }
        assert_eq!("mt_airl".parse::<Method>().unwrap(), Method::MtAirl);
        assert_eq!(
            serde_json::from_str::<Method>("\"no_multitask\"").unwrap(),
            Method::NoMultitask
        );
        assert!(matches!(
            "pemirl".parse::<Method>(),
            Err(RewardError::UnknownMethod(_))
        ));
    }

    #[test]
    fn the_gradient_penalty_defaults_per_method_and_can_be_set() {
        let w = |json: &str| RewardConfig::from_json(json).unwrap().grad_penalty_weight();
        assert_eq!(w(r#"{"method": "gail"}"#), 10.0);
        assert_eq!(w(r#"{"method": "gail", "grad_penalty": null}"#), 10.0);
        assert_eq!(w(r#"{"method": "gail", "grad_penalty": 0}"#), 0.0);
        for m in Method::ALL
            .into_iter()
            .filter(|&m| !matches!(m, Method::Gail | Method::GailProx))
        {
            let c = RewardConfig {
                method: m,
                ..Default::default()
            };
            assert_eq!(c.grad_penalty_weight(), 0.0, "{m}");
        }
        assert_eq!(w(r#"{"method": "mpg", "grad_penalty": 2.5}"#), 2.5);
        assert!(RewardConfig::from_json(r#"{"grad_penalty": -1}"#).is_err());
        let nan = RewardConfig {
            grad_penalty: Some(f32::NAN),
            ..Default::default()
        };
        assert!(nan.validate().is_err());
    }

    #[test]
    fn config_defaults_and_validation() {
        let c = RewardConfig::from_json("{}").unwrap();
        assert_eq!(c, RewardConfig::default());
        assert_eq!((c.alpha, c.beta, c.lambda), (100.0, 5.0, 100.0));
        assert!(RewardConfig::from_json(r#"{"method":"pemirl"}"#).is_err());
        assert!(RewardConfig::from_json(r#"{"batch_size":0}"#).is_err());
        assert!(RewardConfig::from_json(r#"{"c_thresh":1.5}"#).is_err());
        assert_eq!(c.prox_head, ProxHead::Sigmoid);
        let clamp = RewardConfig::from_json(r#"{"prox_head":"clamp"}"#).unwrap();
        assert_eq!(clamp.prox_head, ProxHead::Clamp);
        assert!(RewardConfig::from_json(r#"{"prox_head":"relu"}"#).is_err());
        assert_eq!(c.prox_dual_rate, 0.0, "α fixed, as in the paper");
        assert!(RewardConfig::from_json(r#"{"prox_dual_rate":0.01}"#).is_ok());
        for bad in [
            r#"{"prox_dual_rate":-0.1}"#,
            r#"{"prox_dual_rate":2}"#,
            r#"{"prox_dual_rate":0.01,"prox_dual_tolerance":0}"#,
            r#"{"prox_dual_rate":0.01,"zeta":0}"#,
        ] {
            assert!(RewardConfig::from_json(bad).is_err(), "{bad}");
        }
        let back = RewardConfig::from_json(&c.to_json()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn configs_are_objects_and_steps_are_bounded() {
        assert!(RewardConfig::from_json("{}").is_ok());
        for bad in ["[\"gail\"]", "[]", "3"] {
            let e = RewardConfig::from_json(bad).unwrap_err();
            assert!(matches!(e, RewardError::InvalidConfig(_)), "{bad}: {e}");
        }
        assert!(RewardConfig::from_value(serde_json::json!([1])).is_err());
        assert_eq!(check_train_steps(MAX_TRAIN_STEPS).unwrap(), MAX_TRAIN_STEPS);
        for bad in [0, MAX_TRAIN_STEPS + 1, usize::MAX] {
            assert!(matches!(
                check_train_steps(bad),
                Err(RewardError::InvalidValue(_))
            ));
        }
    }
}

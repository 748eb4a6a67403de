//! Robust Tube MPC (paper §III-A, eq. 2–5): the design for one e (planning model, terminal
//! cost, ancillary gain, tube, tightened sets), the receding-horizon core, and the `expert`
//! controller that sees the true e.
//!
//! One 500 Hz step (re-solving every step by default):
//! 1. the design for e is taken from the cache or computed ([`RtmpcDesign::new`]);
//! 2. the QP of eq. 3–5 is built: the affine term from the known external force and torque
//!    plus the hover model's tilt residual at the current tilt ([`crate::input::tilt_residual`];
//!    our addition, left out with `tilt_residual = false`: the paper's eq. 10 alone),
//!    stage references from the window with the tilt that the reference's acceleration, drag and
//!    that force need, x̌_0 ∈ [x − z, x + z]
//!    ∩ (X ⊖ Z), x̌_i ∈ X ⊖ Z, ǔ_i ∈ U ⊖ KZ;
//! 3. it is solved per axis when it decouples (the dense active set of
//!    [`crate::active_set`], the Riccati IPM on the axis where that does not finish), else by
//!    the coupled Riccati IPM; Clarabel takes over if ours does not converge;
//! 4. the ancillary law u = ǔ_0* + K (x − x̌_0*) (eq. 2) gives (δf, τ), tilt-compensated and
//!    mixed to rotor thrusts ([`crate::input`]).
//!
//! When the QP is infeasible, it is solved again with the initial constraint widened
//! (x ∈ x̌_0 ⊕ αZ, α = 2, 4, 8, then x̌_0 free in X ⊖ Z) and that plan is flown; the step counts
//! as a solver failure. When no solve succeeds at all, the ancillary law acts around the
//! previous plan (propagated at the control step), or around the reference with the LQR gain K
//! once that plan has run out.
#![allow(non_snake_case)]

use std::collections::HashMap;
use std::rc::Rc;
use std::time::Instant;

use nalgebra::{SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use sama_sim::{
    Access, ConfigError, Controller, ControllerStats, EnvParams, Observation, RefWindow,
    RotorThrusts, State, Vehicle, DT_S, GRAVITY, WINDOW_DT,
};

use crate::dare::DareError;
use crate::discretize::DiscreteModel;
use crate::input::{rotor_thrusts, state_error, tilt_residual, wrap_angle};
use crate::linearize::{disturbance_input, hover_jacobian, NU, NW, NX};
use crate::lqr::LqrWeights;
use crate::oracle::solve_clarabel;
use crate::qp::{IpmSettings, OcpQp, QpStatus, RiccatiIpm};
use crate::split::{decouples, full_design, per_axis_design, DesignWeights, ModelDesign, SplitQp};
use crate::tube::{monte_carlo_tube, TubeCache, TubeDraws, TubeSettings};

/// Everything of the expert that is configuration (docs/expert.md gives the reasons for each
/// default). Loaded from TOML with [`RtmpcConfig::from_toml`]; `configs/expert.toml` holds the
/// defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtmpcConfig {
    /// Diagonal of the stage weight Q of eq. 4 over (p, v, φ θ ψ, ω).
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub q_diag: [f64; NX],
    /// Diagonal of the stage weight R of eq. 4 over (δf [N], τ [N m]).
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub r_diag: [f64; NU],
    /// Diagonal of the ancillary LQR's state weight (gain K at the control step).
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub ancillary_q_diag: [f64; NX],
    /// Diagonal of the ancillary LQR's input weight.
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub ancillary_r_diag: [f64; NU],
    /// Planning horizon N (paper: 25).
    pub horizon: usize,
    /// Planning step [s] (paper: 0.04, the reference window's spacing; another step reads the
    /// window between its points).
    pub dt_plan_s: f64,
    /// W = this fraction of the training ranges of f_ext and τ_ext (paper: 1).
    pub disturbance_fraction: f64,
    /// Monte-Carlo rollouts for the tube.
    pub tube_rollouts: usize,
    /// Steps per rollout [control steps of 2 ms].
    pub tube_steps: usize,
    /// Seed of the tube rollouts.
    pub tube_seed: u64,
    /// Fraction of the rotors' margin around the equilibrium given to (τ_x, τ_y, τ_z); the rest
    /// goes to the collective thrust.
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub torque_share: [f64; 3],
    /// The input tightening KZ is capped at this fraction of each input's half-range.
    pub tightening_cap: f64,
    /// Re-solve every this many control steps (1: 500 Hz; 5: 100 Hz).
    pub resolve_every: usize,
    /// Adds the hover model's tilt residual m·r at the current tilt to the planning model's
    /// known force ([`crate::input::tilt_residual`]; our addition, docs/expert.md). `false` plans
    /// on the hover linearization of eq. 10 alone, as the paper does.
    pub tilt_residual: bool,
}

impl Default for RtmpcConfig {
    fn default() -> Self {
        RtmpcConfig {
            // the LQR sweep's best weights (docs/control.md)
            q_diag: LqrWeights::default().q_diag,
            r_diag: LqrWeights::default().r_diag,
            ancillary_q_diag: [
                500.0, 500.0, 500.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
            ],
            ancillary_r_diag: [1.0, 100.0, 100.0, 100.0],
            horizon: 25,
            dt_plan_s: WINDOW_DT,
            // the paper's W: the training ranges of f_ext and τ_ext (§V-A)
            disturbance_fraction: 1.0,
            tube_rollouts: 16,
            tube_steps: 1000,
            tube_seed: 0,
            torque_share: [0.4, 0.4, 0.15],
            tightening_cap: 0.3,
            resolve_every: 1,
            tilt_residual: true,
        }
    }
}

impl RtmpcConfig {
    /// The Monte-Carlo tube's settings.
    pub fn tube_settings(&self) -> TubeSettings {
        TubeSettings {
            rollouts: self.tube_rollouts,
            steps: self.tube_steps,
            seed: self.tube_seed,
        }
    }

    /// Parses and validates a TOML expert config; errors name `file`, the field and the rule.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: RtmpcConfig = sama_sim::error::parse_toml(text, file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Checks every field's rule.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, rule: String| Err(ConfigError::invalid(file, field, rule));
        for (name, d) in [
            ("q_diag", &self.q_diag[..]),
            ("ancillary_q_diag", &self.ancillary_q_diag[..]),
        ] {
            if d.iter().any(|v| !(0.0..=WEIGHT_MAX).contains(v)) {
                return bad(
                    name,
                    format!(
                        "entries must be in [0, {WEIGHT_MAX:e}] (the QP's conditioning), got {d:?}"
                    ),
                );
            }
        }
        for (name, d) in [
            ("r_diag", &self.r_diag[..]),
            ("ancillary_r_diag", &self.ancillary_r_diag[..]),
        ] {
            if d.iter().any(|v| !(WEIGHT_MIN..=WEIGHT_MAX).contains(v)) {
                return bad(
                    name,
                    format!("entries must be in [{WEIGHT_MIN:e}, {WEIGHT_MAX:e}] (the QP's conditioning), got {d:?}"),
                );
            }
        }
        if self.horizon < 2 || self.horizon > HORIZON_MAX {
            return bad(
                "horizon",
                format!("must be in 2..={HORIZON_MAX}, got {}", self.horizon),
            );
        }
        if !(DT_PLAN_MIN_S..=DT_PLAN_MAX_S).contains(&self.dt_plan_s) {
            return bad(
                "dt_plan_s",
                format!(
                    "must be in [{DT_PLAN_MIN_S}, {DT_PLAN_MAX_S}] s (one control step to a \
                     second per planning step), got {}",
                    self.dt_plan_s
                ),
            );
        }
        if !(0.0..=1.0).contains(&self.disturbance_fraction) {
            return bad(
                "disturbance_fraction",
                format!("must be in [0, 1], got {}", self.disturbance_fraction),
            );
        }
        if self.tube_rollouts == 0 || self.tube_steps == 0 {
            return bad(
                "tube_rollouts",
                "tube_rollouts and tube_steps must be >= 1".to_string(),
            );
        }
        if self.tube_rollouts.saturating_mul(self.tube_steps) > TUBE_STEPS_MAX {
            return bad(
                "tube_steps",
                format!(
                    "tube_rollouts × tube_steps must be at most {TUBE_STEPS_MAX} (the simulated \
                     steps of one tube), got {} × {}",
                    self.tube_rollouts, self.tube_steps
                ),
            );
        }
        let share: f64 = self.torque_share.iter().sum();
        if self.torque_share.iter().any(|s| s.is_nan() || *s <= 0.0) || share >= 1.0 {
            return bad(
                "torque_share",
                format!(
                    "entries must be > 0 and sum to < 1, got {:?}",
                    self.torque_share
                ),
            );
        }
        if !(0.0..1.0).contains(&self.tightening_cap) {
            return bad(
                "tightening_cap",
                format!("must be in [0, 1), got {}", self.tightening_cap),
            );
        }
        if self.resolve_every == 0 {
            return bad("resolve_every", "must be >= 1".to_string());
        }
        Ok(())
    }
}

/// Largest entry of Q and R, and smallest of R. At the corners of this range (Q = 1e6 I,
/// R = 1e-6 I) the expert still solved every QP of a nominal heart; with Q entries of 1e20 and
/// more every step fell back to Clarabel, minutes per episode.
const WEIGHT_MAX: f64 = 1e6;
const WEIGHT_MIN: f64 = 1e-6;

/// The planning step's range [s]: at least the 2 ms control step the plan is flown at.
const DT_PLAN_MIN_S: f64 = sama_sim::episode::DT_S;
const DT_PLAN_MAX_S: f64 = 1.0;

/// Most closed-loop steps of the Monte-Carlo tube (rollouts × steps; 16 000 by default; its
/// draws take 48 bytes a step).
const TUBE_STEPS_MAX: usize = 1_000_000;

/// The longest horizon: the QP's size (one Riccati factorization per interior-point
/// iteration, linear in N). Stages past the reference window (0.96 s ahead) follow its last
/// point at its velocity.
const HORIZON_MAX: usize = 100;

/// Why a design could not be made.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// A Riccati equation had no stabilizing solution.
    #[error("RTMPC design: {0}")]
    Dare(#[from] DareError),
    /// The tube is wider than the state constraint set on some entry.
    #[error("RTMPC design: X ⊖ Z is empty on state {state} (tube half-width {half_width})")]
    EmptyTightenedSet {
        /// State index (p, v, φ θ ψ, ω order).
        state: usize,
        /// The tube half-width there.
        half_width: f64,
    },
}

/// The part of an RTMPC design that depends on the dynamics entries of e (mass, J, drag).
#[derive(Debug, Clone, PartialEq)]
pub struct RtmpcDesign {
    /// Planning model at dt_plan (eq. 10 discretized).
    pub plan: DiscreteModel,
    /// Disturbance input of the planning model: c = G_plan w_ext.
    pub plan_G: SMatrix<f64, NX, NW>,
    /// The model at the control step (nominal propagation between re-solves, tube).
    pub fine: DiscreteModel,
    /// Disturbance input at the control step.
    pub fine_G: SMatrix<f64, NX, NW>,
    /// Stage weight Q.
    pub Q: SMatrix<f64, NX, NX>,
    /// Stage weight R.
    pub R: SMatrix<f64, NU, NU>,
    /// Terminal weight P: the DARE of the planning model with (Q, R).
    pub P: SMatrix<f64, NX, NX>,
    /// Ancillary gain K at the control step (eq. 2).
    pub K: SMatrix<f64, NU, NX>,
    /// Tube half-widths z (Z = [−z, z]).
    pub tube: SVector<f64, NX>,
    /// W half-widths (f_ext [N], τ_ext [N m]).
    pub w_max: SVector<f64, NW>,
    /// X ⊖ Z lower bounds.
    pub x_lo: SVector<f64, NX>,
    /// X ⊖ Z upper bounds.
    pub x_hi: SVector<f64, NX>,
    /// KZ: Σ_j |K_ij| z_j per input (before the cap).
    pub kz: SVector<f64, NU>,
}

impl RtmpcDesign {
    /// The design for `e` on `vehicle` (its state bounds and training ranges).
    pub fn new(vehicle: &Vehicle, e: &EnvParams, cfg: &RtmpcConfig) -> Result<Self, DesignError> {
        let draws = TubeDraws::new(&cfg.tube_settings());
        Self::with_draws(vehicle, e, cfg, &draws, &mut TubeCache::default())
    }

    /// [`RtmpcDesign::new`] with the tube's random numbers drawn beforehand (they do not
    /// depend on e; an [`Rtmpc`] draws them once), and the tube of every axis whose closed loop
    /// did not change taken from `cache` (the same bits; [`crate::tube::monte_carlo_tube`]).
    /// `draws` must be of `cfg.tube_settings()`, and `cache` filled with the same `draws` or
    /// empty.
    pub fn with_draws(
        vehicle: &Vehicle,
        e: &EnvParams,
        cfg: &RtmpcConfig,
        draws: &TubeDraws,
        cache: &mut TubeCache,
    ) -> Result<Self, DesignError> {
        debug_assert_eq!(draws.settings(), &cfg.tube_settings());
        let cont = hover_jacobian(e);
        let G = disturbance_input(e);
        let weights = DesignWeights {
            Q: SMatrix::from_diagonal(&cfg.q_diag.into()),
            R: SMatrix::from_diagonal(&cfg.r_diag.into()),
            Qa: SMatrix::from_diagonal(&cfg.ancillary_q_diag.into()),
            Ra: SMatrix::from_diagonal(&cfg.ancillary_r_diag.into()),
        };
        let ModelDesign {
            plan,
            fine,
            plan_G,
            fine_G,
            P,
            K,
        } = match per_axis_design(&cont, &G, cfg.dt_plan_s, DT_S, &weights) {
            Some(d) => d?,
            None => full_design(&cont, &G, cfg.dt_plan_s, DT_S, &weights)?,
        };
        let (Q, R) = (weights.Q, weights.R);
        let tr = vehicle.train_ranges();
        let half = |r: [f64; 2]| 0.5 * (r[1] - r[0]) * cfg.disturbance_fraction;
        let w_max = SVector::<f64, NW>::from([
            half(tr.fext_x),
            half(tr.fext_y),
            half(tr.fext_z),
            half(tr.text_x),
            half(tr.text_y),
            half(tr.text_z),
        ]);
        let tube = monte_carlo_tube(&fine.A, &fine.B, &K, &fine_G, &w_max, draws, cache);
        let (lo, hi) = vehicle.state_bounds().as_box();
        let x_lo = SVector::<f64, NX>::from(lo) + tube;
        let x_hi = SVector::<f64, NX>::from(hi) - tube;
        for j in 0..NX {
            if x_lo[j] >= x_hi[j] {
                return Err(DesignError::EmptyTightenedSet {
                    state: j,
                    half_width: tube[j],
                });
            }
        }
        let kz = K.abs() * tube;
        Ok(RtmpcDesign {
            plan,
            plan_G,
            fine,
            fine_G,
            Q,
            R,
            P,
            K,
            tube,
            w_max,
            x_lo,
            x_hi,
            kz,
        })
    }
}

/// The input box of (δf, τ) for one e: the equilibrium input and the bounds that keep every
/// rotor within its limits through the allocation, before and after the tightening by KZ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputBox {
    /// u_eq = (−f_ext,z, −τ_ext): the input that holds a level hover against the known
    /// disturbance.
    pub u_eq: SVector<f64, NU>,
    /// U lower bounds.
    pub lo: SVector<f64, NU>,
    /// U upper bounds.
    pub hi: SVector<f64, NU>,
    /// U ⊖ KZ lower bounds.
    pub lo_tight: SVector<f64, NU>,
    /// U ⊖ KZ upper bounds.
    pub hi_tight: SVector<f64, NU>,
}

impl InputBox {
    /// The box for `e` given the tube's input tightening `kz`.
    ///
    /// Around the equilibrium thrusts f_eq = M⁺(m g + u_eq,0, u_eq,τ), rotor i has the margins
    /// L_i = f_eq,i − f_min below and U_i = f_max − f_eq,i above. Raising input j by h moves
    /// rotor i by c_ji h (c_j the j-th column of M⁺), so torque j may rise by
    /// `torque_share[j]` · min_i (U_i / c_ji if c_ji > 0, else L_i / |c_ji|) and fall by the
    /// same with L and U swapped; the collective gets what the torques leave. A box rather than
    /// the exact polytope keeps the QP separable per axis. Where the equilibrium itself leaves a
    /// rotor no margin (a light vehicle with a large external torque at a short arm: the
    /// corners of the test range), that direction gets zero room, never a negative one.
    /// The tightening by KZ is capped at `tightening_cap` × each input's half-range and, on
    /// each side, at (1 − `tightening_cap`) × the room between u_eq and that bound: U ⊖ KZ
    /// always holds u_eq.
    pub fn new(vehicle: &Vehicle, e: &EnvParams, kz: &SVector<f64, NU>, cfg: &RtmpcConfig) -> Self {
        let u_eq = SVector::<f64, NU>::from([-e.fext_z, -e.text_x, -e.text_y, -e.text_z]);
        let (f_min, f_max) = vehicle.thrust_limits();
        let n = vehicle.rotor_count();
        let torque = |u: &SVector<f64, NU>| nalgebra::Vector3::new(u[1], u[2], u[3]);
        // margins at the collective alone (see the doc comment for why the equilibrium torque
        // is not subtracted)
        let f_eq = vehicle.mix(
            e.mass * GRAVITY + u_eq[0],
            &nalgebra::Vector3::zeros(),
            e.arm,
        );
        let column = |j: usize| {
            let mut u = SVector::<f64, NU>::zeros();
            u[j] = 1.0;
            vehicle.mix(u[0], &torque(&u), e.arm)
        };
        let cols: [RotorThrusts; NU] = [column(0), column(1), column(2), column(3)];
        let coef = |j: usize, i: usize| cols[j].as_slice()[i];
        let lower = |i: usize| (f_eq.as_slice()[i] - f_min).max(0.0);
        let upper = |i: usize| (f_max - f_eq.as_slice()[i]).max(0.0);
        // room of input j upwards and downwards with the rotor margins (lo_i, up_i)
        let room = |j: usize, lo: &dyn Fn(usize) -> f64, up: &dyn Fn(usize) -> f64| {
            let (mut rise, mut fall) = (f64::INFINITY, f64::INFINITY);
            for i in 0..n {
                let c = coef(j, i);
                if c > 1e-12 {
                    rise = rise.min(up(i) / c);
                    fall = fall.min(lo(i) / c);
                } else if c < -1e-12 {
                    rise = rise.min(lo(i) / -c);
                    fall = fall.min(up(i) / -c);
                }
            }
            (rise, fall)
        };
        let mut rise = [0.0; NU];
        let mut fall = [0.0; NU];
        for j in 1..NU {
            let (r, f) = room(j, &lower, &upper);
            rise[j] = cfg.torque_share[j - 1] * r;
            fall[j] = cfg.torque_share[j - 1] * f;
        }
        // what the torques may use of each rotor's margins, in the worst direction
        let used = |i: usize| -> (f64, f64) {
            let (mut down, mut up) = (0.0, 0.0);
            for j in 1..NU {
                let c = coef(j, i);
                let (a, b) = (c * rise[j], -c * fall[j]);
                up += a.max(b).max(0.0);
                down += (-a).max(-b).max(0.0);
            }
            (down, up)
        };
        let left_lo = |i: usize| (lower(i) - used(i).0).max(0.0);
        let left_up = |i: usize| (upper(i) - used(i).1).max(0.0);
        let (r0, f0) = room(0, &left_lo, &left_up);
        rise[0] = r0;
        fall[0] = f0;
        let lo = u_eq - SVector::<f64, NU>::from(fall);
        let hi = u_eq + SVector::<f64, NU>::from(rise);
        let half = (hi - lo) * 0.5;
        let cap = cfg.tightening_cap;
        // KZ, at most cap × the half-range, and on each side at most (1 − cap) of the room
        // from u_eq to that bound, so that u_eq stays inside U ⊖ KZ where the box is lopsided
        // (a quadrotor's collective has little room below hover)
        let tight = |j: usize, side: f64| kz[j].min(cap * half[j]).min((1.0 - cap) * side);
        InputBox {
            u_eq,
            lo,
            hi,
            lo_tight: lo + SVector::<f64, NU>::from_fn(|j, _| tight(j, fall[j])),
            hi_tight: hi - SVector::<f64, NU>::from_fn(|j, _| tight(j, rise[j])),
        }
    }
}

/// Counters of an [`Rtmpc`] since its last reset.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RtmpcStats {
    /// QP solves attempted.
    pub solves: usize,
    /// Solves by the per-axis path.
    pub split_solves: usize,
    /// Solves where our solvers did not return Solved.
    pub solver_failures: usize,
    /// Of those, how many Clarabel then solved.
    pub oracle_rescues: usize,
    /// Of the infeasible ones, how many the widened initial constraint then solved.
    pub recoveries: usize,
    /// Steps where the fallback (previous plan or LQR) acted.
    pub fallback_steps: usize,
    /// Designs computed (cache misses).
    pub designs: usize,
    /// Wall time spent on designs [s] (not part of any result).
    pub design_time_s: f64,
    /// Total iterations (per solve the largest of the axes: active-set changes, or IPM
    /// iterations where the IPM solved).
    pub iterations: usize,
}

/// Cache key: the entries of e that change A, B, K, P and Z (mass, J, c_dv, c_dω).
type DesignKey = [u64; 6];

fn design_key(e: &EnvParams) -> DesignKey {
    [e.mass, e.jx, e.jy, e.jz, e.cdv, e.cdw].map(f64::to_bits)
}

/// The widening factors α of the initial constraint x ∈ x̌_0 ⊕ αZ tried in turn when the QP
/// is infeasible (the state has left the tube around any feasible plan); the last leaves x̌_0
/// free in X ⊖ Z.
const RECOVERY_WIDENING: [f64; 4] = [2.0, 4.0, 8.0, f64::INFINITY];

/// Designs kept at most; the cache is cleared when full (the process rarely revisits values,
/// region overrides do every time).
const DESIGN_CACHE_SIZE: usize = 64;

/// The plan being tracked: its nominal states and inputs, and where along it we are.
#[derive(Debug, Clone)]
struct Plan {
    u: Vec<SVector<f64, NU>>,
    /// The nominal states x̌₀*…x̌_N* of the solve (heading frame of the plan).
    x: Vec<State>,
    /// The nominal state x̌ now (propagated at the control step since the solve).
    x_nom: State,
    /// Control steps since the solve.
    age: usize,
    design: Rc<RtmpcDesign>,
    input: InputBox,
    frame: YawFrame,
    /// The tilt residual's force m·r (heading frame) held over the plan [N].
    tilt_force: Vector3<f64>,
}

/// The tube x̌₀* ⊕ Z around a fresh plan and its ancillary law: what tube-guided data
/// augmentation samples (paper §IV-B, eq. 11).
#[derive(Debug, Clone, Copy)]
pub struct TubeView<'a> {
    plan: &'a Plan,
}

impl TubeView<'_> {
    /// The half-widths z of Z (heading frame of the plan: x–y and yaw relative to the heading
    /// at the solve).
    pub fn half_widths(&self) -> &State {
        &self.plan.design.tube
    }

    /// The state x⁺ = x̌₀* + δ (δ ∈ Z, heading frame) in the world frame, and the ancillary
    /// input u⁺ = ǔ₀* + K (x⁺ − x̌₀*) = ǔ₀* + K δ of eq. 2, unclipped as the expert applies it.
    pub fn sample(&self, delta: &State) -> (State, SVector<f64, NU>) {
        let p = self.plan;
        let x_plus = p.frame.unrotate(&(p.x_nom + delta));
        (x_plus, p.u[0] + p.design.K * delta)
    }

    /// The plan's nominal state x̌_k* at stage k (k·dt_plan after the solve; k = 0…N) in the
    /// world frame: where the nominal model goes under the e that the solve held constant. None
    /// past the horizon.
    pub fn plan_state(&self, k: usize) -> Option<State> {
        let p = self.plan;
        p.x.get(k).map(|x| p.frame.unrotate(x))
    }
}

/// The frame in which the hover model (eq. 10, linearized at ψ = 0) holds at the current
/// heading ψ₀: world x–y rotated by −ψ₀, yaw measured from ψ₀. Roll and pitch (ZYX) are
/// already relative to the heading, so only positions, velocities, the horizontal external
/// force and the yaw change. Without it a yaw error turns the roll/pitch-to-acceleration map
/// of the model away from the plant's (a drift to ±0.5 rad of yaw made the expert diverge in the
/// test environment).
#[derive(Debug, Clone, Copy)]
struct YawFrame {
    psi0: f64,
    cos: f64,
    sin: f64,
}

impl YawFrame {
    fn new(psi0: f64) -> Self {
        let (sin, cos) = psi0.sin_cos();
        YawFrame { psi0, cos, sin }
    }

    fn rotate(&self, x: f64, y: f64) -> (f64, f64) {
        (self.cos * x + self.sin * y, -self.sin * x + self.cos * y)
    }

    /// A state of this frame back in the world frame (the inverse of [`YawFrame::state`]).
    fn unrotate(&self, x: &State) -> State {
        let back = |a: f64, b: f64| (self.cos * a - self.sin * b, self.sin * a + self.cos * b);
        let mut r = *x;
        (r[0], r[1]) = back(x[0], x[1]);
        (r[3], r[4]) = back(x[3], x[4]);
        r[8] = wrap_angle(x[8] + self.psi0);
        r
    }

    /// A world-frame state in this frame.
    fn state(&self, x: &State) -> State {
        let mut r = *x;
        (r[0], r[1]) = self.rotate(x[0], x[1]);
        (r[3], r[4]) = self.rotate(x[3], x[4]);
        r[8] = wrap_angle(x[8] - self.psi0);
        r
    }

    /// w_ext with the horizontal force in this frame.
    fn w_ext(&self, e: &EnvParams) -> SVector<f64, NW> {
        let (fx, fy) = self.rotate(e.fext_x, e.fext_y);
        SVector::<f64, NW>::from([fx, fy, e.fext_z, e.text_x, e.text_y, e.text_z])
    }

    /// An axis-aligned box of this frame inside the world box [lo, hi] on the (x, y) pairs of
    /// positions and velocities: centre rotated, half-widths scaled until the rotated box fits.
    fn bounds(
        &self,
        lo: &SVector<f64, NX>,
        hi: &SVector<f64, NX>,
    ) -> (SVector<f64, NX>, SVector<f64, NX>) {
        let (mut l, mut h) = (*lo, *hi);
        let (c, s) = (self.cos.abs(), self.sin.abs());
        for j in [0, 3] {
            let (h1, h2) = (0.5 * (hi[j] - lo[j]), 0.5 * (hi[j + 1] - lo[j + 1]));
            let (m1, m2) = self.rotate(0.5 * (hi[j] + lo[j]), 0.5 * (hi[j + 1] + lo[j + 1]));
            let scale = (h1 / (c * h1 + s * h2))
                .min(h2 / (s * h1 + c * h2))
                .min(1.0);
            (l[j], h[j]) = (m1 - scale * h1, m1 + scale * h1);
            (l[j + 1], h[j + 1]) = (m2 - scale * h2, m2 + scale * h2);
        }
        (l, h)
    }
}

/// The receding-horizon RTMPC, for any source of e (true: `expert`; estimated: `rtmpc-do`).
#[derive(Debug, Clone)]
pub struct Rtmpc {
    vehicle: Vehicle,
    cfg: RtmpcConfig,
    cache: HashMap<DesignKey, Rc<RtmpcDesign>>,
    /// The tube's random numbers, drawn once for all designs.
    draws: TubeDraws,
    /// Per-axis tubes of earlier designs (a change of J_x re-rolls the y–roll axis only).
    tube_cache: TubeCache,
    split: SplitQp,
    coupled: RiccatiIpm<NX, NU>,
    qp: OcpQp<NX, NU>,
    plan: Option<Plan>,
    spare_u: Vec<SVector<f64, NU>>,
    spare_x: Vec<State>,
    stats: RtmpcStats,
    last_status: Option<QpStatus>,
}

impl Rtmpc {
    /// An RTMPC for `vehicle` with `cfg` (validated by the caller).
    pub fn new(vehicle: &Vehicle, cfg: &RtmpcConfig) -> Self {
        let settings = IpmSettings::default();
        let n = cfg.horizon;
        Rtmpc {
            vehicle: vehicle.clone(),
            cfg: cfg.clone(),
            cache: HashMap::new(),
            draws: TubeDraws::new(&cfg.tube_settings()),
            tube_cache: TubeCache::default(),
            split: SplitQp::new(settings),
            coupled: RiccatiIpm::new(settings),
            qp: OcpQp::zeros(n),
            plan: None,
            spare_u: Vec::new(),
            spare_x: Vec::new(),
            stats: RtmpcStats::default(),
            last_status: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RtmpcConfig {
        &self.cfg
    }

    /// Counters since the last reset.
    pub fn stats(&self) -> &RtmpcStats {
        &self.stats
    }

    /// The QP of the last solve (for tests and the solver benchmark).
    pub fn last_qp(&self) -> &OcpQp<NX, NU> {
        &self.qp
    }

    /// Status of the last solve attempt (None before the first).
    pub fn last_status(&self) -> Option<QpStatus> {
        self.last_status
    }

    /// The tube around the plan of the solve made at the last [`Rtmpc::control`] call, if that
    /// call solved (None after a fallback step or between re-solves).
    pub fn fresh_tube(&self) -> Option<TubeView<'_>> {
        self.plan
            .as_ref()
            .filter(|p| p.age == 0)
            .map(|plan| TubeView { plan })
    }

    /// Clears plan, warm starts and counters (keeps the design cache: designs depend only on e).
    pub fn reset(&mut self) {
        self.plan = None;
        self.split.reset();
        self.coupled.reset();
        self.stats = RtmpcStats::default();
        self.last_status = None;
    }

    /// The design for `e`, from the cache or new.
    pub fn design(&mut self, e: &EnvParams) -> Result<Rc<RtmpcDesign>, DesignError> {
        let key = design_key(e);
        if let Some(d) = self.cache.get(&key) {
            return Ok(d.clone());
        }
        let t0 = Instant::now();
        let d = Rc::new(RtmpcDesign::with_draws(
            &self.vehicle,
            e,
            &self.cfg,
            &self.draws,
            &mut self.tube_cache,
        )?);
        self.stats.designs += 1;
        self.stats.design_time_s += t0.elapsed().as_secs_f64();
        if self.cache.len() >= DESIGN_CACHE_SIZE {
            self.cache.clear();
        }
        self.cache.insert(key, d.clone());
        Ok(d)
    }

    /// One control step: the input u = (δf, τ) of the hover model (eq. 2) for state `x`,
    /// reference `window` and parameters `e` (true or estimated).
    pub fn control(&mut self, x: &State, window: &RefWindow, e: &EnvParams) -> SVector<f64, NU> {
        let due = match &self.plan {
            None => true,
            Some(p) => p.age + 1 >= self.cfg.resolve_every,
        };
        if due {
            match self.design(e) {
                Ok(design) => {
                    if self.solve(x, window, e, design) {
                        let p = self.plan.as_ref().expect("solved");
                        return p.u[0] + p.design.K * state_error(&p.frame.state(x), &p.x_nom);
                    }
                }
                Err(_) => {
                    self.stats.solver_failures += 1;
                    self.last_status = Some(QpStatus::NumericalError);
                }
            }
            self.stats.fallback_steps += 1;
        }
        // Between re-solves, or after a failed one: track the previous plan.
        if let Some(p) = self.plan.as_mut() {
            let k = (p.age as f64 * DT_S / self.cfg.dt_plan_s).floor() as usize;
            if k < p.u.len() {
                let u_hold = p.u[k];
                let d = &p.design;
                let c = d.fine_G * with_force(p.frame.w_ext(e), &p.tilt_force);
                p.x_nom = d.fine.A * p.x_nom + d.fine.B * u_hold + c;
                p.age += 1;
                let k_now = (p.age as f64 * DT_S / self.cfg.dt_plan_s).floor() as usize;
                let u_nom = p.u[k_now.min(p.u.len() - 1)];
                let u = u_nom + d.K * state_error(&p.frame.state(x), &p.x_nom);
                let u = clamp(&u, &p.input.lo, &p.input.hi);
                return u;
            }
            self.plan = None;
        }
        // No plan left: the LQR gain K around the reference, at the equilibrium input.
        let design = match self.design(e) {
            Ok(d) => d,
            Err(_) => return SVector::zeros(),
        };
        let input = InputBox::new(&self.vehicle, e, &design.kz, &self.cfg);
        let frame = YawFrame::new(x[8]);
        let u = input.u_eq + design.K * state_error(&frame.state(x), &frame.state(window.first()));
        clamp(&u, &input.lo, &input.hi)
    }

    /// Builds and solves the QP; on success stores the new plan and returns true.
    fn solve(
        &mut self,
        x: &State,
        window: &RefWindow,
        e: &EnvParams,
        design: Rc<RtmpcDesign>,
    ) -> bool {
        let input = InputBox::new(&self.vehicle, e, &design.kz, &self.cfg);
        let frame = YawFrame::new(x[8]);
        let tilt_force = if self.cfg.tilt_residual {
            e.mass * tilt_residual(&frame.state(x), e.mass, input.u_eq[0])
        } else {
            Vector3::zeros()
        };
        self.build_qp(&frame, x, window, e, &design, &input, &tilt_force);
        self.stats.solves += 1;
        // An empty box (the state outside X ⊕ Z) comes back as Infeasible before any iteration.
        let (mut by_split, status) = self.solve_qp();
        let mut recovered = false;
        if status == QpStatus::Infeasible {
            // recovery: the initial constraint x ∈ x̌_0 ⊕ αZ with a growing α (the last: x̌_0
            // anywhere in X ⊖ Z, always feasible); the step still counts as a failure
            let xf = frame.state(x);
            for alpha in RECOVERY_WIDENING {
                for j in 0..NX {
                    let (lo, hi) = (self.qp.x_lo[j], self.qp.x_hi[j]);
                    let near = xf[j].clamp(lo, hi);
                    self.qp.x0_lo[j] = (xf[j] - alpha * design.tube[j]).max(lo).min(near);
                    self.qp.x0_hi[j] = (xf[j] + alpha * design.tube[j]).min(hi).max(near);
                }
                let (split, s) = self.solve_qp();
                if s == QpStatus::Solved {
                    (by_split, recovered) = (split, true);
                    self.stats.recoveries += 1;
                    break;
                }
            }
        }
        let solved = if by_split {
            (self.split.states(), self.split.inputs())
        } else {
            (self.coupled.states(), self.coupled.inputs())
        };
        // the new plan's inputs and states go into the spare buffers (no allocation per step); a
        // failed solve leaves the previous plan in place for the fallback
        let mut plan_u = std::mem::take(&mut self.spare_u);
        let mut plan_x = std::mem::take(&mut self.spare_x);
        plan_u.clear();
        plan_x.clear();
        let mut x0 = None;
        if status == QpStatus::Solved || recovered {
            if recovered {
                self.stats.solver_failures += 1;
            }
            x0 = Some(solved.0[0]);
            plan_u.extend_from_slice(solved.1);
            plan_x.extend_from_slice(solved.0);
        } else {
            self.stats.solver_failures += 1;
            if status != QpStatus::Infeasible {
                let oracle = solve_clarabel(&self.qp);
                if oracle.status == QpStatus::Solved {
                    self.stats.oracle_rescues += 1;
                    x0 = Some(oracle.x[0]);
                    plan_u.extend_from_slice(&oracle.u);
                    plan_x.extend_from_slice(&oracle.x);
                }
            }
        }
        self.last_status = Some(status);
        match x0 {
            Some(x0) => {
                if let Some(old) = self.plan.take() {
                    self.spare_u = old.u;
                    self.spare_x = old.x;
                }
                self.plan = Some(Plan {
                    u: plan_u,
                    x: plan_x,
                    x_nom: x0,
                    age: 0,
                    design,
                    input,
                    frame,
                    tilt_force,
                });
                true
            }
            None => {
                self.spare_u = plan_u;
                self.spare_x = plan_x;
                false
            }
        }
    }

    /// Solves `self.qp` per axis when it decouples, else coupled: (whether per axis, status).
    fn solve_qp(&mut self) -> (bool, QpStatus) {
        if decouples(&self.qp, 1e-12) {
            self.stats.split_solves += 1;
            let status = self.split.solve(&self.qp);
            self.stats.iterations += self.split.iterations();
            (true, status)
        } else {
            let status = self.coupled.solve(&self.qp);
            self.stats.iterations += self.coupled.iterations();
            (false, status)
        }
    }

    /// The QP of eq. 3–5 at state `x`, in the heading frame `frame`.
    fn build_qp(
        &mut self,
        frame: &YawFrame,
        x: &State,
        window: &RefWindow,
        e: &EnvParams,
        d: &RtmpcDesign,
        input: &InputBox,
        tilt_force: &Vector3<f64>,
    ) {
        let n = self.cfg.horizon;
        let qp = &mut self.qp;
        // the known external force and torque, and the hover model's shortfall at this tilt
        let w_ext = with_force(frame.w_ext(e), tilt_force);
        qp.A = d.plan.A;
        qp.B = d.plan.B;
        qp.c = d.plan_G * w_ext;
        qp.Q = d.Q;
        qp.R = d.R;
        qp.P = d.P;
        qp.u_ref = input.u_eq;
        let dt = self.cfg.dt_plan_s;
        let drag = e.cdv / e.mass;
        let w = window.points.map(|p| frame.state(&p));
        // stage i plans for t + i·dt: window point s = i·dt / WINDOW_DT, between two points
        // linearly, past the last one advanced at its velocity (the window's own points when
        // dt = WINDOW_DT, the paper's 0.04 s)
        let last = w.len() - 1;
        let at = |s: f64| -> State {
            if s > last as f64 {
                let mut r = w[last];
                let ahead = (s - last as f64) * WINDOW_DT;
                for j in 0..3 {
                    r[j] += ahead * r[3 + j];
                }
                return r;
            }
            let k = s.floor() as usize;
            let f = s - k as f64;
            // on a point itself (and the last point has no next one to blend)
            if f == 0.0 {
                w[k]
            } else {
                w[k] + (w[k + 1] - w[k]) * f
            }
        };
        let step = dt / WINDOW_DT;
        qp.x_ref.resize(n + 1, SVector::zeros());
        for i in 0..=n {
            let s = i as f64 * step;
            let mut r = at(s);
            // acceleration of the reference (finite difference of its velocity over one stage,
            // the window's last one past its end)
            let sa = s.min(last as f64 - step).max(0.0);
            let (va, vb) = (at(sa), at(sa + step));
            let ax = (vb[3] - va[3]) / dt;
            let ay = (vb[4] - va[4]) / dt;
            // tilt that produces it on the hover model with drag and the known force
            r[7] = (ax + drag * r[3] - w_ext[0] / e.mass) / GRAVITY;
            r[6] = -(ay + drag * r[4] - w_ext[1] / e.mass) / GRAVITY;
            qp.x_ref[i] = r;
        }
        (qp.x_lo, qp.x_hi) = frame.bounds(&d.x_lo, &d.x_hi);
        let xf = frame.state(x);
        for j in 0..NX {
            qp.x0_lo[j] = (xf[j] - d.tube[j]).max(qp.x_lo[j]);
            qp.x0_hi[j] = (xf[j] + d.tube[j]).min(qp.x_hi[j]);
        }
        qp.u_lo = input.lo_tight;
        qp.u_hi = input.hi_tight;
    }
}

/// w with `force` added to its force entries.
fn with_force(mut w: SVector<f64, NW>, force: &Vector3<f64>) -> SVector<f64, NW> {
    for i in 0..3 {
        w[i] += force[i];
    }
    w
}

fn clamp(u: &SVector<f64, NU>, lo: &SVector<f64, NU>, hi: &SVector<f64, NU>) -> SVector<f64, NU> {
    SVector::from_fn(|j, _| {
        if lo[j] <= hi[j] {
            u[j].clamp(lo[j], hi[j])
        } else {
            u[j]
        }
    })
}

/// The `expert`: RTMPC with the true e (paper §IV-A, Phase 0), the teacher of every policy.
#[derive(Debug, Clone)]
pub struct Expert {
    core: Rtmpc,
    nominal: EnvParams,
}

impl Expert {
    /// An expert for `vehicle` with `cfg`.
    pub fn new(vehicle: &Vehicle, cfg: &RtmpcConfig) -> Self {
        Expert {
            core: Rtmpc::new(vehicle, cfg),
            nominal: vehicle.nominal_params(),
        }
    }

    /// The RTMPC inside (plans, designs, counters).
    pub fn core(&self) -> &Rtmpc {
        &self.core
    }

    /// Mutable access to the RTMPC inside.
    pub fn core_mut(&mut self) -> &mut Rtmpc {
        &mut self.core
    }
}

impl Expert {
    /// `n` tube-guided samples around the plan of the last action (paper §IV-B): for each δ
    /// that `draw` gives from the tube's half-widths z (δ ∈ Z = [−z, z]), the state
    /// x⁺ = x̌₀* + δ (world frame) and the expert's rotor thrusts there, u⁺ = ǔ₀* + K δ mapped
    /// with the true allocation (arm) and mass of `e` at the tilt of x⁺. None if the last
    /// action did not come from a fresh solve (fallback).
    pub fn tube_labels(
        &self,
        e: &EnvParams,
        n: usize,
        mut draw: impl FnMut(&State) -> State,
    ) -> Option<Vec<(State, RotorThrusts)>> {
        let tube = self.core.fresh_tube()?;
        Some(
            (0..n)
                .map(|_| {
                    let (x, u) = tube.sample(&draw(tube.half_widths()));
                    (x, rotor_thrusts(&self.core.vehicle, e, &x, &u))
                })
                .collect(),
        )
    }
}

impl Controller for Expert {
    fn name(&self) -> &str {
        "expert"
    }

    fn access(&self) -> Access {
        Access::Privileged
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let e = *obs.privileged.unwrap_or(&self.nominal);
        let u = self.core.control(obs.state, obs.reference, &e);
        rotor_thrusts(&self.core.vehicle, &e, obs.state, &u)
    }

    fn stats(&self) -> ControllerStats {
        ControllerStats {
            solver_failures: self.core.stats.solver_failures,
        }
    }
}

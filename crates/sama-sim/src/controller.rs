//! The one interface every controller implements (DESIGN.md §1).
//!
//! Ground truth is visible in the types: a controller receives the true e in
//! [`Observation::privileged`] only if its [`Controller::access`] says [`Access::Privileged`]
//! (the RTMPC expert, and the encoder mu of the Phase-1 policy). Every other controller sees
//! `None` there.

use crate::params::EnvParams;
use crate::trajectory::RefWindow;
use crate::vehicle::RotorThrusts;
use crate::State;

/// Size of the latent (extrinsics) vector z = mu(e) (paper §V-A).
pub const N_LATENT: usize = 8;

/// What a controller sees at one 500 Hz step.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Time since the start of the episode [s].
    pub t: f64,
    /// The 12-dim state x: p [m], v [m/s] (world), roll/pitch/yaw ZYX [rad], ω [rad/s] (body).
    pub state: &'a State,
    /// The reference window x_ref: the next 1 s, 25 points × 12 at 0.04 s.
    pub reference: &'a RefWindow,
    /// The true e, only for controllers with [`Access::Privileged`].
    pub privileged: Option<&'a EnvParams>,
}

/// Whether a controller may see the ground-truth environment parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Sees only state and reference (deployable).
    Observed,
    /// Also sees the true e (the expert with true parameters, `sama-true-z`).
    Privileged,
}

/// Counters a controller keeps over an episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerStats {
    /// Optimizer calls that did not return `Solved` (the fallback acted instead).
    pub solver_failures: usize,
}

/// The latent z = mu(e) and its estimate ẑ, logged per step by controllers that have them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latent {
    /// z = mu(e) from the true e (NaN where unknown).
    pub z: [f64; N_LATENT],
    /// ẑ = phi(history) (NaN where not estimated).
    pub z_hat: [f64; N_LATENT],
}

/// A feedback controller producing rotor thrusts at 500 Hz.
pub trait Controller {
    /// Name as on the command line (`lqr`, `expert`, …).
    fn name(&self) -> &str;

    /// Whether the controller may see the true e. Defaults to [`Access::Observed`].
    fn access(&self) -> Access {
        Access::Observed
    }

    /// Clears all internal state before an episode.
    fn reset(&mut self);

    /// One action: a thrust per rotor [N] (the runner clips them to the rotor limits).
    fn act(&mut self, obs: &Observation) -> RotorThrusts;

    /// Counters since the last [`Controller::reset`].
    fn stats(&self) -> ControllerStats {
        ControllerStats::default()
    }

    /// z and ẑ after the last action, for controllers that have them.
    fn latent(&self) -> Option<Latent> {
        None
    }
}

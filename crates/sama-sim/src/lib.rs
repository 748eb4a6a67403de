//! # sama-sim
//!
//! The simulator of sama: a nonlinear multirotor (paper eq. 8) integrated with RK4 at 2 ms, the
//! randomized environment parameter vector e (paper Table I) and its switching process,
//! scenarios as data, reference trajectories, the [`Controller`] trait and the 500 Hz episode
//! runner with its log and metrics.
//!
//! Data flows one way (DESIGN.md §1): a [`Scenario`] and a seed make an [`Environment`] that
//! gives e_t; a [`Trajectory`] gives the reference window; the runner feeds an [`Observation`]
//! to a [`Controller`] and integrates its clipped [`RotorThrusts`].
//!
//! Conventions: world frame z up, g = 9.81 m/s²; body thrust along +z_B; attitude as a unit
//! quaternion in the simulator and as ZYX Euler angles (roll, pitch, yaw) for controllers.

pub mod controller;
pub mod dynamics;
pub mod episode;
pub mod error;
pub mod io;
pub mod params;
pub mod process;
pub mod scenario;
pub mod trajectory;
pub mod vehicle;

/// Gravitational acceleration [m/s²].
pub const GRAVITY: f64 = 9.81;

/// The 12-dim controller state: p (3) [m], v (3) [m/s] in the world frame, roll, pitch, yaw
/// (ZYX Euler) [rad], ω (3) [rad/s] in the body frame.
pub type State = nalgebra::SVector<f64, 12>;

pub use controller::{Access, Controller, ControllerStats, Latent, Observation, N_LATENT};
pub use dynamics::{rk4_step, state_derivative, RigidBodyState, Wrench};
pub use episode::{
    run_episode, write_csv, DivergeReason, Episode, EpisodeConfig, EpisodeEnd, EpisodeSummary,
    StepRecord, DT_S,
};
pub use error::ConfigError;
pub use params::{EnvParams, ParamRanges, N_PARAMS};
pub use scenario::{Environment, Scenario};
pub use trajectory::{RefPoint, RefWindow, Trajectory, WINDOW_DT, WINDOW_LEN};
pub use vehicle::{RotorThrusts, StateBounds, Vehicle, MAX_ROTORS};

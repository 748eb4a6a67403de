//! # sama-control
//!
//! Model-based control for sama: the hover linearization of the multirotor (paper eq. 10), its
//! zero-order-hold discretization, the discrete algebraic Riccati equation and LQR gain (paper
//! §III-A), and the controllers built on them.
//!
//! Robust Tube MPC (paper eq. 2–5) with its Monte-Carlo tube, a structure-exploiting Riccati
//! interior-point QP solver, the exact per-axis split of the hover QP with a dense dual active
//! set per axis (Clarabel as the test oracle and fallback), and a UKF disturbance observer.
//!
//! Controllers: [`Lqr`] (`lqr`), [`Expert`] (`expert`, RTMPC with the true e), [`RtmpcDo`]
//! (`rtmpc-do`, RTMPC with the UKF's disturbance estimate).

pub mod active_set;
pub mod dare;
pub mod discretize;
pub mod input;
pub mod linearize;
pub mod lqr;
pub mod oracle;
pub mod qp;
pub mod rtmpc;
pub mod split;
pub mod tube;
pub mod ukf;

pub use dare::{lqr, solve_dare, DareError};
pub use discretize::{expm, zero_order_hold, zero_order_hold_disturbance, DiscreteModel};
pub use linearize::{disturbance_input, hover_jacobian, ContinuousModel, NU, NW, NX};
pub use lqr::{Lqr, LqrDesign, LqrWeights};
pub use qp::{IpmSettings, OcpQp, QpStatus, RiccatiIpm};
pub use rtmpc::{
    DesignError, Expert, InputBox, Rtmpc, RtmpcConfig, RtmpcDesign, RtmpcStats, TubeView,
};
pub use ukf::{DisturbanceUkf, RtmpcDo, UkfNoise};

//! # sama-control
//!
//! Model-based control for sama: the hover linearization of the multirotor (paper eq. 10), its
//! zero-order-hold discretization, the discrete algebraic Riccati equation and LQR gain (paper
//! §III-A), and the controllers built on them.
//!
//! Controllers: [`Lqr`] (`lqr`).

pub mod dare;
pub mod discretize;
pub mod input;
pub mod linearize;
pub mod lqr;

pub use dare::{lqr, solve_dare, DareError};
pub use discretize::{expm, zero_order_hold, DiscreteModel};
pub use linearize::{hover_jacobian, ContinuousModel, NU, NX};
pub use lqr::{Lqr, LqrDesign, LqrWeights};

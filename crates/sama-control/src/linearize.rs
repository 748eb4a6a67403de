//! Hover linearization of eq. 8 in the controller coordinates (paper eq. 10,
//! `eqn:rtmpc-time-varying-model`: the model is linearized per e at the hover condition).
//!
//! State x = (p, v, φ, θ, ψ, ω) ∈ R¹², input u = (δf, τ_x, τ_y, τ_z) ∈ R⁴ with the collective
//! thrust f = m g + δf. At hover (v = 0, φ = θ = ψ = 0, ω = 0, f = m g):
//!
//! ```text
//! ṗ = v
//! v̇_x = g θ − (c_dv/m) v_x,   v̇_y = −g φ − (c_dv/m) v_y,   v̇_z = δf/m − (c_dv/m) v_z
//! (φ̇, θ̇, ψ̇) = ω
//! ω̇_i = (τ_i − c_dω ω_i) / J_i
//! ```
//!
//! The external force and torque of e do not enter A and B; they enter the expert's planning
//! model as an affine term.
#![allow(non_snake_case)]

use nalgebra::SMatrix;
use sama_sim::{EnvParams, GRAVITY};

/// Number of states.
pub const NX: usize = 12;
/// Number of inputs (collective thrust deviation, three body torques).
pub const NU: usize = 4;

/// A continuous-time linear model ẋ = A x + B u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousModel {
    /// State matrix A (12 × 12).
    pub A: SMatrix<f64, NX, NX>,
    /// Input matrix B (12 × 4).
    pub B: SMatrix<f64, NX, NU>,
}

/// The analytic Jacobians of eq. 8 at hover for the parameters `e`.
pub fn hover_jacobian(e: &EnvParams) -> ContinuousModel {
    let mut A = SMatrix::<f64, NX, NX>::zeros();
    let mut B = SMatrix::<f64, NX, NU>::zeros();
    let drag = e.cdv / e.mass;
    for i in 0..3 {
        A[(i, 3 + i)] = 1.0; // ṗ = v
        A[(3 + i, 3 + i)] = -drag; // translational drag
        A[(6 + i, 9 + i)] = 1.0; // Euler rates = ω at hover
    }
    A[(3, 7)] = GRAVITY; // v̇_x = g θ
    A[(4, 6)] = -GRAVITY; // v̇_y = −g φ
    let j = e.inertia();
    for i in 0..3 {
        A[(9 + i, 9 + i)] = -e.cdw / j[i];
        B[(9 + i, 1 + i)] = 1.0 / j[i];
    }
    B[(5, 0)] = 1.0 / e.mass;
    ContinuousModel { A, B }
}

/// Number of external disturbance inputs w = (f_ext (world), τ_ext (body)).
pub const NW: usize = 6;

/// How w = (f_ext [N], τ_ext [N m]) enters eq. 10 at hover: v̇ += f_ext / m, ω̇ += τ_ext / J
/// (the affine term of the expert's planning model and the disturbance input of the tube).
pub fn disturbance_input(e: &EnvParams) -> SMatrix<f64, NX, NW> {
    let mut G = SMatrix::<f64, NX, NW>::zeros();
    let j = e.inertia();
    for i in 0..3 {
        G[(3 + i, i)] = 1.0 / e.mass;
        G[(9 + i, 3 + i)] = 1.0 / j[i];
    }
    G
}

//! Zero-order-hold discretization x_{k+1} = A_d x_k + B_d u_k of ẋ = A x + B u:
//!
//! ```text
//! exp( [A B; 0 0] dt ) = [A_d B_d; 0 I]
//! ```
//!
//! with the matrix exponential by scaling and squaring of a Taylor series (the series is summed
//! to machine precision on a matrix of norm ≤ 1/2, then squared back). Checked against scipy's
//! `expm` in the tests.
#![allow(non_snake_case)]

use nalgebra::SMatrix;

use crate::linearize::{ContinuousModel, NU, NW, NX};

/// A discrete-time linear model x_{k+1} = A x_k + B u_k at step `dt_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteModel {
    /// State matrix A (12 × 12).
    pub A: SMatrix<f64, NX, NX>,
    /// Input matrix B (12 × 4).
    pub B: SMatrix<f64, NX, NU>,
    /// Sampling time [s].
    pub dt_s: f64,
}

/// The matrix exponential exp(M).
pub fn expm<const N: usize>(M: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    let norm = M.abs().row_sum().max(); // ∞-norm bound
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.5 {
        scale *= 0.5;
        squarings += 1;
    }
    let X = M * scale;
    let mut sum = SMatrix::<f64, N, N>::identity();
    let mut term = SMatrix::<f64, N, N>::identity();
    for k in 1..=40 {
        term = term * X / k as f64;
        sum += term;
        if term.abs().max() <= f64::EPSILON * 1e-3 * sum.abs().max() {
            break;
        }
    }
    for _ in 0..squarings {
        sum = sum * sum;
    }
    sum
}

/// ZOH discretization of `model` at `dt_s` [s].
pub fn zero_order_hold(model: &ContinuousModel, dt_s: f64) -> DiscreteModel {
    const N: usize = NX + NU;
    let mut M = SMatrix::<f64, N, N>::zeros();
    M.fixed_view_mut::<NX, NX>(0, 0)
        .copy_from(&(model.A * dt_s));
    M.fixed_view_mut::<NX, NU>(0, NX)
        .copy_from(&(model.B * dt_s));
    let E = expm(&M);
    DiscreteModel {
        A: E.fixed_view::<NX, NX>(0, 0).into_owned(),
        B: E.fixed_view::<NX, NU>(0, NX).into_owned(),
        dt_s,
    }
}

/// ZOH discretization of a disturbance input G (w held over the step) together with the
/// model: the block G_d of exp([A G; 0 0] dt).
pub fn zero_order_hold_disturbance(
    model: &ContinuousModel,
    G: &SMatrix<f64, NX, NW>,
    dt_s: f64,
) -> SMatrix<f64, NX, NW> {
    const N: usize = NX + NW;
    let mut M = SMatrix::<f64, N, N>::zeros();
    M.fixed_view_mut::<NX, NX>(0, 0)
        .copy_from(&(model.A * dt_s));
    M.fixed_view_mut::<NX, NW>(0, NX).copy_from(&(G * dt_s));
    expm(&M).fixed_view::<NX, NW>(0, NX).into_owned()
}

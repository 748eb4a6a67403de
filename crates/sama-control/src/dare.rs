//! The discrete algebraic Riccati equation and the infinite-horizon LQR gain (paper §III-A: the
//! ancillary gain K and the terminal cost P of eq. 3).
//!
//! ```text
//! P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q,        K = −(R + BᵀPB)⁻¹ BᵀPA
//! ```
//!
//! so that u = K x and A_K = A + BK is Schur stable (the paper's sign convention, eq. 4).
//! Solved by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005), which converges
//! quadratically even when the closed loop is slow (poles near 1 at a 2 ms step), where plain
//! Riccati iteration needs thousands of steps. Checked against scipy's `solve_discrete_are`.
#![allow(non_snake_case)]

use nalgebra::{Const, DimMin, SMatrix};

/// Why the DARE could not be solved.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DareError {
    /// A matrix that must be invertible was singular (R, or I + G H in the iteration).
    #[error("singular matrix in the Riccati solve (is R positive definite?)")]
    Singular,
    /// The doubling iteration did not converge (is (A, B) stabilizable, (A, Q) detectable?).
    #[error("the Riccati iteration did not converge in {0} doublings")]
    NotConverged(usize),
}

/// The stabilizing solution P of the DARE for (A, B, Q, R) (N states, M inputs).
pub fn solve_dare<const N: usize, const M: usize>(
    A: &SMatrix<f64, N, N>,
    B: &SMatrix<f64, N, M>,
    Q: &SMatrix<f64, N, N>,
    R: &SMatrix<f64, M, M>,
) -> Result<SMatrix<f64, N, N>, DareError>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
    Const<M>: DimMin<Const<M>, Output = Const<M>>,
{
    const MAX_DOUBLINGS: usize = 60;
    let R_inv = R.try_inverse().ok_or(DareError::Singular)?;
    let I = SMatrix::<f64, N, N>::identity();
    let mut Ak = *A;
    let mut Gk = B * R_inv * B.transpose();
    let mut Hk = *Q;
    for _ in 0..MAX_DOUBLINGS {
        let W = (I + Gk * Hk).lu();
        let W_A = W.solve(&Ak).ok_or(DareError::Singular)?; // (I + G H)⁻¹ A
        let W_G = W.solve(&Gk).ok_or(DareError::Singular)?; // (I + G H)⁻¹ G
        let H_next = Hk + Ak.transpose() * Hk * W_A;
        let G_next = Gk + Ak * W_G * Ak.transpose();
        Ak *= W_A;
        let change = (H_next - Hk).abs().max();
        Hk = (H_next + H_next.transpose()) * 0.5;
        Gk = (G_next + G_next.transpose()) * 0.5;
        if change <= 1e-14 * Hk.abs().max() {
            return Ok(Hk);
        }
    }
    Err(DareError::NotConverged(MAX_DOUBLINGS))
}

/// The LQR gain K (u = K x) and the DARE solution P for (A, B, Q, R).
pub fn lqr<const N: usize, const M: usize>(
    A: &SMatrix<f64, N, N>,
    B: &SMatrix<f64, N, M>,
    Q: &SMatrix<f64, N, N>,
    R: &SMatrix<f64, M, M>,
) -> Result<(SMatrix<f64, M, N>, SMatrix<f64, N, N>), DareError>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
    Const<M>: DimMin<Const<M>, Output = Const<M>>,
{
    let P = solve_dare(A, B, Q, R)?;
    let S = R + B.transpose() * P * B;
    let K = -S
        .lu()
        .solve(&(B.transpose() * P * A))
        .ok_or(DareError::Singular)?;
    Ok((K, P))
}

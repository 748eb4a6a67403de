//! The same QP handed to Clarabel (a general conic interior-point solver): the test oracle of
//! [`crate::qp::RiccatiIpm`] and the expert's fallback when our solver does not converge.
//!
//! Decision vector z = (x̌_0, …, x̌_N, ǔ_0, …, ǔ_{N−1}); dynamics as a zero cone
//! (A x̌_i + B ǔ_i − x̌_{i+1} = −c), boxes as a nonnegative cone. Too slow for the loop (ms per
//! call, DESIGN.md §5), always correct.
#![allow(non_snake_case)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use nalgebra::SVector;

use crate::qp::{OcpQp, QpStatus};

/// The solution of [`solve_clarabel`].
#[derive(Debug, Clone)]
pub struct OracleSolution<const NX: usize, const NU: usize> {
    /// How Clarabel ended.
    pub status: QpStatus,
    /// x̌_0 … x̌_N.
    pub x: Vec<SVector<f64, NX>>,
    /// ǔ_0 … ǔ_{N−1}.
    pub u: Vec<SVector<f64, NU>>,
}

/// Solves `qp` with Clarabel at tight tolerances.
pub fn solve_clarabel<const NX: usize, const NU: usize>(
    qp: &OcpQp<NX, NU>,
) -> OracleSolution<NX, NU> {
    let n = qp.horizon();
    let nz = NX * (n + 1) + NU * n;
    let xi = |i: usize, j: usize| NX * i + j;
    let ui = |i: usize, j: usize| NX * (n + 1) + NU * i + j;

    // Objective: ½ zᵀ H z + qᵀ z (upper triangle of H).
    let (mut hi, mut hj, mut hv) = (Vec::new(), Vec::new(), Vec::new());
    let mut q = vec![0.0; nz];
    for i in 0..=n {
        let W = if i == n { &qp.P } else { &qp.Q };
        let g = -(W * qp.x_ref[i]);
        for r in 0..NX {
            q[xi(i, r)] = g[r];
            for c in r..NX {
                if W[(r, c)] != 0.0 {
                    hi.push(xi(i, r));
                    hj.push(xi(i, c));
                    hv.push(W[(r, c)]);
                }
            }
        }
    }
    let gu = -(qp.R * qp.u_ref);
    for i in 0..n {
        for r in 0..NU {
            q[ui(i, r)] = gu[r];
            for c in r..NU {
                if qp.R[(r, c)] != 0.0 {
                    hi.push(ui(i, r));
                    hj.push(ui(i, c));
                    hv.push(qp.R[(r, c)]);
                }
            }
        }
    }
    let H = CscMatrix::new_from_triplets(nz, nz, hi, hj, hv);

    // Constraints: A z + s = b.
    let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::new();
    let mut row = 0;
    for i in 0..n {
        for r in 0..NX {
            for c in 0..NX {
                if qp.A[(r, c)] != 0.0 {
                    ai.push(row + r);
                    aj.push(xi(i, c));
                    av.push(qp.A[(r, c)]);
                }
            }
            for c in 0..NU {
                if qp.B[(r, c)] != 0.0 {
                    ai.push(row + r);
                    aj.push(ui(i, c));
                    av.push(qp.B[(r, c)]);
                }
            }
            ai.push(row + r);
            aj.push(xi(i + 1, r));
            av.push(-1.0);
            b.push(-qp.c[r]);
        }
        row += NX;
    }
    let n_eq = row;
    let mut push_bound = |col: usize, sign: f64, value: f64| {
        ai.push(row);
        aj.push(col);
        av.push(sign);
        b.push(sign * value);
        row += 1;
    };
    for i in 0..=n {
        let (lo, hi) = qp.x_bounds(i);
        for j in 0..NX {
            if hi[j].is_finite() {
                push_bound(xi(i, j), 1.0, hi[j]);
            }
            if lo[j].is_finite() {
                push_bound(xi(i, j), -1.0, lo[j]);
            }
        }
    }
    for i in 0..n {
        for j in 0..NU {
            if qp.u_hi[j].is_finite() {
                push_bound(ui(i, j), 1.0, qp.u_hi[j]);
            }
            if qp.u_lo[j].is_finite() {
                push_bound(ui(i, j), -1.0, qp.u_lo[j]);
            }
        }
    }
    let m = row;
    let A = CscMatrix::new_from_triplets(m, nz, ai, aj, av);
    let cones = [ZeroConeT(n_eq), NonnegativeConeT(m - n_eq)];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-13,
        tol_gap_rel: 1e-13,
        tol_feas: 1e-12,
        ..DefaultSettings::default()
    };
    let zeros = OracleSolution {
        status: QpStatus::NumericalError,
        x: vec![SVector::zeros(); n + 1],
        u: vec![SVector::zeros(); n],
    };
    let Ok(mut solver) = DefaultSolver::new(&H, &q, &A, &b, &cones, settings) else {
        return zeros;
    };
    solver.solve();
    let status = match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => QpStatus::Solved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpStatus::Infeasible
        }
        SolverStatus::MaxIterations | SolverStatus::MaxTime => QpStatus::MaxIterations,
        _ => QpStatus::NumericalError,
    };
    let z = &solver.solution.x;
    OracleSolution {
        status,
        x: (0..=n)
            .map(|i| SVector::from_fn(|j, _| z[xi(i, j)]))
            .collect(),
        u: (0..n)
            .map(|i| SVector::from_fn(|j, _| z[ui(i, j)]))
            .collect(),
    }
}

//! One axis of the split hover QP ([`crate::split`]) condensed to a small dense QP and solved by
//! the dual active-set method of Goldfarb and Idnani.
//!
//! Eliminating the dynamics x̌_{i+1} = A x̌_i + B ǔ_i + c of an axis (D states, one input) leaves
//! the decision vector y = (x̌_0, ǔ_0 … ǔ_{N−1}) ∈ R^{D+N} and
//!
//! ```text
//! x̌_i = S_i y + d_i,   S_0 = [I 0],  S_{i+1} = A S_i + B e_{D+i}ᵀ,   d_0 = 0,  d_{i+1} = A d_i + c
//! min ½ yᵀH y + gᵀy,   H = Σ_{i<N} S_iᵀQ S_i + S_NᵀP S_N + R on the inputs
//! s.t. the boxes of x̌_0 and ǔ_i (bounds on entries of y) and of x̌_1 … x̌_N (rows of S_i)
//! ```
//!
//! H, its inverse Cholesky factor J = L⁻ᵀ and the rows of S_i depend only on (A, B, Q, R, P, N),
//! i.e. on the design, and are kept until those change; a solve computes the gradient g by one
//! backward (adjoint) pass and runs the active-set iterations from the previous solve's active
//! set (made dual feasible; cold, from y = −H⁻¹g). Each iteration adds the most violated
//! constraint and drops those whose multiplier would turn negative, keeping the QR factors of the active normals in J by Givens rotations
//! (D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly convex
//! quadratic programs", Math. Programming 27, 1983; the update formulas follow QuadProg++).
//! At hover the active set is small, so a solve costs a few dense passes over a (D+N)² matrix:
//! an order of magnitude below the interior point's dozen Riccati factorizations.
//!
//! The method is exact, not iterative: it ends at the optimum up to round-off. When it cannot
//! (linearly dependent active normals, the iteration limit, a failed factorization) it returns
//! a status other than Solved and [`crate::split`] solves the axis with the Riccati IPM instead.
#![allow(non_snake_case)]

use nalgebra::{SMatrix, SVector};

use crate::qp::{OcpQp, QpStatus};

/// The entries of the QP that the condensed matrices depend on.
#[derive(Debug, Clone, PartialEq)]
struct DesignKey<const D: usize> {
    A: SMatrix<f64, D, D>,
    B: SVector<f64, D>,
    Q: SMatrix<f64, D, D>,
    R: f64,
    P: SMatrix<f64, D, D>,
    horizon: usize,
}

impl<const D: usize> DesignKey<D> {
    fn of(qp: &OcpQp<D, 1>) -> Self {
        DesignKey {
            A: qp.A,
            B: qp.B.column(0).into_owned(),
            Q: qp.Q,
            R: qp.R[(0, 0)],
            P: qp.P,
            horizon: qp.horizon(),
        }
    }
}

/// A constraint violated by at most this (in the units of its unit-norm row) counts as met.
const TOL_FEASIBLE: f64 = 1e-9;

/// Goldfarb–Idnani on the condensed QP of one axis (D states, one input).
#[derive(Debug, Clone)]
pub struct ActiveSetAxis<const D: usize> {
    key: Option<DesignKey<D>>,
    /// Number of unknowns D + N.
    nv: usize,
    /// Rows S_i[k, :] for i = 1 … N, divided by their norms, row-major (N·D rows of nv).
    rows: Vec<f64>,
    /// The norms of those rows.
    row_norm: Vec<f64>,
    /// J = L⁻ᵀ of H = L Lᵀ, column-major nv × nv (upper triangular).
    J0: Vec<f64>,
    // ---- per solve ----
    /// The working J (its columns rotated as constraints enter and leave).
    J: Vec<f64>,
    /// Upper-triangular R of the QR factors of the active normals, column-major nv × nv.
    Rf: Vec<f64>,
    g: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    d: Vec<f64>,
    r: Vec<f64>,
    np: Vec<f64>,
    /// Multipliers of the active constraints (and of the one being added, at index `iq`).
    u: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    /// The active set of the last successful solve of this design: the next solve's start.
    warm: Vec<usize>,
    /// Slacks of every constraint, per unit-norm row.
    slack: Vec<f64>,
    /// The affine trajectory d_i (y = 0) and the states of the current y.
    d_traj: Vec<SVector<f64, D>>,
    xs: Vec<SVector<f64, D>>,
    us: Vec<SVector<f64, 1>>,
    // the bounds of the current problem
    x0_lo: SVector<f64, D>,
    x0_hi: SVector<f64, D>,
    x_lo: SVector<f64, D>,
    x_hi: SVector<f64, D>,
    u_lo: f64,
    u_hi: f64,
    iterations: usize,
}

/// The condensed Hessian H (column-major, (D+N)²) from the backward recursion
/// Λ_{N−1} = P, Λ_{k−1} = Q + AᵀΛ_kA (Λ_k = Σ_{i>k} (A^{i−1−k})ᵀW_iA^{i−1−k}, W_N = P):
/// H[ǔ_j, ǔ_k] = Γ_{k−j}ᵀΛ_kB (+ R on the diagonal) for j ≤ k, H[x̌_0, ǔ_k] = (A^{k+1})ᵀΛ_kB,
/// H[x̌_0, x̌_0] = Q + AᵀΛ_0A. O(N²D + ND³) instead of the O(N³D) of Σ S_iᵀW_iS_i.
fn hessian<const D: usize>(
    k: &DesignKey<D>,
    gamma: &[SVector<f64, D>],
    pow: &[SMatrix<f64, D, D>],
) -> Vec<f64> {
    let n = k.horizon;
    let nv = D + n;
    let mut H = vec![0.0; nv * nv];
    let mut lam = k.P;
    let mut x0x0 = k.Q;
    for kk in (0..n).rev() {
        let v = lam * k.B; // Λ_k B
        for j in 0..=kk {
            let h = gamma[kk - j].dot(&v);
            H[(D + kk) * nv + D + j] = h;
            H[(D + j) * nv + D + kk] = h;
        }
        H[(D + kk) * nv + D + kk] += k.R;
        let c = pow[kk + 1].transpose() * v;
        for r in 0..D {
            H[(D + kk) * nv + r] = c[r];
            H[r * nv + D + kk] = c[r];
        }
        x0x0 = k.Q + k.A.transpose() * lam * k.A;
        lam = x0x0;
    }
    for c in 0..D {
        for r in 0..D {
            H[c * nv + r] = x0x0[(r, c)];
        }
    }
    H
}

/// The Givens rotation that maps (a, b) to (h, 0), in the form QuadProg++ uses: cosine ≥ 0
/// and the second output written as ν (t₁ + t₁') − t₂ with ν = s / (1 + c).
#[derive(Debug, Clone, Copy)]
struct Givens {
    c: f64,
    s: f64,
    xny: f64,
    /// ±√(a² + b²), the new first entry.
    h: f64,
}

impl Givens {
    /// None when a = b = 0 (nothing to rotate).
    fn zeroing(a: f64, b: f64) -> Option<Self> {
        let h = (a * a + b * b).sqrt();
        if h == 0.0 {
            return None;
        }
        let (c, s) = (a / h, b / h);
        let (c, s, h) = if c < 0.0 { (-c, -s, -h) } else { (c, s, h) };
        Some(Givens {
            c,
            s,
            xny: s / (1.0 + c),
            h,
        })
    }

    /// The pair (t₁, t₂) rotated.
    fn apply(&self, t1: f64, t2: f64) -> (f64, f64) {
        let a = t1 * self.c + t2 * self.s;
        (a, self.xny * (t1 + a) - t2)
    }

    /// Rotates columns `j` and `j + 1` of the column-major n × n matrix `m`.
    fn apply_to_columns(&self, m: &mut [f64], n: usize, j: usize) {
        let (left, right) = m.split_at_mut((j + 1) * n);
        for (a, b) in left[j * n..].iter_mut().zip(&mut right[..n]) {
            (*a, *b) = self.apply(*a, *b);
        }
    }
}

impl<const D: usize> Default for ActiveSetAxis<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const D: usize> ActiveSetAxis<D> {
    /// A solver with nothing condensed yet.
    pub fn new() -> Self {
        let z = SVector::zeros();
        ActiveSetAxis {
            key: None,
            nv: 0,
            rows: Vec::new(),
            row_norm: Vec::new(),
            J0: Vec::new(),
            J: Vec::new(),
            Rf: Vec::new(),
            g: Vec::new(),
            y: Vec::new(),
            z: Vec::new(),
            d: Vec::new(),
            r: Vec::new(),
            np: Vec::new(),
            u: Vec::new(),
            active: Vec::new(),
            is_active: Vec::new(),
            warm: Vec::new(),
            slack: Vec::new(),
            d_traj: Vec::new(),
            xs: Vec::new(),
            us: Vec::new(),
            x0_lo: z,
            x0_hi: z,
            x_lo: z,
            x_hi: z,
            u_lo: 0.0,
            u_hi: 0.0,
            iterations: 0,
        }
    }

    /// Forgets the warm start (the next solve starts from the unconstrained minimum).
    pub fn reset(&mut self) {
        self.warm.clear();
    }

    /// Active-set iterations (constraints added or dropped) of the last solve.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// x̌_0 … x̌_N of the last successful solve.
    pub fn states(&self) -> &[SVector<f64, D>] {
        &self.xs
    }

    /// ǔ_0 … ǔ_{N−1} of the last successful solve.
    pub fn inputs(&self) -> &[SVector<f64, 1>] {
        &self.us
    }

    /// Solves the axis QP `qp` (a [`crate::split::sub_qp`]).
    pub fn solve(&mut self, qp: &OcpQp<D, 1>) -> QpStatus {
        self.iterations = 0;
        let n = qp.horizon();
        if n == 0 || qp.has_empty_box() {
            return QpStatus::Infeasible;
        }
        let key = DesignKey::of(qp);
        if self.key.as_ref() != Some(&key) {
            // the warm start stays: constraint ids mean the same bound at the same stage, and
            // the start is only a guess (factorized and made dual feasible before use)
            if self.key.as_ref().map(|k| k.horizon) != Some(n) {
                self.warm.clear();
            }
            self.key = None;
            if !self.condense(&key) {
                return QpStatus::NumericalError;
            }
            self.key = Some(key);
        }
        self.x0_lo = qp.x0_lo;
        self.x0_hi = qp.x0_hi;
        self.x_lo = qp.x_lo;
        self.x_hi = qp.x_hi;
        self.u_lo = qp.u_lo[0];
        self.u_hi = qp.u_hi[0];
        self.gradient(qp);
        let status = self.iterate(qp);
        if status == QpStatus::Solved {
            self.trajectory(qp);
        }
        status
    }

    /// H, J = L⁻ᵀ and the normalized state rows for a new design; false if H is not positive
    /// definite.
    fn condense(&mut self, k: &DesignKey<D>) -> bool {
        let n = k.horizon;
        let nv = D + n;
        self.nv = nv;
        // Γ_m = A^m B and the powers A^i, i = 0 … N
        let mut gamma = Vec::with_capacity(n);
        let mut g = k.B;
        for _ in 0..n {
            gamma.push(g);
            g = k.A * g;
        }
        let mut pow = Vec::with_capacity(n + 1);
        let mut a = SMatrix::<f64, D, D>::identity();
        for _ in 0..=n {
            pow.push(a);
            a = k.A * a;
        }
        let H = hessian(k, &gamma, &pow);
        // Cholesky H = L Lᵀ (L lower, column-major, in place of H's lower triangle)
        let mut L = H;
        for j in 0..nv {
            let mut djj = L[j * nv + j];
            for m in 0..j {
                djj -= L[m * nv + j] * L[m * nv + j];
            }
            if djj.is_nan() || djj <= 0.0 || !djj.is_finite() {
                return false;
            }
            let ljj = djj.sqrt();
            L[j * nv + j] = ljj;
            for r in j + 1..nv {
                let mut v = L[j * nv + r];
                for m in 0..j {
                    v -= L[m * nv + r] * L[m * nv + j];
                }
                L[j * nv + r] = v / ljj;
            }
        }
        // J = L⁻ᵀ: solve L X = I column by column (X = L⁻¹, lower), then J = Xᵀ
        self.J0.clear();
        self.J0.resize(nv * nv, 0.0);
        let mut x = vec![0.0; nv];
        for c in 0..nv {
            for r in 0..nv {
                let mut v = if r == c { 1.0 } else { 0.0 };
                for m in c..r {
                    v -= L[m * nv + r] * x[m];
                }
                x[r] = if r < c { 0.0 } else { v / L[r * nv + r] };
            }
            // column c of X is row c of J
            for (r, &xr) in x.iter().enumerate() {
                self.J0[r * nv + c] = xr;
            }
        }
        // the state rows of i = 1 … N (S_i = [A^i, Γ_{i−1}, …, Γ_0, 0 …]), normalized
        self.rows.clear();
        self.row_norm.clear();
        let mut row = vec![0.0; nv];
        for i in 1..=n {
            for r in 0..D {
                row.fill(0.0);
                for c in 0..D {
                    row[c] = pow[i][(r, c)];
                }
                for j in 0..i {
                    row[D + j] = gamma[i - 1 - j][r];
                }
                let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm.is_nan() || norm <= 0.0 {
                    return false;
                }
                self.row_norm.push(norm);
                self.rows.extend(row.iter().map(|v| v / norm));
            }
        }
        let m = 2 * nv + 2 * n * D;
        for v in [
            &mut self.J,
            &mut self.Rf,
            &mut self.g,
            &mut self.y,
            &mut self.z,
            &mut self.d,
            &mut self.r,
            &mut self.np,
        ] {
            v.resize(nv, 0.0);
        }
        self.J.resize(nv * nv, 0.0);
        self.Rf.resize(nv * nv, 0.0);
        self.u.resize(nv + 1, 0.0);
        self.slack.resize(m, 0.0);
        self.is_active.resize(m, false);
        self.active.reserve(nv + 1);
        true
    }

    /// g of the condensed cost and the affine trajectory d_i, by the adjoint recursion
    /// λ_N = P(d_N − r_N), λ_i = Q(d_i − r_i) + Aᵀλ_{i+1}, g_{ǔ_i} = Bᵀλ_{i+1} − R u_r, g_{x̌_0} = λ_0.
    fn gradient(&mut self, qp: &OcpQp<D, 1>) {
        let n = qp.horizon();
        self.d_traj.clear();
        let mut d = SVector::<f64, D>::zeros();
        self.d_traj.push(d);
        for _ in 0..n {
            d = qp.A * d + qp.c;
            self.d_traj.push(d);
        }
        let ru = qp.R[(0, 0)] * qp.u_ref[0];
        let mut lam = qp.P * (self.d_traj[n] - qp.x_ref[n]);
        for i in (0..n).rev() {
            self.g[D + i] = qp.B.column(0).dot(&lam) - ru;
            lam = qp.Q * (self.d_traj[i] - qp.x_ref[i]) + qp.A.transpose() * lam;
        }
        for j in 0..D {
            self.g[j] = lam[j];
        }
    }

    /// Number of constraints: the two sides of each entry of y, then of each state row.
    fn constraint_count(&self) -> usize {
        self.slack.len()
    }

    /// Fills `np` with the unit normal of constraint `id` (the constraint is npᵀy ≥ b).
    fn normal(&mut self, id: usize) {
        let nv = self.nv;
        let sign = if id % 2 == 0 { 1.0 } else { -1.0 };
        self.np.fill(0.0);
        if id < 2 * nv {
            self.np[id / 2] = sign;
        } else {
            let row = (id - 2 * nv) / 2;
            for (o, &v) in self.np.iter_mut().zip(&self.rows[row * nv..(row + 1) * nv]) {
                *o = sign * v;
            }
        }
    }

    /// The bounds of the quantity that constraint `id` limits and how it is written in the
    /// unit-norm row: (lo, hi, shift, scale) with the quantity = scale · (row · y) + shift
    /// (an entry of y: shift 0, scale 1; the state x̌_i,k: d_i,k and the row's norm).
    fn bound(&self, id: usize) -> (f64, f64, f64, f64) {
        let nv = self.nv;
        if id < 2 * nv {
            let j = id / 2;
            if j < D {
                (self.x0_lo[j], self.x0_hi[j], 0.0, 1.0)
            } else {
                (self.u_lo, self.u_hi, 0.0, 1.0)
            }
        } else {
            let row = (id - 2 * nv) / 2;
            let (i, k) = (row / D + 1, row % D);
            (
                self.x_lo[k],
                self.x_hi[k],
                self.d_traj[i][k],
                self.row_norm[row],
            )
        }
    }

    /// The slack of constraint `id` at the current y (negative: violated).
    fn slack_of(&self, id: usize) -> f64 {
        let nv = self.nv;
        let (lo, hi, shift, scale) = self.bound(id);
        let v = if id < 2 * nv {
            self.y[id / 2]
        } else {
            let row = (id - 2 * nv) / 2;
            self.rows[row * nv..(row + 1) * nv]
                .iter()
                .zip(&self.y)
                .map(|(a, b)| a * b)
                .sum()
        };
        let x = v * scale + shift;
        let s = if id % 2 == 0 { x - lo } else { hi - x };
        s / scale
    }

    /// All slacks at the current y: the boxes of y directly, the states by simulating the
    /// dynamics from x̌_0 (cheaper than the rows: N·D² instead of N·D·(D+N)).
    fn all_slacks(&mut self, A: &SMatrix<f64, D, D>, B: &SVector<f64, D>, c: &SVector<f64, D>) {
        let nv = self.nv;
        for id in 0..2 * nv {
            self.slack[id] = self.slack_of(id);
        }
        let mut x = SVector::<f64, D>::from_fn(|j, _| self.y[j]);
        for i in 1..=nv - D {
            x = A * x + B * self.y[D + i - 1] + c;
            for k in 0..D {
                let row = (i - 1) * D + k;
                let inv = 1.0 / self.row_norm[row];
                self.slack[2 * nv + 2 * row] = (x[k] - self.x_lo[k]) * inv;
                self.slack[2 * nv + 2 * row + 1] = (self.x_hi[k] - x[k]) * inv;
            }
        }
    }

    /// The Goldfarb–Idnani iterations, started from the previous active set.
    fn iterate(&mut self, qp: &OcpQp<D, 1>) -> QpStatus {
        let nv = self.nv;
        let B = qp.B.column(0).into_owned();
        self.J.copy_from_slice(&self.J0);
        self.Rf.fill(0.0);
        self.active.clear();
        self.is_active.fill(false);
        let mut iq = 0usize;
        let mut r_norm = 1.0_f64;
        // warm start: the previous solve's active set, factorized without moving y
        let warm = std::mem::take(&mut self.warm);
        for &id in &warm {
            if !self.rhs(id).is_finite() {
                continue;
            }
            self.normal(id);
            self.jt_np();
            if self.free_part(iq).is_none() {
                continue;
            }
            self.active.push(id);
            self.is_active[id] = true;
            if !self.add_constraint(&mut iq, &mut r_norm) {
                self.drop_constraint(iq - 1, &mut iq);
            }
        }
        self.warm = warm;
        // the minimizer on that set and its multipliers; drop the negative ones (a dual
        // feasible start, as the method needs; cold: y = −J Jᵀ g)
        loop {
            self.equality_solution(iq);
            let mut l = usize::MAX;
            let mut most = 0.0;
            for k in 0..iq {
                if self.u[k] < most {
                    most = self.u[k];
                    l = k;
                }
            }
            if l == usize::MAX {
                break;
            }
            self.drop_constraint(l, &mut iq);
        }
        let max_iterations = 20 * nv + 100;
        loop {
            // step 1: the most violated constraint
            self.all_slacks(&qp.A, &B, &qp.c);
            let mut ip = usize::MAX;
            let mut worst = -TOL_FEASIBLE;
            for id in 0..self.constraint_count() {
                let s = self.slack[id];
                if s.is_nan() {
                    return QpStatus::NumericalError;
                }
                if s < worst && !self.is_active[id] {
                    worst = s;
                    ip = id;
                }
            }
            if ip == usize::MAX {
                self.warm.clear();
                self.warm.extend_from_slice(&self.active);
                return QpStatus::Solved;
            }
            self.normal(ip);
            self.u[iq] = 0.0;
            let mut s_p = self.slack[ip];
            // step 2: move towards meeting ip, dropping constraints on the way
            loop {
                self.iterations += 1;
                if self.iterations > max_iterations {
                    return QpStatus::MaxIterations;
                }
                // d = Jᵀ n_p, z = J₂ d₂ (the primal direction), r = R⁻¹ d₁ (the dual one)
                self.jt_np();
                self.z.fill(0.0);
                for j in iq..nv {
                    let dj = self.d[j];
                    for (zr, &jr) in self.z.iter_mut().zip(&self.J[j * nv..(j + 1) * nv]) {
                        *zr += jr * dj;
                    }
                }
                for i in (0..iq).rev() {
                    let mut v = self.d[i];
                    for j in i + 1..iq {
                        v -= self.Rf[j * nv + i] * self.r[j];
                    }
                    self.r[i] = v / self.Rf[i * nv + i];
                }
                // partial step: the first active multiplier to reach zero
                let mut t1 = f64::INFINITY;
                let mut l = usize::MAX;
                for k in 0..iq {
                    if self.r[k] > 0.0 {
                        let t = self.u[k] / self.r[k];
                        if t < t1 {
                            t1 = t;
                            l = k;
                        }
                    }
                }
                // full step: ip met (zᵀn_p = |d₂|²)
                let t2 = self.free_part(iq).map_or(f64::INFINITY, |zn| -s_p / zn);
                let t = t1.min(t2);
                if t == f64::INFINITY {
                    return QpStatus::Infeasible;
                }
                for k in 0..iq {
                    self.u[k] -= t * self.r[k];
                }
                self.u[iq] += t;
                if t2 == f64::INFINITY {
                    // n_p depends on the active normals: a dual step, then drop l
                    self.drop_constraint(l, &mut iq);
                    continue;
                }
                for (yr, zr) in self.y.iter_mut().zip(&self.z) {
                    *yr += t * zr;
                }
                if t2 <= t1 {
                    if !self.add_constraint(&mut iq, &mut r_norm) {
                        return QpStatus::NumericalError;
                    }
                    self.active.push(ip);
                    self.is_active[ip] = true;
                    break;
                }
                self.drop_constraint(l, &mut iq);
                s_p = self.slack_of(ip);
            }
        }
    }

    /// |d₂|² = zᵀn_p, the part of n_p outside the span of the `iq` active normals; None when
    /// n_p depends on them (to round-off).
    fn free_part(&self, iq: usize) -> Option<f64> {
        let d_all: f64 = self.d.iter().map(|v| v * v).sum();
        let zn: f64 = self.d[iq..].iter().map(|v| v * v).sum();
        (zn > 1e-14 * d_all).then_some(zn)
    }

    /// d = Jᵀ n_p.
    fn jt_np(&mut self) {
        let nv = self.nv;
        for j in 0..nv {
            let col = &self.J[j * nv..(j + 1) * nv];
            self.d[j] = col.iter().zip(&self.np).map(|(a, b)| a * b).sum();
        }
    }

    /// The right-hand side b of constraint `id` (n_pᵀy ≥ b); infinite for an infinite bound.
    fn rhs(&self, id: usize) -> f64 {
        let (lo, hi, shift, scale) = self.bound(id);
        if id % 2 == 0 {
            (lo - shift) / scale
        } else {
            -(hi - shift) / scale
        }
    }

    /// The minimizer of the QP with the `iq` active constraints as equalities, and their
    /// multipliers: with J = [J₁ J₂] and JᵀN = [R; 0], v = R⁻ᵀb, y = J₁v − J₂J₂ᵀg and
    /// u = R⁻¹(v + J₁ᵀg) (from Hy + g = Nu, Nᵀy = b and H⁻¹ = JJᵀ).
    fn equality_solution(&mut self, iq: usize) {
        let nv = self.nv;
        // t = Jᵀg into d, v = R⁻ᵀb into r
        for j in 0..nv {
            let col = &self.J[j * nv..(j + 1) * nv];
            self.d[j] = col.iter().zip(&self.g).map(|(a, b)| a * b).sum();
        }
        for i in 0..iq {
            let mut v = self.rhs(self.active[i]);
            for j in 0..i {
                v -= self.Rf[i * nv + j] * self.r[j];
            }
            self.r[i] = v / self.Rf[i * nv + i];
        }
        self.y.fill(0.0);
        for j in 0..nv {
            let w = if j < iq { self.r[j] } else { -self.d[j] };
            for (yr, &jr) in self.y.iter_mut().zip(&self.J[j * nv..(j + 1) * nv]) {
                *yr += jr * w;
            }
        }
        for i in (0..iq).rev() {
            let mut v = self.r[i] + self.d[i];
            for j in i + 1..iq {
                v -= self.Rf[j * nv + i] * self.u[j];
            }
            self.u[i] = v / self.Rf[i * nv + i];
        }
        self.u[iq] = 0.0;
    }

    /// Appends the constraint whose d = Jᵀn_p is in `d`: rotates d₂ into its first entry
    /// (and J's columns alike) and stores d₁ as R's new column. False if n_p depends on the
    /// active normals.
    fn add_constraint(&mut self, iq: &mut usize, r_norm: &mut f64) -> bool {
        let nv = self.nv;
        for j in (*iq + 1..nv).rev() {
            let Some(rot) = Givens::zeroing(self.d[j - 1], self.d[j]) else {
                continue;
            };
            self.d[j - 1] = rot.h;
            self.d[j] = 0.0;
            rot.apply_to_columns(&mut self.J, nv, j - 1);
        }
        *iq += 1;
        let col = *iq - 1;
        for i in 0..*iq {
            self.Rf[col * nv + i] = self.d[i];
        }
        let diag = self.d[col].abs();
        if diag <= f64::EPSILON * *r_norm {
            return false;
        }
        *r_norm = r_norm.max(diag);
        true
    }

    /// Removes the `l`-th active constraint: shifts R's columns and the multipliers, then
    /// restores R's triangle by Givens rotations applied to J as well.
    fn drop_constraint(&mut self, l: usize, iq: &mut usize) {
        let nv = self.nv;
        let id = self.active.remove(l);
        self.is_active[id] = false;
        for i in l..*iq - 1 {
            self.u[i] = self.u[i + 1];
            for j in 0..nv {
                self.Rf[i * nv + j] = self.Rf[(i + 1) * nv + j];
            }
        }
        self.u[*iq - 1] = self.u[*iq];
        self.u[*iq] = 0.0;
        for j in 0..nv {
            self.Rf[(*iq - 1) * nv + j] = 0.0;
        }
        *iq -= 1;
        for j in l..*iq {
            let Some(rot) = Givens::zeroing(self.Rf[j * nv + j], self.Rf[j * nv + j + 1]) else {
                continue;
            };
            self.Rf[j * nv + j] = rot.h;
            self.Rf[j * nv + j + 1] = 0.0;
            for k in j + 1..*iq {
                let (a, b) = rot.apply(self.Rf[k * nv + j], self.Rf[k * nv + j + 1]);
                self.Rf[k * nv + j] = a;
                self.Rf[k * nv + j + 1] = b;
            }
            rot.apply_to_columns(&mut self.J, nv, j);
        }
    }

    /// x̌_i and ǔ_i of the solution y.
    fn trajectory(&mut self, qp: &OcpQp<D, 1>) {
        let n = qp.horizon();
        self.xs.clear();
        self.us.clear();
        let mut x = SVector::<f64, D>::from_fn(|j, _| self.y[j]);
        self.xs.push(x);
        for i in 0..n {
            let u = SVector::<f64, 1>::new(self.y[D + i]);
            x = qp.A * x + qp.B * u + qp.c;
            self.us.push(u);
            self.xs.push(x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::solve_clarabel;
    use sama_sim::process::{seeded_rng, uniform};

    /// A random axis QP: a chain of integrators with damping and random weights, bounds that
    /// bind on some draws and a reference that pulls against them.
    fn random_qp(rng: &mut impl FnMut(f64, f64) -> f64, n: usize) -> OcpQp<4, 1> {
        let dt = 0.04;
        let mut qp = OcpQp::<4, 1>::zeros(n);
        qp.A = SMatrix::<f64, 4, 4>::identity();
        for i in 0..3 {
            qp.A[(i, i + 1)] = dt * rng(0.5, 2.0);
        }
        qp.A[(3, 3)] = 1.0 - rng(0.0, 0.1);
        qp.B = SVector::<f64, 4>::new(0.0, 0.0, 1e-3, dt * rng(1.0, 20.0));
        qp.c = SVector::<f64, 4>::from_fn(|_, _| rng(-1e-3, 1e-3));
        qp.Q = SMatrix::from_diagonal(&SVector::<f64, 4>::new(
            rng(1.0, 1000.0),
            rng(0.1, 10.0),
            rng(0.1, 10.0),
            0.1,
        ));
        qp.R = SMatrix::<f64, 1, 1>::new(rng(0.1, 10.0));
        qp.P = qp.Q * 10.0;
        for (i, r) in qp.x_ref.iter_mut().enumerate() {
            *r = SVector::<f64, 4>::new(0.05 * i as f64, 0.5, 0.0, 0.0);
        }
        qp.u_ref = SVector::<f64, 1>::new(rng(-0.2, 0.2));
        let x = SVector::<f64, 4>::from_fn(|_, _| rng(-0.5, 0.5));
        let z = SVector::<f64, 4>::from_fn(|_, _| rng(0.0, 0.05));
        qp.x_lo = SVector::<f64, 4>::new(-2.0, -0.6, -0.6, -2.0) * rng(0.5, 1.5);
        qp.x_hi = SVector::<f64, 4>::new(1.0, 0.6, 0.6, 2.0) * rng(0.5, 1.5);
        qp.x0_lo = (x - z).sup(&qp.x_lo);
        qp.x0_hi = (x + z).inf(&qp.x_hi);
        let u = rng(0.2, 2.0);
        qp.u_lo = SVector::<f64, 1>::new(-u);
        qp.u_hi = SVector::<f64, 1>::new(u);
        qp
    }

    #[test]
    fn hessian_recursion_equals_the_sum_over_stages() {
        let mut g = seeded_rng(3, 0);
        let qp = random_qp(&mut |lo, hi| uniform(&mut g, lo, hi), 7);
        let key = DesignKey::of(&qp);
        let (n, nv) = (7, 11);
        let gamma: Vec<_> = (0..n).map(|m| qp.A.pow(m as u32) * qp.B).collect();
        let pow: Vec<_> = (0..=n).map(|m| qp.A.pow(m as u32)).collect();
        let H = hessian(&key, &gamma, &pow);
        // Σ S_iᵀ W_i S_i with S_i built column by column
        let mut worst = 0.0_f64;
        for r in 0..nv {
            for c in 0..nv {
                let col = |i: usize, v: usize| -> SVector<f64, 4> {
                    if v < 4 {
                        pow[i].column(v).into_owned()
                    } else if v - 4 < i {
                        gamma[i - 1 - (v - 4)]
                    } else {
                        SVector::zeros()
                    }
                };
                let mut h = if r == c && r >= 4 { key.R } else { 0.0 };
                for i in 0..=n {
                    let W = if i < n { &key.Q } else { &key.P };
                    h += col(i, r).dot(&(W * col(i, c)));
                }
                worst = worst.max((H[c * nv + r] - h).abs() / h.abs().max(1.0));
            }
        }
        assert!(worst < 1e-12, "{worst:e}");
    }

    #[test]
    fn active_set_matches_clarabel_on_random_axis_qps() {
        let mut g = seeded_rng(11, 0);
        let mut rng = |lo, hi| uniform(&mut g, lo, hi);
        let mut solver = ActiveSetAxis::<4>::new();
        let (mut solved, mut active, mut worst_u0, mut worst_obj) = (0, 0, 0.0_f64, 0.0_f64);
        for k in 0..300 {
            let qp = random_qp(&mut rng, 5 + k % 21);
            let oracle = solve_clarabel(&qp);
            let ours = solver.solve(&qp);
            if oracle.status != QpStatus::Solved {
                assert_ne!(
                    ours,
                    QpStatus::Solved,
                    "case {k}: Clarabel says {:?}",
                    oracle.status
                );
                continue;
            }
            assert_eq!(ours, QpStatus::Solved, "case {k}");
            solved += 1;
            if solver.iterations() > 0 {
                active += 1;
            }
            let range = qp.u_hi[0] - qp.u_lo[0];
            worst_u0 = worst_u0.max((solver.inputs()[0][0] - oracle.u[0][0]).abs() / range);
            let (fo, fc) = (
                qp.objective(solver.states(), solver.inputs()),
                qp.objective(&oracle.x, &oracle.u),
            );
            worst_obj = worst_obj.max((fo - fc) / fc.abs().max(1.0));
        }
        assert!(
            solved >= 250 && active >= 100,
            "{solved} solved, {active} with active bounds"
        );
        assert!(worst_u0 < 1e-5, "u0 off by {worst_u0:e} of the input range");
        assert!(
            worst_obj < 1e-8,
            "objective above Clarabel's by {worst_obj:e}"
        );
    }
}

//! The RTMPC optimal control problem as a box-constrained QP (paper eq. 3–5) and a
//! structure-exploiting Riccati interior-point solver for it.
//!
//! The problem, for a time-invariant affine model and a horizon N:
//!
//! ```text
//! min  Σ_{i<N} ½(x̌_i − r_i)ᵀQ(x̌_i − r_i) + ½(ǔ_i − u_r)ᵀR(ǔ_i − u_r) + ½(x̌_N − r_N)ᵀP(x̌_N − r_N)
//! s.t. x̌_{i+1} = A x̌_i + B ǔ_i + c,            i = 0 … N−1
//!      x0_lo ≤ x̌_0 ≤ x0_hi                     (x_t ∈ x̌_0 ⊕ Z and x̌_0 ∈ X ⊖ Z, eq. 5)
//!      x_lo ≤ x̌_i ≤ x_hi,  u_lo ≤ ǔ_i ≤ u_hi    (X ⊖ Z and U ⊖ KZ, eq. 5)
//! ```
//!
//! x̌_0 is a decision variable (the free initial state of tube MPC). Infinite bounds are allowed
//! and ignored.
//!
//! # Solver
//!
//! A primal-dual interior-point method with Mehrotra's predictor-corrector, as HPIPM does: each
//! iteration eliminates slacks and multipliers of the boxes (adding the diagonal Σ = λ/s to the
//! Hessian), factorizes the resulting equality-constrained LQ problem once by a backward Riccati
//! recursion, and solves it twice (predictor and corrector) with vector-only passes. The cost per
//! iteration is linear in N. It is generic in the dimensions, so the same code solves the full
//! 12-state problem and the per-axis problems of [`crate::split`].
#![allow(non_snake_case)]

use nalgebra::{Cholesky, Const, SMatrix, SVector};

/// The QP of one RTMPC solve (see the module docs for the meaning of each field).
#[derive(Debug, Clone, PartialEq)]
pub struct OcpQp<const NX: usize, const NU: usize> {
    /// State matrix of the planning model.
    pub A: SMatrix<f64, NX, NX>,
    /// Input matrix of the planning model.
    pub B: SMatrix<f64, NX, NU>,
    /// Affine term (the known external force and torque, discretized).
    pub c: SVector<f64, NX>,
    /// Stage state weight.
    pub Q: SMatrix<f64, NX, NX>,
    /// Stage input weight.
    pub R: SMatrix<f64, NU, NU>,
    /// Terminal weight (the DARE solution).
    pub P: SMatrix<f64, NX, NX>,
    /// State references r_0 … r_N (N + 1 entries; the length sets the horizon).
    pub x_ref: Vec<SVector<f64, NX>>,
    /// Input reference u_r (the equilibrium input).
    pub u_ref: SVector<f64, NU>,
    /// Lower bound on x̌_0.
    pub x0_lo: SVector<f64, NX>,
    /// Upper bound on x̌_0.
    pub x0_hi: SVector<f64, NX>,
    /// Lower bound on x̌_1 … x̌_N.
    pub x_lo: SVector<f64, NX>,
    /// Upper bound on x̌_1 … x̌_N.
    pub x_hi: SVector<f64, NX>,
    /// Lower bound on every ǔ_i.
    pub u_lo: SVector<f64, NU>,
    /// Upper bound on every ǔ_i.
    pub u_hi: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> OcpQp<NX, NU> {
    /// An all-zero problem of horizon `n`, to be filled in place.
    pub fn zeros(n: usize) -> Self {
        OcpQp {
            A: SMatrix::zeros(),
            B: SMatrix::zeros(),
            c: SVector::zeros(),
            Q: SMatrix::zeros(),
            R: SMatrix::zeros(),
            P: SMatrix::zeros(),
            x_ref: vec![SVector::zeros(); n + 1],
            u_ref: SVector::zeros(),
            x0_lo: SVector::zeros(),
            x0_hi: SVector::zeros(),
            x_lo: SVector::zeros(),
            x_hi: SVector::zeros(),
            u_lo: SVector::zeros(),
            u_hi: SVector::zeros(),
        }
    }

    /// The horizon N.
    pub fn horizon(&self) -> usize {
        self.x_ref.len().saturating_sub(1)
    }

    /// Bounds of x̌_i.
    pub fn x_bounds(&self, i: usize) -> (&SVector<f64, NX>, &SVector<f64, NX>) {
        if i == 0 {
            (&self.x0_lo, &self.x0_hi)
        } else {
            (&self.x_lo, &self.x_hi)
        }
    }

    /// Whether some box is empty (a lower bound above its upper bound) or NaN: the QP is
    /// infeasible without any iteration. This is how an initial state outside X ⊕ Z shows.
    pub fn has_empty_box(&self) -> bool {
        let bad = |lo: f64, hi: f64| lo.is_nan() || hi.is_nan() || lo > hi;
        (0..NX).any(|j| bad(self.x0_lo[j], self.x0_hi[j]) || bad(self.x_lo[j], self.x_hi[j]))
            || (0..NU).any(|j| bad(self.u_lo[j], self.u_hi[j]))
    }

    /// The objective of a candidate (x̌, ǔ).
    pub fn objective(&self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) -> f64 {
        let n = self.horizon();
        let mut f = 0.0;
        for i in 0..n {
            let dx = x[i] - self.x_ref[i];
            let du = u[i] - self.u_ref;
            f += 0.5 * (dx.dot(&(self.Q * dx)) + du.dot(&(self.R * du)));
        }
        let dx = x[n] - self.x_ref[n];
        f + 0.5 * dx.dot(&(self.P * dx))
    }
}

/// How a QP solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Converged to the tolerances.
    Solved,
    /// The constraints cannot be met (an empty box, or multipliers diverging).
    Infeasible,
    /// The iteration limit was reached first.
    MaxIterations,
    /// A factorization failed or a NaN appeared.
    NumericalError,
}

impl QpStatus {
    /// Short name for reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            QpStatus::Solved => "solved",
            QpStatus::Infeasible => "infeasible",
            QpStatus::MaxIterations => "max_iterations",
            QpStatus::NumericalError => "numerical_error",
        }
    }
}

/// Tolerances and limits of [`RiccatiIpm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmSettings {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Tolerance on the stationarity, dynamics and bound residuals (∞-norm), relative to the
    /// largest bound multiplier (at least 1): the residuals cannot fall below the round-off of
    /// the terms that make them up.
    pub tol_residual: f64,
    /// Absolute tolerance on the mean complementarity μ = sᵀλ / m.
    pub tol_mu: f64,
    /// Fraction of the step to the boundary that is taken (τ < 1).
    pub step_fraction: f64,
    /// Multipliers above this mean the constraints cannot be met: status Infeasible.
    pub infeasible_multiplier: f64,
}

impl Default for IpmSettings {
    fn default() -> Self {
        IpmSettings {
            max_iterations: 50,
            tol_residual: 1e-10,
            tol_mu: 1e-14,
            step_fraction: 0.9999,
            infeasible_multiplier: 1e12,
        }
    }
}

/// The complementarity right-hand side of a direction.
#[derive(Debug, Clone, Copy)]
enum Rhs {
    /// Predictor: r_c = s∘λ.
    Affine,
    /// Mehrotra corrector: r_c = s∘λ + Δs_aff∘Δλ_aff − σμ.
    Corrector(f64),
    /// Pure centring: r_c = s∘λ − σμ (the safeguard when the corrector would raise μ).
    Centering(f64),
}

/// Slacks, multipliers and their steps of the two-sided box of one vector variable y:
/// y − lo = s_l ≥ 0, hi − y = s_u ≥ 0 with multipliers λ_l, λ_u ≥ 0. An entry with an infinite
/// bound is masked out: its mask is 0, its slack stays 1 and its multiplier 0, so every formula
/// below gives it no contribution without a branch.
#[derive(Debug, Clone, Copy)]
struct BoxDual<const D: usize> {
    /// 1 where the bound is finite, else 0.
    m_l: SVector<f64, D>,
    m_u: SVector<f64, D>,
    /// The bounds with infinite entries replaced by 0.
    lo: SVector<f64, D>,
    hi: SVector<f64, D>,
    s_l: SVector<f64, D>,
    s_u: SVector<f64, D>,
    l_l: SVector<f64, D>,
    l_u: SVector<f64, D>,
    // residuals r_sl = y − lo − s_l, r_su = hi − y − s_u
    r_l: SVector<f64, D>,
    r_u: SVector<f64, D>,
    // complementarity right-hand sides of the current solve
    rc_l: SVector<f64, D>,
    rc_u: SVector<f64, D>,
    // steps
    ds_l: SVector<f64, D>,
    ds_u: SVector<f64, D>,
    dl_l: SVector<f64, D>,
    dl_u: SVector<f64, D>,
}

impl<const D: usize> BoxDual<D> {
    fn new() -> Self {
        let z = SVector::<f64, D>::zeros();
        BoxDual {
            m_l: z,
            m_u: z,
            lo: z,
            hi: z,
            s_l: z,
            s_u: z,
            l_l: z,
            l_u: z,
            r_l: z,
            r_u: z,
            rc_l: z,
            rc_u: z,
            ds_l: z,
            ds_u: z,
            dl_l: z,
            dl_u: z,
        }
    }

    /// Starting slacks and multipliers for the primal point y (inside the box).
    fn init(&mut self, y: &SVector<f64, D>, lo: &SVector<f64, D>, hi: &SVector<f64, D>) {
        const MIN_SLACK: f64 = 1e-1;
        let finite = |v: f64| if v.is_finite() { 1.0 } else { 0.0 };
        self.m_l = lo.map(finite);
        self.m_u = hi.map(finite);
        self.lo = lo.map(|v| if v.is_finite() { v } else { 0.0 });
        self.hi = hi.map(|v| if v.is_finite() { v } else { 0.0 });
        for j in 0..D {
            // keep the start strictly inside, at most half-way across a two-sided box
            let floor = if self.m_l[j] * self.m_u[j] > 0.0 {
                MIN_SLACK.min(0.25 * (hi[j] - lo[j])).max(1e-8)
            } else {
                MIN_SLACK
            };
            self.s_l[j] = if self.m_l[j] > 0.0 {
                (y[j] - lo[j]).max(floor)
            } else {
                1.0
            };
            self.s_u[j] = if self.m_u[j] > 0.0 {
                (hi[j] - y[j]).max(floor)
            } else {
                1.0
            };
        }
        self.l_l = self.m_l;
        self.l_u = self.m_u;
    }

    fn residuals(&mut self, y: &SVector<f64, D>) {
        self.r_l = (y - self.lo - self.s_l).component_mul(&self.m_l);
        self.r_u = (self.hi - y - self.s_u).component_mul(&self.m_u);
    }

    /// λ_u − λ_l: the bound multipliers' part of the stationarity residual.
    fn multiplier_term(&self) -> SVector<f64, D> {
        self.l_u - self.l_l
    }

    /// Σ = λ_l / s_l + λ_u / s_u.
    fn sigma(&self) -> SVector<f64, D> {
        self.l_l.component_div(&self.s_l) + self.l_u.component_div(&self.s_u)
    }

    fn max_residual(&self) -> f64 {
        self.r_l.amax().max(self.r_u.amax())
    }

    /// Σ s∘λ over the active entries (masked entries have λ = 0).
    fn complementarity(&self) -> f64 {
        self.s_l.dot(&self.l_l) + self.s_u.dot(&self.l_u)
    }

    /// The number of finite bounds.
    fn count(&self) -> usize {
        (self.m_l.sum() + self.m_u.sum()) as usize
    }

    fn max_multiplier(&self) -> f64 {
        self.l_l.amax().max(self.l_u.amax())
    }

    /// Sets the complementarity right-hand side r_c of the next direction.
    fn set_rc(&mut self, rhs: Rhs) {
        let (sigma_mu, second_order) = match rhs {
            Rhs::Affine => (0.0, 0.0),
            Rhs::Corrector(sm) => (sm, 1.0),
            Rhs::Centering(sm) => (sm, 0.0),
        };
        let rc = |s: &SVector<f64, D>,
                  l: &SVector<f64, D>,
                  ds: &SVector<f64, D>,
                  dl: &SVector<f64, D>,
                  m: &SVector<f64, D>| {
            (s.component_mul(l) + ds.component_mul(dl) * second_order)
                .add_scalar(-sigma_mu)
                .component_mul(m)
        };
        self.rc_l = rc(&self.s_l, &self.l_l, &self.ds_l, &self.dl_l, &self.m_l);
        self.rc_u = rc(&self.s_u, &self.l_u, &self.ds_u, &self.dl_u, &self.m_u);
    }

    /// The boxes' part of the reduced gradient:
    /// (r_cl + λ_l r_sl)/s_l − (r_cu + λ_u r_su)/s_u.
    fn gradient_term(&self) -> SVector<f64, D> {
        (self.rc_l + self.l_l.component_mul(&self.r_l)).component_div(&self.s_l)
            - (self.rc_u + self.l_u.component_mul(&self.r_u)).component_div(&self.s_u)
    }

    /// Slack and multiplier steps from the primal step Δy.
    fn recover(&mut self, dy: &SVector<f64, D>) {
        self.ds_l = (dy + self.r_l).component_mul(&self.m_l);
        self.ds_u = (self.r_u - dy).component_mul(&self.m_u);
        self.dl_l = (-self.rc_l - self.l_l.component_mul(&self.ds_l)).component_div(&self.s_l);
        self.dl_u = (-self.rc_u - self.l_u.component_mul(&self.ds_u)).component_div(&self.s_u);
    }

    /// The largest α ≤ `alpha` that keeps s + αΔs ≥ 0 and λ + αΔλ ≥ 0 (masked steps are 0).
    fn max_step(&self, mut alpha: f64) -> f64 {
        for (v, dv) in [
            (&self.s_l, &self.ds_l),
            (&self.s_u, &self.ds_u),
            (&self.l_l, &self.dl_l),
            (&self.l_u, &self.dl_u),
        ] {
            for j in 0..D {
                if dv[j] < 0.0 {
                    alpha = alpha.min(-v[j] / dv[j]);
                }
            }
        }
        alpha
    }

    /// Σ (s + αΔs)(λ + αΔλ) over the active entries.
    fn trial_complementarity(&self, alpha: f64) -> f64 {
        (self.s_l + self.ds_l * alpha).dot(&(self.l_l + self.dl_l * alpha))
            + (self.s_u + self.ds_u * alpha).dot(&(self.l_u + self.dl_u * alpha))
    }

    fn apply(&mut self, alpha: f64) {
        self.s_l += self.ds_l * alpha;
        self.s_u += self.ds_u * alpha;
        self.l_l += self.dl_l * alpha;
        self.l_u += self.dl_u * alpha;
    }
}

/// The Riccati interior-point solver. Allocates its workspace once per horizon length; a solve
/// allocates nothing. Keeps the last solution to warm-start the next solve (shifted by one
/// stage, as the receding horizon moves).
#[derive(Debug, Clone)]
pub struct RiccatiIpm<const NX: usize, const NU: usize> {
    /// Settings.
    pub settings: IpmSettings,
    n: usize,
    warm: bool,
    x: Vec<SVector<f64, NX>>,
    u: Vec<SVector<f64, NU>>,
    nu: Vec<SVector<f64, NX>>,
    bx: Vec<BoxDual<NX>>,
    bu: Vec<BoxDual<NU>>,
    rx: Vec<SVector<f64, NX>>,
    ru: Vec<SVector<f64, NU>>,
    re: Vec<SVector<f64, NX>>,
    gx: Vec<SVector<f64, NX>>,
    gu: Vec<SVector<f64, NU>>,
    Pm: Vec<SMatrix<f64, NX, NX>>,
    S: Vec<SMatrix<f64, NU, NX>>,
    K: Vec<SMatrix<f64, NU, NX>>,
    /// R̄_i⁻¹ (from its Cholesky factor): applied once in the factorization and once per
    /// direction, a small matrix-vector product is cheaper than two triangular solves.
    Rbar_inv: Vec<SMatrix<f64, NU, NU>>,
    P0: Option<Cholesky<f64, Const<NX>>>,
    p: Vec<SVector<f64, NX>>,
    dx: Vec<SVector<f64, NX>>,
    du: Vec<SVector<f64, NU>>,
    dnu: Vec<SVector<f64, NX>>,
    iterations: usize,
}

impl<const NX: usize, const NU: usize> Default for RiccatiIpm<NX, NU> {
    fn default() -> Self {
        Self::new(IpmSettings::default())
    }
}

impl<const NX: usize, const NU: usize> RiccatiIpm<NX, NU> {
    /// A solver with `settings`; the workspace is sized at the first solve.
    pub fn new(settings: IpmSettings) -> Self {
        RiccatiIpm {
            settings,
            n: 0,
            warm: false,
            x: Vec::new(),
            u: Vec::new(),
            nu: Vec::new(),
            bx: Vec::new(),
            bu: Vec::new(),
            rx: Vec::new(),
            ru: Vec::new(),
            re: Vec::new(),
            gx: Vec::new(),
            gu: Vec::new(),
            Pm: Vec::new(),
            S: Vec::new(),
            K: Vec::new(),
            Rbar_inv: Vec::new(),
            P0: None,
            p: Vec::new(),
            dx: Vec::new(),
            du: Vec::new(),
            dnu: Vec::new(),
            iterations: 0,
        }
    }

    fn resize(&mut self, n: usize) {
        if self.n == n && !self.x.is_empty() {
            return;
        }
        let zx = SVector::<f64, NX>::zeros();
        let zu = SVector::<f64, NU>::zeros();
        self.n = n;
        self.warm = false;
        self.x = vec![zx; n + 1];
        self.u = vec![zu; n];
        self.nu = vec![zx; n + 1];
        self.bx = vec![BoxDual::new(); n + 1];
        self.bu = vec![BoxDual::new(); n];
        self.rx = vec![zx; n + 1];
        self.ru = vec![zu; n];
        self.re = vec![zx; n + 1];
        self.gx = vec![zx; n + 1];
        self.gu = vec![zu; n];
        self.Pm = vec![SMatrix::zeros(); n + 1];
        self.S = vec![SMatrix::zeros(); n];
        self.K = vec![SMatrix::zeros(); n];
        self.Rbar_inv = vec![SMatrix::zeros(); n];
        self.p = vec![zx; n + 1];
        self.dx = vec![zx; n + 1];
        self.du = vec![zu; n];
        self.dnu = vec![zx; n + 1];
    }

    /// Forgets the warm start.
    pub fn reset(&mut self) {
        self.warm = false;
    }

    /// The planned states x̌_0 … x̌_N of the last solve.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.x
    }

    /// The planned inputs ǔ_0 … ǔ_{N−1} of the last solve.
    pub fn inputs(&self) -> &[SVector<f64, NU>] {
        &self.u
    }

    /// Interior-point iterations of the last solve.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Solves `qp`. On `Solved`, [`Self::states`] and [`Self::inputs`] hold the optimum.
    pub fn solve(&mut self, qp: &OcpQp<NX, NU>) -> QpStatus {
        self.iterations = 0;
        let n = qp.horizon();
        if n == 0 || qp.has_empty_box() {
            self.warm = false;
            return QpStatus::Infeasible;
        }
        self.resize(n);
        let was_warm = self.warm;
        self.initialize(qp);
        let mut status = self.iterate(qp);
        if was_warm && status != QpStatus::Solved {
            // a warm start can land next to a wrong active set; retry once from cold
            let first = self.iterations;
            self.warm = false;
            self.initialize(qp);
            status = self.iterate(qp);
            self.iterations += first;
        }
        self.warm = status == QpStatus::Solved;
        status
    }

    /// Primal start: the last solution shifted by one stage when warm, else the references
    /// projected into the boxes; duals cold.
    fn initialize(&mut self, qp: &OcpQp<NX, NU>) {
        let n = self.n;
        if self.warm {
            self.x.rotate_left(1);
            self.x[n] = self.x[n - 1];
            self.u.rotate_left(1);
            if n >= 2 {
                self.u[n - 1] = self.u[n - 2];
            }
            self.nu.rotate_left(1);
            self.nu[n] = self.nu[n - 1];
        } else {
            for i in 0..=n {
                self.x[i] = qp.x_ref[i];
                self.nu[i] = SVector::zeros();
            }
            for i in 0..n {
                self.u[i] = qp.u_ref;
            }
        }
        for i in 0..=n {
            let (lo, hi) = qp.x_bounds(i);
            self.x[i] = clamp_into(&self.x[i], lo, hi);
            self.bx[i].init(&self.x[i], lo, hi);
        }
        for i in 0..n {
            self.u[i] = clamp_into(&self.u[i], &qp.u_lo, &qp.u_hi);
            self.bu[i].init(&self.u[i], &qp.u_lo, &qp.u_hi);
        }
    }

    fn iterate(&mut self, qp: &OcpQp<NX, NU>) -> QpStatus {
        let st = self.settings;
        for it in 0..st.max_iterations {
            self.iterations = it;
            let (res, mu, m) = self.residuals(qp);
            if !res.is_finite() || !mu.is_finite() {
                return QpStatus::NumericalError;
            }
            let max_multiplier = self.max_multiplier();
            if res <= st.tol_residual * max_multiplier.max(1.0) && mu <= st.tol_mu {
                return QpStatus::Solved;
            }
            if max_multiplier > st.infeasible_multiplier {
                return QpStatus::Infeasible;
            }
            if !self.factorize(qp) {
                return QpStatus::NumericalError;
            }
            // predictor (affine scaling)
            self.set_rc(Rhs::Affine);
            self.step_direction(qp);
            let alpha_aff = self.max_step(1.0);
            let mu_aff = if m > 0 {
                self.trial_complementarity(alpha_aff) / m as f64
            } else {
                0.0
            };
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // corrector (centring + second-order term)
            self.set_rc(Rhs::Corrector(sigma * mu));
            self.step_direction(qp);
            let mut alpha = (st.step_fraction * self.max_step(1.0 / st.step_fraction)).min(1.0);
            if m > 0 && self.trial_complementarity(alpha) / m as f64 > mu {
                // Safeguard: the second-order term would raise μ (Mehrotra's method can cycle
                // near a degenerate optimum); take a plain centring step instead.
                self.set_rc(Rhs::Centering(sigma.max(0.1) * mu));
                self.step_direction(qp);
                alpha = (st.step_fraction * self.max_step(1.0 / st.step_fraction)).min(1.0);
            }
            self.apply(alpha);
        }
        self.iterations = st.max_iterations;
        let (res, mu, _) = self.residuals(qp);
        if res <= st.tol_residual * self.max_multiplier().max(1.0) && mu <= st.tol_mu {
            QpStatus::Solved
        } else {
            QpStatus::MaxIterations
        }
    }

    /// Computes all residuals; returns (max residual, μ, number of active bounds).
    fn residuals(&mut self, qp: &OcpQp<NX, NU>) -> (f64, f64, usize) {
        let n = self.n;
        let mut res = 0.0_f64;
        for i in 0..=n {
            let W = if i == n { &qp.P } else { &qp.Q };
            let mut r = W * (self.x[i] - qp.x_ref[i]) + self.bx[i].multiplier_term();
            if i < n {
                r += qp.A.transpose() * self.nu[i + 1];
            }
            if i > 0 {
                r -= self.nu[i];
                self.re[i] = qp.A * self.x[i - 1] + qp.B * self.u[i - 1] + qp.c - self.x[i];
                res = res.max(self.re[i].amax());
            }
            self.rx[i] = r;
            res = res.max(r.amax());
            self.bx[i].residuals(&self.x[i]);
            res = res.max(self.bx[i].max_residual());
        }
        for i in 0..n {
            let r = qp.R * (self.u[i] - qp.u_ref)
                + qp.B.transpose() * self.nu[i + 1]
                + self.bu[i].multiplier_term();
            self.ru[i] = r;
            res = res.max(r.amax());
            self.bu[i].residuals(&self.u[i]);
            res = res.max(self.bu[i].max_residual());
        }
        let (mut sum, mut m) = (0.0, 0);
        for b in &self.bx {
            sum += b.complementarity();
            m += b.count();
        }
        for b in &self.bu {
            sum += b.complementarity();
            m += b.count();
        }
        let mu = if m > 0 { sum / m as f64 } else { 0.0 };
        (res, mu, m)
    }

    fn max_multiplier(&self) -> f64 {
        let a = self
            .bx
            .iter()
            .map(|b| b.max_multiplier())
            .fold(0.0, f64::max);
        let b = self
            .bu
            .iter()
            .map(|b| b.max_multiplier())
            .fold(0.0, f64::max);
        a.max(b)
    }

    /// Backward Riccati factorization of the KKT system with Hessians Q + Σ_x, R + Σ_u:
    /// R̄_i = R + Σ + BᵀP_{i+1}B, S_i = BᵀP_{i+1}A, K_i = −R̄_i⁻¹S_i,
    /// P_i = Q + Σ + AᵀP_{i+1}A + S_iᵀK_i. Returns false if a factor is not positive definite.
    fn factorize(&mut self, qp: &OcpQp<NX, NU>) -> bool {
        let n = self.n;
        let At = qp.A.transpose();
        let Bt = qp.B.transpose();
        self.Pm[n] = qp.P + SMatrix::from_diagonal(&self.bx[n].sigma());
        for i in (0..n).rev() {
            let P1 = &self.Pm[i + 1];
            let BtP = Bt * P1;
            let Rbar = qp.R + SMatrix::from_diagonal(&self.bu[i].sigma()) + BtP * qp.B;
            let S = BtP * qp.A;
            let Some(chol) = Cholesky::new(Rbar) else {
                return false;
            };
            let Rbar_inv = chol.inverse();
            let K = -(Rbar_inv * S);
            let mut Pi = qp.Q + SMatrix::from_diagonal(&self.bx[i].sigma()) + At * P1 * qp.A;
            Pi += S.transpose() * K;
            self.Pm[i] = (Pi + Pi.transpose()) * 0.5;
            self.S[i] = S;
            self.K[i] = K;
            self.Rbar_inv[i] = Rbar_inv;
        }
        self.P0 = Cholesky::new(self.Pm[0]);
        self.P0.is_some()
    }

    fn set_rc(&mut self, rhs: Rhs) {
        for b in &mut self.bx {
            b.set_rc(rhs);
        }
        for b in &mut self.bu {
            b.set_rc(rhs);
        }
    }

    /// Vector passes on the factorized system: the reduced gradients, the backward recursion
    /// p_i, the free initial state Δx_0 = −P_0⁻¹p_0, the forward rollout and the costates
    /// Δν_i = P_iΔx_i + p_i; then the slack and multiplier steps.
    fn step_direction(&mut self, qp: &OcpQp<NX, NU>) {
        let n = self.n;
        for i in 0..=n {
            self.gx[i] = self.rx[i] + self.bx[i].gradient_term();
        }
        for i in 0..n {
            self.gu[i] = self.ru[i] + self.bu[i].gradient_term();
        }
        let At = qp.A.transpose();
        let Bt = qp.B.transpose();
        self.p[n] = self.gx[n];
        for i in (0..n).rev() {
            let Pc = self.Pm[i + 1] * self.re[i + 1] + self.p[i + 1];
            let rbar = self.gu[i] + Bt * Pc;
            let k = -(self.Rbar_inv[i] * rbar);
            self.du[i] = k; // the feed-forward k_i, replaced by the full step below
            self.p[i] = self.gx[i] + At * Pc + self.S[i].transpose() * k;
        }
        let P0 = self.P0.as_ref().expect("factorized");
        self.dx[0] = -P0.solve(&self.p[0]);
        for i in 0..n {
            let ki = self.du[i];
            self.du[i] = self.K[i] * self.dx[i] + ki;
            self.dx[i + 1] = qp.A * self.dx[i] + qp.B * self.du[i] + self.re[i + 1];
        }
        for i in 1..=n {
            self.dnu[i] = self.Pm[i] * self.dx[i] + self.p[i];
        }
        for i in 0..=n {
            let d = self.dx[i];
            self.bx[i].recover(&d);
        }
        for i in 0..n {
            let d = self.du[i];
            self.bu[i].recover(&d);
        }
    }

    fn max_step(&self, alpha: f64) -> f64 {
        let a = self.bx.iter().fold(alpha, |a, b| b.max_step(a));
        self.bu.iter().fold(a, |a, b| b.max_step(a))
    }

    fn trial_complementarity(&self, alpha: f64) -> f64 {
        self.bx
            .iter()
            .map(|b| b.trial_complementarity(alpha))
            .sum::<f64>()
            + self
                .bu
                .iter()
                .map(|b| b.trial_complementarity(alpha))
                .sum::<f64>()
    }

    fn apply(&mut self, alpha: f64) {
        let n = self.n;
        for i in 0..=n {
            self.x[i] += self.dx[i] * alpha;
            self.bx[i].apply(alpha);
            if i > 0 {
                self.nu[i] += self.dnu[i] * alpha;
            }
        }
        for i in 0..n {
            self.u[i] += self.du[i] * alpha;
            self.bu[i].apply(alpha);
        }
    }
}

/// y clamped into [lo, hi] entry by entry (infinite bounds leave it free).
fn clamp_into<const D: usize>(
    y: &SVector<f64, D>,
    lo: &SVector<f64, D>,
    hi: &SVector<f64, D>,
) -> SVector<f64, D> {
    SVector::from_fn(|j, _| y[j].max(lo[j]).min(hi[j]))
}

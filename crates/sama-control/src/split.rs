//! The exact per-axis split of the hover QP.
//!
//! At hover with a diagonal J, the model (eq. 10) is four independent chains: x–pitch
//! (p_x, v_x, θ, ω_y; τ_y), y–roll (p_y, v_y, φ, ω_x; τ_x), z (p_z, v_z; δf) and yaw (ψ, ω_z;
//! τ_z). With diagonal Q and R, a terminal P that is block diagonal on the same partition (the
//! DARE keeps the blocks exactly) and boxes, the QP is the sum of four independent QPs. That is
//! checked on every problem ([`decouples`]), never assumed; when it holds, four small Riccati
//! IPMs solve it ([`SplitIpm`]), an order of magnitude faster than the coupled 12-state solve.
#![allow(non_snake_case)]

use nalgebra::{SMatrix, SVector};

use crate::linearize::{NU, NX};
use crate::qp::{IpmSettings, OcpQp, QpStatus, RiccatiIpm};

/// States of the x–pitch axis (p_x, v_x, θ, ω_y) and its input τ_y.
pub const AXIS_X: ([usize; 4], usize) = ([0, 3, 7, 10], 2);
/// States of the y–roll axis (p_y, v_y, φ, ω_x) and its input τ_x.
pub const AXIS_Y: ([usize; 4], usize) = ([1, 4, 6, 9], 1);
/// States of the z axis (p_z, v_z) and its input δf.
pub const AXIS_Z: ([usize; 2], usize) = ([2, 5], 0);
/// States of the yaw axis (ψ, ω_z) and its input τ_z.
pub const AXIS_YAW: ([usize; 2], usize) = ([8, 11], 3);

/// The axis of each state and of each input.
fn state_axis() -> [usize; NX] {
    let mut a = [0; NX];
    for (k, idx) in [&AXIS_X.0[..], &AXIS_Y.0, &AXIS_Z.0, &AXIS_YAW.0]
        .iter()
        .enumerate()
    {
        for &i in idx.iter() {
            a[i] = k;
        }
    }
    a
}

const INPUT_AXIS: [usize; NU] = [2, 1, 0, 3];

/// Whether every entry of A, B, Q, R and P that couples two different axes is zero (to
/// `rel_tol` of the matrix's largest entry).
pub fn decouples(qp: &OcpQp<NX, NU>, rel_tol: f64) -> bool {
    let sa = state_axis();
    let off_zero = |M: &dyn Fn(usize, usize) -> f64, rows: &[usize], cols: &[usize]| {
        let mut max = 0.0_f64;
        let mut off = 0.0_f64;
        for (r, &ar) in rows.iter().enumerate() {
            for (c, &ac) in cols.iter().enumerate() {
                let v = M(r, c).abs();
                max = max.max(v);
                if ar != ac {
                    off = off.max(v);
                }
            }
        }
        off <= rel_tol * max
    };
    off_zero(&|r, c| qp.A[(r, c)], &sa, &sa)
        && off_zero(&|r, c| qp.B[(r, c)], &sa, &INPUT_AXIS)
        && off_zero(&|r, c| qp.Q[(r, c)], &sa, &sa)
        && off_zero(&|r, c| qp.P[(r, c)], &sa, &sa)
        && off_zero(&|r, c| qp.R[(r, c)], &INPUT_AXIS, &INPUT_AXIS)
}

/// The sub-QP of the states `idx` and the input `iu`, written into `out`.
pub fn sub_qp<const D: usize>(
    qp: &OcpQp<NX, NU>,
    idx: &[usize; D],
    iu: usize,
    out: &mut OcpQp<D, 1>,
) {
    let pick_m =
        |M: &SMatrix<f64, NX, NX>| SMatrix::<f64, D, D>::from_fn(|r, c| M[(idx[r], idx[c])]);
    let pick_v = |v: &SVector<f64, NX>| SVector::<f64, D>::from_fn(|r, _| v[idx[r]]);
    out.A = pick_m(&qp.A);
    out.B = SMatrix::<f64, D, 1>::from_fn(|r, _| qp.B[(idx[r], iu)]);
    out.c = pick_v(&qp.c);
    out.Q = pick_m(&qp.Q);
    out.R = SMatrix::<f64, 1, 1>::new(qp.R[(iu, iu)]);
    out.P = pick_m(&qp.P);
    out.x_ref.resize(qp.x_ref.len(), SVector::zeros());
    for (o, r) in out.x_ref.iter_mut().zip(&qp.x_ref) {
        *o = pick_v(r);
    }
    out.u_ref = SVector::<f64, 1>::new(qp.u_ref[iu]);
    out.x0_lo = pick_v(&qp.x0_lo);
    out.x0_hi = pick_v(&qp.x0_hi);
    out.x_lo = pick_v(&qp.x_lo);
    out.x_hi = pick_v(&qp.x_hi);
    out.u_lo = SVector::<f64, 1>::new(qp.u_lo[iu]);
    out.u_hi = SVector::<f64, 1>::new(qp.u_hi[iu]);
}

/// Four Riccati IPMs on the four axes, with their sub-problems kept between solves.
#[derive(Debug, Clone)]
pub struct SplitIpm {
    qx: OcpQp<4, 1>,
    qy: OcpQp<4, 1>,
    qz: OcpQp<2, 1>,
    qyaw: OcpQp<2, 1>,
    sx: RiccatiIpm<4, 1>,
    sy: RiccatiIpm<4, 1>,
    sz: RiccatiIpm<2, 1>,
    syaw: RiccatiIpm<2, 1>,
    x: Vec<SVector<f64, NX>>,
    u: Vec<SVector<f64, NU>>,
}

impl SplitIpm {
    /// Four solvers with the same settings.
    pub fn new(settings: IpmSettings) -> Self {
        SplitIpm {
            qx: OcpQp::zeros(0),
            qy: OcpQp::zeros(0),
            qz: OcpQp::zeros(0),
            qyaw: OcpQp::zeros(0),
            sx: RiccatiIpm::new(settings),
            sy: RiccatiIpm::new(settings),
            sz: RiccatiIpm::new(settings),
            syaw: RiccatiIpm::new(settings),
            x: Vec::new(),
            u: Vec::new(),
        }
    }

    /// Forgets the warm starts.
    pub fn reset(&mut self) {
        self.sx.reset();
        self.sy.reset();
        self.sz.reset();
        self.syaw.reset();
    }

    /// Solves `qp`, which must [`decouple`](decouples); the status is the worst of the four.
    pub fn solve(&mut self, qp: &OcpQp<NX, NU>) -> QpStatus {
        let n = qp.horizon();
        if n == 0 || qp.has_empty_box() {
            return QpStatus::Infeasible; // before solving the axes that are fine
        }
        sub_qp(qp, &AXIS_X.0, AXIS_X.1, &mut self.qx);
        sub_qp(qp, &AXIS_Y.0, AXIS_Y.1, &mut self.qy);
        sub_qp(qp, &AXIS_Z.0, AXIS_Z.1, &mut self.qz);
        sub_qp(qp, &AXIS_YAW.0, AXIS_YAW.1, &mut self.qyaw);
        let statuses = [
            self.sx.solve(&self.qx),
            self.sy.solve(&self.qy),
            self.sz.solve(&self.qz),
            self.syaw.solve(&self.qyaw),
        ];
        for s in [
            QpStatus::Infeasible,
            QpStatus::NumericalError,
            QpStatus::MaxIterations,
        ] {
            if statuses.contains(&s) {
                return s;
            }
        }
        self.x.resize(n + 1, SVector::zeros());
        self.u.resize(n, SVector::zeros());
        scatter(&mut self.x, &mut self.u, &self.sx, &AXIS_X);
        scatter(&mut self.x, &mut self.u, &self.sy, &AXIS_Y);
        scatter(&mut self.x, &mut self.u, &self.sz, &AXIS_Z);
        scatter(&mut self.x, &mut self.u, &self.syaw, &AXIS_YAW);
        QpStatus::Solved
    }

    /// x̌_0 … x̌_N of the last successful solve.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.x
    }

    /// ǔ_0 … ǔ_{N−1} of the last successful solve.
    pub fn inputs(&self) -> &[SVector<f64, NU>] {
        &self.u
    }

    /// Iterations of the four solves (the largest).
    pub fn iterations(&self) -> usize {
        self.sx
            .iterations()
            .max(self.sy.iterations())
            .max(self.sz.iterations())
            .max(self.syaw.iterations())
    }
}

fn scatter<const D: usize>(
    x: &mut [SVector<f64, NX>],
    u: &mut [SVector<f64, NU>],
    s: &RiccatiIpm<D, 1>,
    axis: &([usize; D], usize),
) {
    for (xf, xs) in x.iter_mut().zip(s.states()) {
        for (r, &i) in axis.0.iter().enumerate() {
            xf[i] = xs[r];
        }
    }
    for (uf, us) in u.iter_mut().zip(s.inputs()) {
        uf[axis.1] = us[0];
    }
}

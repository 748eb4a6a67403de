//! The exact per-axis split of the hover QP.
//!
//! At hover with a diagonal J, the model (eq. 10) is four independent chains: x–pitch
//! (p_x, v_x, θ, ω_y; τ_y), y–roll (p_y, v_y, φ, ω_x; τ_x), z (p_z, v_z; δf) and yaw (ψ, ω_z;
//! τ_z). With diagonal Q and R, a terminal P that is block diagonal on the same partition (the
//! DARE keeps the blocks exactly) and boxes, the QP is the sum of four independent QPs. That is
//! checked on every problem ([`decouples`]), never assumed; when it holds, four small QPs are
//! solved ([`SplitQp`]): each by the dense active set of [`crate::active_set`], with a Riccati
//! IPM on the axis as its fallback. The design's discretizations and Riccati solutions split
//! the same way ([`per_axis_design`]).
#![allow(non_snake_case)]

use nalgebra::{SMatrix, SVector};

use crate::active_set::ActiveSetAxis;
use crate::dare::{lqr, DareError};
use crate::discretize::{expm, DiscreteModel};
use crate::linearize::{ContinuousModel, NU, NW, NX};
use crate::qp::{IpmSettings, OcpQp, QpStatus, RiccatiIpm};

/// States of the x–pitch axis (p_x, v_x, θ, ω_y) and its input τ_y.
pub const AXIS_X: ([usize; 4], usize) = ([0, 3, 7, 10], 2);
/// States of the y–roll axis (p_y, v_y, φ, ω_x) and its input τ_x.
pub const AXIS_Y: ([usize; 4], usize) = ([1, 4, 6, 9], 1);
/// States of the z axis (p_z, v_z) and its input δf.
pub const AXIS_Z: ([usize; 2], usize) = ([2, 5], 0);
/// States of the yaw axis (ψ, ω_z) and its input τ_z.
pub const AXIS_YAW: ([usize; 2], usize) = ([8, 11], 3);

/// The states of the four axes, in the order x, y, z, yaw (the index of an axis elsewhere).
pub(crate) const AXES: [&[usize]; 4] = [&AXIS_X.0, &AXIS_Y.0, &AXIS_Z.0, &AXIS_YAW.0];

/// The axis of each state.
pub(crate) fn state_axis() -> [usize; NX] {
    let mut a = [0; NX];
    for (k, idx) in AXES.iter().enumerate() {
        for &i in idx.iter() {
            a[i] = k;
        }
    }
    a
}

const INPUT_AXIS: [usize; NU] = [2, 1, 0, 3];

/// The discretizations and Riccati solutions of an RTMPC design (the pieces of
/// [`crate::RtmpcDesign`] that depend on the model alone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelDesign {
    /// ZOH at the planning step.
    pub plan: DiscreteModel,
    /// ZOH at the control step.
    pub fine: DiscreteModel,
    /// The disturbance input G discretized at the planning step.
    pub plan_G: SMatrix<f64, NX, NW>,
    /// … and at the control step.
    pub fine_G: SMatrix<f64, NX, NW>,
    /// DARE of the planning model with (Q, R): the terminal weight.
    pub P: SMatrix<f64, NX, NX>,
    /// LQR gain of the control-step model with the ancillary weights.
    pub K: SMatrix<f64, NU, NX>,
}

/// The weights of a design (diagonal as the config gives them; [`per_axis_design`] checks).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignWeights {
    /// Stage state weight Q.
    pub Q: SMatrix<f64, NX, NX>,
    /// Stage input weight R.
    pub R: SMatrix<f64, NU, NU>,
    /// The ancillary gain's state weight.
    pub Qa: SMatrix<f64, NX, NX>,
    /// The ancillary gain's input weight.
    pub Ra: SMatrix<f64, NU, NU>,
}

/// The design on the full 12-state model: four matrix exponentials and two 12-state DAREs.
pub fn full_design(
    cont: &ContinuousModel,
    G: &SMatrix<f64, NX, NW>,
    dt_plan_s: f64,
    dt_s: f64,
    w: &DesignWeights,
) -> Result<ModelDesign, DareError> {
    use crate::discretize::{zero_order_hold, zero_order_hold_disturbance};
    let plan = zero_order_hold(cont, dt_plan_s);
    let fine = zero_order_hold(cont, dt_s);
    let (_, P) = lqr(&plan.A, &plan.B, &w.Q, &w.R)?;
    let (K, _) = lqr(&fine.A, &fine.B, &w.Qa, &w.Ra)?;
    Ok(ModelDesign {
        plan,
        fine,
        plan_G: zero_order_hold_disturbance(cont, G, dt_plan_s),
        fine_G: zero_order_hold_disturbance(cont, G, dt_s),
        P,
        K,
    })
}

/// The same design axis by axis when the continuous model (A, B, G) and the weights are
/// block diagonal on the four axes (exact zeros elsewhere; the hover model with a diagonal J
/// always is), else None. The exponential of a block-diagonal matrix and the stabilizing
/// solution of a block-diagonal DARE are block diagonal, so this is the same design (to
/// round-off: `per_axis_design_equals_the_full_one`) at about a tenth of the cost, with exact
/// zeros off the blocks.
pub fn per_axis_design(
    cont: &ContinuousModel,
    G: &SMatrix<f64, NX, NW>,
    dt_plan_s: f64,
    dt_s: f64,
    w: &DesignWeights,
) -> Option<Result<ModelDesign, DareError>> {
    let sa = state_axis();
    let diagonal = |m: &dyn Fn(usize, usize) -> f64, n: usize| {
        (0..n).all(|r| (0..n).all(|c| r == c || m(r, c) == 0.0))
    };
    let off_axis_zero = (0..NX).all(|r| {
        (0..NX).all(|c| sa[r] == sa[c] || cont.A[(r, c)] == 0.0)
            && (0..NU).all(|c| sa[r] == INPUT_AXIS[c] || cont.B[(r, c)] == 0.0)
    });
    if !off_axis_zero
        || !diagonal(&|r, c| w.Q[(r, c)], NX)
        || !diagonal(&|r, c| w.Qa[(r, c)], NX)
        || !diagonal(&|r, c| w.R[(r, c)], NU)
        || !diagonal(&|r, c| w.Ra[(r, c)], NU)
    {
        return None;
    }
    // the entries of w that enter each axis: at most two, and only one axis each
    let mut ws: [Vec<usize>; 4] = Default::default();
    for k in 0..NW {
        let axes: Vec<usize> = (0..NX)
            .filter(|&r| G[(r, k)] != 0.0)
            .map(|r| sa[r])
            .collect();
        if let Some(&a) = axes.first() {
            if axes.iter().any(|&b| b != a) {
                return None;
            }
            ws[a].push(k);
        }
    }
    if ws.iter().any(|v| v.len() > 2) {
        return None;
    }
    let mut d = ModelDesign {
        plan: DiscreteModel {
            A: SMatrix::zeros(),
            B: SMatrix::zeros(),
            dt_s: dt_plan_s,
        },
        fine: DiscreteModel {
            A: SMatrix::zeros(),
            B: SMatrix::zeros(),
            dt_s,
        },
        plan_G: SMatrix::zeros(),
        fine_G: SMatrix::zeros(),
        P: SMatrix::zeros(),
        K: SMatrix::zeros(),
    };
    let mut run = || -> Result<ModelDesign, DareError> {
        axis_design(cont, G, &AXIS_X, &ws[0], w, &mut d)?;
        axis_design(cont, G, &AXIS_Y, &ws[1], w, &mut d)?;
        axis_design(cont, G, &AXIS_Z, &ws[2], w, &mut d)?;
        axis_design(cont, G, &AXIS_YAW, &ws[3], w, &mut d)?;
        Ok(d)
    };
    Some(run())
}

/// One axis of [`per_axis_design`], written into `d`: the ZOH of (A, B, G) at both steps by one
/// exponential of [A B G; 0 0 0]·dt each (padded to 7 × 7 with zeros), then the two DAREs.
fn axis_design<const D: usize>(
    cont: &ContinuousModel,
    G: &SMatrix<f64, NX, NW>,
    axis: &([usize; D], usize),
    ws: &[usize],
    w: &DesignWeights,
    d: &mut ModelDesign,
) -> Result<(), DareError>
where
    nalgebra::Const<D>: nalgebra::DimMin<nalgebra::Const<D>, Output = nalgebra::Const<D>>,
{
    let (idx, iu) = (&axis.0, axis.1);
    let zoh = |dt: f64| {
        let mut M = SMatrix::<f64, 7, 7>::zeros();
        for (r, &i) in idx.iter().enumerate() {
            for (c, &j) in idx.iter().enumerate() {
                M[(r, c)] = cont.A[(i, j)] * dt;
            }
            M[(r, D)] = cont.B[(i, iu)] * dt;
            for (c, &k) in ws.iter().enumerate() {
                M[(r, D + 1 + c)] = G[(i, k)] * dt;
            }
        }
        expm(&M)
    };
    let (Ep, Ef) = (zoh(d.plan.dt_s), zoh(d.fine.dt_s));
    let block = |E: &SMatrix<f64, 7, 7>| {
        (
            SMatrix::<f64, D, D>::from_fn(|r, c| E[(r, c)]),
            SMatrix::<f64, D, 1>::from_fn(|r, _| E[(r, D)]),
        )
    };
    let pick = |M: &SMatrix<f64, NX, NX>| SMatrix::<f64, D, D>::from_fn(|r, c| M[(idx[r], idx[c])]);
    let (Ap, Bp) = block(&Ep);
    let (Af, Bf) = block(&Ef);
    let (_, P) = lqr::<D, 1>(
        &Ap,
        &Bp,
        &pick(&w.Q),
        &SMatrix::<f64, 1, 1>::new(w.R[(iu, iu)]),
    )?;
    let (K, _) = lqr::<D, 1>(
        &Af,
        &Bf,
        &pick(&w.Qa),
        &SMatrix::<f64, 1, 1>::new(w.Ra[(iu, iu)]),
    )?;
    for (r, &i) in idx.iter().enumerate() {
        for (c, &j) in idx.iter().enumerate() {
            d.plan.A[(i, j)] = Ap[(r, c)];
            d.fine.A[(i, j)] = Af[(r, c)];
            d.P[(i, j)] = P[(r, c)];
        }
        d.plan.B[(i, iu)] = Bp[r];
        d.fine.B[(i, iu)] = Bf[r];
        d.K[(iu, i)] = K[(0, r)];
        for (c, &k) in ws.iter().enumerate() {
            d.plan_G[(i, k)] = Ep[(r, D + 1 + c)];
            d.fine_G[(i, k)] = Ef[(r, D + 1 + c)];
        }
    }
    Ok(())
}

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

/// One axis: the dense active set first, the Riccati IPM where it does not return Solved.
#[derive(Debug, Clone)]
struct Axis<const D: usize> {
    qp: OcpQp<D, 1>,
    dense: ActiveSetAxis<D>,
    ipm: RiccatiIpm<D, 1>,
    /// Whether the last solve's solution is the IPM's.
    by_ipm: bool,
}

impl<const D: usize> Axis<D> {
    fn new(settings: IpmSettings) -> Self {
        Axis {
            qp: OcpQp::zeros(0),
            dense: ActiveSetAxis::new(),
            ipm: RiccatiIpm::new(settings),
            by_ipm: false,
        }
    }

    /// Solves the axis of `qp` given by `axis`; counts a fallback to the IPM in `fallbacks`.
    fn solve(
        &mut self,
        qp: &OcpQp<NX, NU>,
        axis: &([usize; D], usize),
        fallbacks: &mut usize,
    ) -> QpStatus {
        sub_qp(qp, &axis.0, axis.1, &mut self.qp);
        self.by_ipm = false;
        let status = self.dense.solve(&self.qp);
        // Infeasible from the active set is a certificate (no primal or dual step can meet
        // the violated constraint): the IPM would only spend its iterations finding the same
        if matches!(status, QpStatus::Solved | QpStatus::Infeasible) {
            return status;
        }
        *fallbacks += 1;
        self.by_ipm = true;
        self.ipm.solve(&self.qp)
    }

    fn reset(&mut self) {
        self.dense.reset();
        self.ipm.reset();
    }

    fn iterations(&self) -> usize {
        if self.by_ipm {
            self.ipm.iterations()
        } else {
            self.dense.iterations()
        }
    }

    /// Writes this axis's states and inputs into the full vectors.
    fn scatter(
        &self,
        x: &mut [SVector<f64, NX>],
        u: &mut [SVector<f64, NU>],
        axis: &([usize; D], usize),
    ) {
        let (xs, us) = if self.by_ipm {
            (self.ipm.states(), self.ipm.inputs())
        } else {
            (self.dense.states(), self.dense.inputs())
        };
        for (xf, xa) in x.iter_mut().zip(xs) {
            for (r, &i) in axis.0.iter().enumerate() {
                xf[i] = xa[r];
            }
        }
        for (uf, ua) in u.iter_mut().zip(us) {
            uf[axis.1] = ua[0];
        }
    }
}

/// The four axis QPs, each solved by the dense active set ([`ActiveSetAxis`]) with the Riccati
/// IPM as its fallback.
#[derive(Debug, Clone)]
pub struct SplitQp {
    ax: Axis<4>,
    ay: Axis<4>,
    az: Axis<2>,
    ayaw: Axis<2>,
    x: Vec<SVector<f64, NX>>,
    u: Vec<SVector<f64, NU>>,
    ipm_fallbacks: usize,
}

impl SplitQp {
    /// The four axes, their IPM fallbacks with these settings.
    pub fn new(settings: IpmSettings) -> Self {
        SplitQp {
            ax: Axis::new(settings),
            ay: Axis::new(settings),
            az: Axis::new(settings),
            ayaw: Axis::new(settings),
            x: Vec::new(),
            u: Vec::new(),
            ipm_fallbacks: 0,
        }
    }

    /// Forgets the warm starts (the active sets and the IPMs').
    pub fn reset(&mut self) {
        self.ax.reset();
        self.ay.reset();
        self.az.reset();
        self.ayaw.reset();
    }

    /// Solves `qp`, which must [`decouple`](decouples); the status is the worst of the four.
    pub fn solve(&mut self, qp: &OcpQp<NX, NU>) -> QpStatus {
        let n = qp.horizon();
        if n == 0 || qp.has_empty_box() {
            return QpStatus::Infeasible; // before solving the axes that are fine
        }
        let f = &mut self.ipm_fallbacks;
        let statuses = [
            self.ax.solve(qp, &AXIS_X, f),
            self.ay.solve(qp, &AXIS_Y, f),
            self.az.solve(qp, &AXIS_Z, f),
            self.ayaw.solve(qp, &AXIS_YAW, f),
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
        self.ax.scatter(&mut self.x, &mut self.u, &AXIS_X);
        self.ay.scatter(&mut self.x, &mut self.u, &AXIS_Y);
        self.az.scatter(&mut self.x, &mut self.u, &AXIS_Z);
        self.ayaw.scatter(&mut self.x, &mut self.u, &AXIS_YAW);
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

    /// Iterations of the four solves of the last QP (the largest; active-set iterations, or
    /// the IPM's where it solved the axis).
    pub fn iterations(&self) -> usize {
        self.ax
            .iterations()
            .max(self.ay.iterations())
            .max(self.az.iterations())
            .max(self.ayaw.iterations())
    }

    /// Axis solves that the active set did not finish and the IPM took over, since creation.
    pub fn ipm_fallbacks(&self) -> usize {
        self.ipm_fallbacks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{disturbance_input, hover_jacobian};
    use sama_sim::Vehicle;

    fn rel(a: &[f64], b: &[f64]) -> f64 {
        let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(1e-300);
        a.iter()
            .zip(b)
            .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    #[test]
    fn per_axis_design_equals_the_full_one() {
        let vehicle = Vehicle::hexacopter();
        let diag = |v: [f64; NX]| SMatrix::<f64, NX, NX>::from_diagonal(&v.into());
        let w = DesignWeights {
            Q: diag([
                1000.0, 1000.0, 1000.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
            ]),
            R: SMatrix::<f64, NU, NU>::identity(),
            Qa: diag([
                100.0, 100.0, 100.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
            ]),
            Ra: SMatrix::<f64, NU, NU>::from_diagonal(&[1.0, 100.0, 100.0, 100.0].into()),
        };
        for (k, mass) in [0.8, 1.0, 1.9, 2.6].into_iter().enumerate() {
            let mut e = vehicle.nominal_params();
            e.mass = mass;
            e.jy *= 1.0 + 0.3 * k as f64;
            e.cdv = 0.2 * k as f64;
            e.cdw = 0.01 * k as f64;
            let (cont, G) = (hover_jacobian(&e), disturbance_input(&e));
            let ours = per_axis_design(&cont, &G, 0.04, 0.002, &w)
                .expect("splits")
                .unwrap();
            let full = full_design(&cont, &G, 0.04, 0.002, &w).unwrap();
            for (name, a, b) in [
                ("plan A", ours.plan.A.as_slice(), full.plan.A.as_slice()),
                ("plan B", ours.plan.B.as_slice(), full.plan.B.as_slice()),
                ("fine A", ours.fine.A.as_slice(), full.fine.A.as_slice()),
                ("fine B", ours.fine.B.as_slice(), full.fine.B.as_slice()),
                ("plan G", ours.plan_G.as_slice(), full.plan_G.as_slice()),
                ("fine G", ours.fine_G.as_slice(), full.fine_G.as_slice()),
                ("P", ours.P.as_slice(), full.P.as_slice()),
                ("K", ours.K.as_slice(), full.K.as_slice()),
            ] {
                let r = rel(a, b);
                assert!(r < 1e-9, "mass {mass}: {name} differs by {r:e}");
            }
        }
        // a coupled model is left to the full design
        let e = vehicle.nominal_params();
        let mut cont = hover_jacobian(&e);
        cont.A[(3, 6)] = 0.1;
        assert!(per_axis_design(&cont, &disturbance_input(&e), 0.04, 0.002, &w).is_none());
    }
}

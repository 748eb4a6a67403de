//! The `lqr` controller: an infinite-horizon LQR on the hover model at the nominal e, tracking
//! the first point of the reference window — the first closed loop, and the baseline that shows
//! the steady offset under wind that motivates adaptation.
//!
//! u = K (x − x_ref,0), with K from the DARE of the ZOH model at the control step (2 ms),
//! tilt-compensated and mapped to rotor thrusts ([`crate::input`]).
#![allow(non_snake_case)]

use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

use sama_sim::{Controller, EnvParams, Observation, RotorThrusts, Vehicle};

use crate::dare::{lqr, DareError};
use crate::discretize::{zero_order_hold, DiscreteModel};
use crate::input::{rotor_thrusts, state_error};
use crate::linearize::{hover_jacobian, NU, NX};

/// Diagonal LQR weights. The defaults gave the lowest APE of a sweep on the heart and the eight
/// at nominal parameters (`cargo run --release -p sama-control --example lqr_sweep`,
/// docs/control.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrWeights {
    /// Diagonal of Q over (p, v, φ θ ψ, ω): default (1000·I₃, 10·I₃, I₃, 0.1·I₃).
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub q_diag: [f64; NX],
    /// Diagonal of R over (δf [N], τ [N m]): default I₄.
    #[serde(deserialize_with = "sama_sim::error::exact_array")]
    pub r_diag: [f64; NU],
}

impl Default for LqrWeights {
    fn default() -> Self {
        LqrWeights {
            q_diag: [
                1000.0, 1000.0, 1000.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
            ],
            r_diag: [1.0; NU],
        }
    }
}

/// A hover LQR design for one e at one sampling time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrDesign {
    /// The ZOH model (A, B).
    pub model: DiscreteModel,
    /// State weight Q.
    pub Q: SMatrix<f64, NX, NX>,
    /// Input weight R.
    pub R: SMatrix<f64, NU, NU>,
    /// Gain K (u = K x).
    pub K: SMatrix<f64, NU, NX>,
    /// DARE solution P.
    pub P: SMatrix<f64, NX, NX>,
}

impl LqrDesign {
    /// Linearizes at hover for `e`, discretizes at `dt_s` and solves the DARE.
    pub fn hover(e: &EnvParams, weights: &LqrWeights, dt_s: f64) -> Result<Self, DareError> {
        let model = zero_order_hold(&hover_jacobian(e), dt_s);
        let Q = SMatrix::from_diagonal(&weights.q_diag.into());
        let R = SMatrix::from_diagonal(&weights.r_diag.into());
        let (K, P) = lqr(&model.A, &model.B, &Q, &R)?;
        Ok(LqrDesign { model, Q, R, K, P })
    }
}

/// LQR around the nominal hover, tracking the reference window's first point.
#[derive(Debug, Clone)]
pub struct Lqr {
    vehicle: Vehicle,
    params: EnvParams,
    design: LqrDesign,
}

impl Lqr {
    /// An LQR for `vehicle` designed at its nominal e and the control step `dt_s`.
    pub fn new(vehicle: &Vehicle, weights: &LqrWeights, dt_s: f64) -> Result<Self, DareError> {
        let params = vehicle.nominal_params();
        Ok(Lqr {
            vehicle: vehicle.clone(),
            params,
            design: LqrDesign::hover(&params, weights, dt_s)?,
        })
    }

    /// The design in use.
    pub fn design(&self) -> &LqrDesign {
        &self.design
    }
}

impl Controller for Lqr {
    fn name(&self) -> &str {
        "lqr"
    }

    fn reset(&mut self) {}

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let u = self.design.K * state_error(obs.state, obs.reference.first());
        rotor_thrusts(&self.vehicle, &self.params, obs.state, &u)
    }
}

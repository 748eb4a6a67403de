//! The tube Z: an axis-aligned box that holds the error e = x − x̌ of the ancillary closed loop
//! under disturbances w ∈ W (paper §IV-A, "computed via Monte Carlo simulation").
//!
//! ```text
//! e_{k+1} = (A + B K) e_k + G w_k,   w_k ~ U(W) i.i.d. at every 2 ms control step,   e_0 = 0
//! Z = { e : |e_j| ≤ z_j },   z_j = max over rollouts and steps of |e_{k,j}|
//! ```
//!
//! This is the paper's Monte-Carlo box, **not** a worst-case bound: a disturbance that stays at
//! a corner of W for long (the minimal robust invariant set) drives the error out of it
//! (docs/expert.md gives the numbers). The expert knows the true external force and torque
//! through its affine term, so W only has to cover what remains.
#![allow(non_snake_case)]

use nalgebra::{SMatrix, SVector};
use sama_sim::process::{seeded_rng, uniform};

use crate::linearize::{NU, NW, NX};

/// Settings of the Monte-Carlo tube.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TubeSettings {
    /// Independent rollouts.
    pub rollouts: usize,
    /// Steps per rollout (at the control step).
    pub steps: usize,
    /// Seed of the rollouts (the tube is a deterministic function of the design).
    pub seed: u64,
}

/// The half-widths z of the Monte-Carlo tube for the closed loop A + B K with disturbance
/// input G and w uniform in [−w_max, w_max].
pub fn monte_carlo_tube(
    A: &SMatrix<f64, NX, NX>,
    B: &SMatrix<f64, NX, NU>,
    K: &SMatrix<f64, NU, NX>,
    G: &SMatrix<f64, NX, NW>,
    w_max: &SVector<f64, NW>,
    settings: &TubeSettings,
) -> SVector<f64, NX> {
    let A_K = A + B * K;
    let mut rng = seeded_rng(settings.seed, 0x7475_6265); // "tube"
    let mut z = SVector::<f64, NX>::zeros();
    for _ in 0..settings.rollouts {
        let mut e = SVector::<f64, NX>::zeros();
        for _ in 0..settings.steps {
            let w = SVector::<f64, NW>::from_fn(|j, _| uniform(&mut rng, -w_max[j], w_max[j]));
            e = A_K * e + G * w;
            z = z.sup(&e.abs());
        }
    }
    z
}

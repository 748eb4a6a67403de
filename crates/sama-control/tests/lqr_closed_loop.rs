//! The DARE residual vanishes and the LQR closed loop A + BK is Schur stable, for e across the
//! test ranges at the control (2 ms) and planning (40 ms) steps.
#![allow(non_snake_case)]

use proptest::prelude::*;
use sama_control::{LqrDesign, LqrWeights};
use sama_sim::{EnvParams, Vehicle};

fn spectral_radius(m: &nalgebra::SMatrix<f64, 12, 12>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|c| c.norm())
        .fold(0.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn dare_residual_vanishes_and_closed_loop_is_stable(
        u in proptest::array::uniform13(0.0f64..1.0),
        plan in proptest::bool::ANY,
    ) {
        let r = Vehicle::hexacopter().test_ranges().as_array();
        let e = EnvParams::from_array(std::array::from_fn(|i| r[i][0] + u[i] * (r[i][1] - r[i][0])));
        let dt = if plan { 0.04 } else { 0.002 };
        let d = LqrDesign::hover(&e, &LqrWeights::default(), dt).expect("solves");
        let (A, B, Q, R, P) = (d.model.A, d.model.B, d.Q, d.R, d.P);
        let S = R + B.transpose() * P * B;
        let residual = A.transpose() * P * A
            - A.transpose() * P * B * S.try_inverse().expect("S invertible") * B.transpose() * P * A
            + Q
            - P;
        prop_assert!(residual.abs().max() <= 1e-9 * P.abs().max(), "residual {}", residual.abs().max());
        prop_assert!((P - P.transpose()).abs().max() <= 1e-12 * P.abs().max());
        let rho = spectral_radius(&(A + B * d.K));
        prop_assert!(rho < 1.0, "spectral radius {rho}");
    }
}

//! The analytic hover Jacobian equals central finite differences of the nonlinear model (eq. 8
//! in controller coordinates, `sama_sim::state_derivative`) to 1e-6, for e across the test
//! ranges.
#![allow(non_snake_case)]

use nalgebra::Vector3;
use proptest::prelude::*;
use sama_control::{hover_jacobian, NU, NX};
use sama_sim::{state_derivative, EnvParams, State, Vehicle, GRAVITY};

fn finite_difference(e: &EnvParams, x0: &State) -> ([[f64; NX]; NX], [[f64; NU]; NX]) {
    let h = 1e-6;
    let u0 = [e.mass * GRAVITY, 0.0, 0.0, 0.0];
    let f = |x: &State, u: &[f64; 4]| state_derivative(x, u[0], &Vector3::new(u[1], u[2], u[3]), e);
    let mut a = [[0.0; NX]; NX];
    let mut b = [[0.0; NU]; NX];
    for j in 0..NX {
        let (mut xp, mut xm) = (*x0, *x0);
        xp[j] += h;
        xm[j] -= h;
        let d = (f(&xp, &u0) - f(&xm, &u0)) / (2.0 * h);
        for i in 0..NX {
            a[i][j] = d[i];
        }
    }
    for j in 0..NU {
        let (mut up, mut um) = (u0, u0);
        up[j] += h;
        um[j] -= h;
        let d = (f(x0, &up) - f(x0, &um)) / (2.0 * h);
        for i in 0..NX {
            b[i][j] = d[i];
        }
    }
    (a, b)
}

fn check(e: &EnvParams, position: [f64; 3]) -> Result<(), TestCaseError> {
    // Hover for the Jacobian means zero external disturbance: the expert carries f_ext, τ_ext
    // as an affine term, and they do not change the derivatives anyway.
    let mut x0 = State::zeros();
    x0[0] = position[0];
    x0[1] = position[1];
    x0[2] = position[2];
    let m = hover_jacobian(e);
    let (a, b) = finite_difference(e, &x0);
    for i in 0..NX {
        for j in 0..NX {
            prop_assert!(
                (m.A[(i, j)] - a[i][j]).abs() < 1e-6,
                "A[{i},{j}] = {} vs FD {}",
                m.A[(i, j)],
                a[i][j]
            );
        }
        for j in 0..NU {
            prop_assert!(
                (m.B[(i, j)] - b[i][j]).abs() < 1e-6,
                "B[{i},{j}] = {} vs FD {}",
                m.B[(i, j)],
                b[i][j]
            );
        }
    }
    Ok(())
}

#[test]
fn nominal_jacobian_matches_finite_differences() {
    check(&Vehicle::hexacopter().nominal_params(), [0.0, 0.0, 1.0]).expect("matches");
}

proptest! {
    #[test]
    fn jacobian_matches_finite_differences_across_the_test_ranges(
        u in proptest::array::uniform13(0.0f64..1.0),
        px in -3.0f64..3.0, py in -3.0f64..3.0, pz in 0.0f64..3.0,
    ) {
        let r = Vehicle::hexacopter().test_ranges().as_array();
        let mut e = EnvParams::from_array(std::array::from_fn(|i| r[i][0] + u[i] * (r[i][1] - r[i][0])));
        e.fext_x = 0.0; e.fext_y = 0.0; e.fext_z = 0.0;
        e.text_x = 0.0; e.text_y = 0.0; e.text_z = 0.0;
        check(&e, [px, py, pz])?;
    }
}

proptest! {
    /// At any tilt (inside the compensation's clip and beyond it) and collective δf, the plant's
    /// acceleration with the tilt-compensated thrust (m g + δf)/s of `input::rotor_thrusts`
    /// equals the hover model's (g θ, −g φ, δf/m) plus `tilt_residual`: the correction the RTMPC
    /// adds to its affine term.
    #[test]
    fn tilt_residual_closes_the_gap_to_the_plant(
        phi in -1.2f64..1.2, theta in -1.2f64..1.2, df in -5.0f64..15.0,
        u in proptest::array::uniform13(0.0f64..1.0),
    ) {
        let r = Vehicle::hexacopter().test_ranges().as_array();
        let mut e = EnvParams::from_array(std::array::from_fn(|i| r[i][0] + u[i] * (r[i][1] - r[i][0])));
        e.fext_x = 0.0; e.fext_y = 0.0; e.fext_z = 0.0;
        let mut x = State::zeros();
        x[6] = phi;
        x[7] = theta;
        let s = (phi.cos() * theta.cos()).max(sama_control::input::MIN_TILT_COSINE);
        let a = state_derivative(&x, (e.mass * GRAVITY + df) / s, &Vector3::zeros(), &e);
        let res = sama_control::input::tilt_residual(&x, e.mass, df);
        let model = [GRAVITY * theta, -GRAVITY * phi, df / e.mass];
        for i in 0..3 {
            let plant = a[3 + i];
            prop_assert!((model[i] + res[i] - plant).abs() < 1e-12, "axis {i}: {} vs {}", model[i] + res[i], plant);
        }
    }
}

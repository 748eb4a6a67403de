//! Eq. 8 and its RK4 integration: hover equilibrium, free fall, the unit quaternion, fourth-order
//! convergence against a much finer integration, and the Euler-angle form of the model.

use nalgebra::{Quaternion, Vector3};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sama_sim::process::uniform;
use sama_sim::{
    rk4_step, state_derivative, EnvParams, RigidBodyState, Vehicle, Wrench, DT_S, GRAVITY,
};

fn rotor_wrench(vehicle: &Vehicle, f: &sama_sim::RotorThrusts, e: &EnvParams) -> Wrench {
    let (thrust_n, torque_body) = vehicle.wrench(f, e.arm);
    Wrench {
        thrust_n,
        torque_body,
    }
}

#[test]
fn hover_thrusts_hold_the_vehicle_at_rest_for_ten_seconds() {
    for vehicle in [
        Vehicle::hexacopter(),
        Vehicle::builtin("quadrotor").expect("built-in"),
    ] {
        let e = vehicle.nominal_params();
        let u = rotor_wrench(&vehicle, &vehicle.hover_thrusts(&e), &e);
        let start = Vector3::new(0.3, -0.2, 1.0);
        let mut s = RigidBodyState::at_rest(start);
        for _ in 0..5000 {
            s = rk4_step(&s, &u, &e, DT_S);
        }
        let drift = (s.position_world - start).norm();
        assert!(drift < 1e-9, "{}: drift {drift:e} m", vehicle.name());
        assert!(s.rate_body.norm() < 1e-12);
    }
}

#[test]
fn free_fall_without_drag_matches_the_parabola() {
    let mut e = Vehicle::hexacopter().nominal_params();
    e.cdv = 0.0;
    e.cdw = 0.0;
    let u = Wrench {
        thrust_n: 0.0,
        torque_body: Vector3::zeros(),
    };
    let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, 100.0));
    for k in 1..=5000 {
        s = rk4_step(&s, &u, &e, DT_S);
        let t = k as f64 * DT_S;
        let expected = -0.5 * GRAVITY * t * t;
        let fallen = s.position_world.z - 100.0;
        assert!(
            ((fallen - expected) / expected).abs() < 1e-9,
            "t = {t}: {fallen} vs {expected}"
        );
        assert!(((s.velocity_world.z + GRAVITY * t) / (GRAVITY * t)).abs() < 1e-9);
    }
}

#[test]
fn quaternion_stays_unit_over_a_million_random_steps() {
    let vehicle = Vehicle::hexacopter();
    let ranges = *vehicle.train_ranges();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (lo, hi) = vehicle.thrust_limits();
    let mut s = RigidBodyState::at_rest(Vector3::zeros());
    let mut e = ranges.midpoint();
    let mut worst = 0.0f64;
    for k in 0..1_000_000 {
        if k % 1000 == 0 {
            let (l, h) = (ranges.low().to_array(), ranges.high().to_array());
            e = EnvParams::from_array(std::array::from_fn(|i| uniform(&mut rng, l[i], h[i])));
            // Keep the vehicle from spinning up without bound over 2000 s of random input.
            s.rate_body *= 0.0;
            s.velocity_world *= 0.0;
        }
        let mut f = sama_sim::RotorThrusts::zeros(vehicle.rotor_count());
        for fi in f.as_mut_slice() {
            *fi = uniform(&mut rng, lo, hi);
        }
        s = rk4_step(&s, &rotor_wrench(&vehicle, &f, &e), &e, DT_S);
        worst = worst.max((s.attitude.norm() - 1.0).abs());
        let _ = rng.next_u32();
    }
    assert!(s.is_finite());
    assert!(worst < 1e-12, "worst | |q| - 1 | = {worst:e}");
}

/// RK4 is fourth order: against a reference at dt/64, halving dt divides the error by ~16.
#[test]
fn rk4_converges_at_fourth_order_to_a_fine_integration() {
    let e = EnvParams {
        fext_x: 1.0,
        text_y: 0.05,
        ..Vehicle::hexacopter().nominal_params()
    };
    let u = Wrench {
        thrust_n: 14.0,
        torque_body: Vector3::new(0.02, -0.01, 0.003),
    };
    let mut s0 = RigidBodyState::at_rest(Vector3::zeros());
    s0.rate_body = Vector3::new(1.0, -0.5, 0.3);
    s0.velocity_world = Vector3::new(1.0, 2.0, 0.0);
    let integrate = |dt: f64, steps: usize| {
        let mut s = s0;
        for _ in 0..steps {
            s = rk4_step(&s, &u, &e, dt);
        }
        s
    };
    let horizon = 0.4;
    let reference = integrate(DT_S / 64.0, (horizon / DT_S * 64.0).round() as usize);
    let err = |s: RigidBodyState| {
        (s.position_world - reference.position_world).norm()
            + (s.velocity_world - reference.velocity_world).norm()
            + (s.attitude - reference.attitude).norm()
            + (s.rate_body - reference.rate_body).norm()
    };
    let coarse = err(integrate(4.0 * DT_S, 50));
    let fine = err(integrate(2.0 * DT_S, 100));
    let ratio = coarse / fine;
    assert!(
        (12.0..20.0).contains(&ratio),
        "error ratio {ratio} (coarse {coarse:e}, fine {fine:e})"
    );
    assert!(err(integrate(DT_S, 200)) < 1e-9);
}

/// The Euler-angle form of eq. 8 equals the quaternion form mapped through the Euler kinematics.
#[test]
fn euler_form_agrees_with_the_quaternion_form() {
    let e = EnvParams {
        fext_y: 2.0,
        text_x: 0.1,
        ..Vehicle::hexacopter().nominal_params()
    };
    let x = sama_sim::State::from([
        0.1, 0.2, 1.0, 0.5, -0.3, 0.1, 0.2, -0.3, 0.4, 0.5, -0.2, 0.1,
    ]);
    let s = RigidBodyState::from_state(&x);
    assert!((s.to_state() - x).abs().max() < 1e-14);
    let torque = Vector3::new(0.01, 0.02, -0.005);
    let d = state_derivative(&x, 15.0, &torque, &e);
    // One tiny RK4 step of the quaternion model, read back in Euler angles.
    let h = 1e-7;
    let next = rk4_step(
        &s,
        &Wrench {
            thrust_n: 15.0,
            torque_body: torque,
        },
        &e,
        h,
    )
    .to_state();
    let fd = (next - x) / h;
    assert!(
        (fd - d).abs().max() < 1e-5,
        "max diff {}",
        (fd - d).abs().max()
    );
    let _ = Quaternion::<f64>::identity();
}

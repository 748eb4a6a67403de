//! Allocation M(l, κ) then pseudo-inverse is the identity on (f_cmd, τ), for every built-in
//! vehicle and any arm length; vehicle files are checked.

use nalgebra::Vector3;
use proptest::prelude::*;
use sama_sim::Vehicle;

proptest! {
    #[test]
    fn allocation_after_pseudo_inverse_is_identity(
        thrust in 0.0f64..60.0,
        tx in -3.0f64..3.0, ty in -3.0f64..3.0, tz in -0.5f64..0.5,
        arm in 0.05f64..0.5,
        quad in proptest::bool::ANY,
    ) {
        let vehicle = if quad { Vehicle::builtin("quadrotor").unwrap() } else { Vehicle::hexacopter() };
        let torque = Vector3::new(tx, ty, tz);
        let f = vehicle.mix(thrust, &torque, arm);
        let (t2, tau2) = vehicle.wrench(&f, arm);
        prop_assert!((t2 - thrust).abs() < 1e-12 * (1.0 + thrust));
        prop_assert!((tau2 - torque).norm() < 1e-12 * (1.0 + torque.norm()));
        // The matrices agree with the fast paths.
        let m = vehicle.allocation_matrix(arm);
        let p = vehicle.allocation_pinv(arm);
        let id = &m * &p;
        prop_assert!((id - nalgebra::DMatrix::<f64>::identity(4, 4)).abs().max() < 1e-12);
    }
}

#[test]
fn hexacopter_hover_thrusts_are_equal_and_inside_the_limits() {
    let v = Vehicle::hexacopter();
    let e = v.nominal_params();
    let f = v.hover_thrusts(&e);
    assert_eq!(f.len(), 6);
    for fi in f.as_slice() {
        assert!((fi - e.mass * sama_sim::GRAVITY / 6.0).abs() < 1e-12);
    }
    let (lo, hi) = v.thrust_limits();
    assert!(lo <= f.as_slice()[0] && f.as_slice()[0] <= hi);
}

#[test]
fn clipping_respects_the_limits_and_keeps_nan() {
    let v = Vehicle::hexacopter();
    let f = sama_sim::RotorThrusts::from_slice(&[-1.0, 9.0, 3.0, f64::NAN, 0.0, 8.0]).unwrap();
    let c = v.clip(f);
    assert_eq!(&c.as_slice()[..3], &[0.0, 8.0, 3.0]);
    assert!(c.as_slice()[3].is_nan());
}

#[test]
fn a_vehicle_whose_rotors_all_spin_one_way_is_rejected() {
    let text =
        include_str!("../../../configs/vehicles/quadrotor.toml").replace("spin = -1", "spin = 1");
    let err = Vehicle::from_toml(&text, "same-spin.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("same-spin.toml") && err.contains("rotors") && err.contains("rank 4"),
        "{err}"
    );
}

/// A vehicle file is refused when its nominal vehicle cannot hover without a torque: the hover
/// thrusts M⁺ (m g, 0) of an asymmetric frame are unequal, and the largest one, not the equal
/// share m g / n, must be inside the limits (the rule `sama inspect --params` applies).
#[test]
fn a_vehicle_is_refused_when_its_torque_free_hover_leaves_the_limits() {
    let base = include_str!("../../../configs/vehicles/quadrotor.toml")
        .replace("angle_deg = 45.0", "angle_deg = 70.0");
    let v = Vehicle::from_toml(&base, "skewed.toml").unwrap();
    let e = v.nominal_params();
    let f = v.hover_thrusts(&e);
    let share = e.mass * sama_sim::GRAVITY / 4.0;
    let top = f.as_slice().iter().copied().fold(f64::MIN, f64::max);
    assert!(top > share + 0.1, "the skewed frame hovers unevenly: {f:?}");
    let (lo, hi) = v.thrust_limits();
    assert_eq!(
        v.hover_outside_limits(&e),
        None,
        "{f:?} within [{lo}, {hi}]"
    );

    // a limit above the equal share but below the largest hover thrust
    let limit = 0.5 * (share + top);
    let text = base.replace("thrust_max_n = 12.0", &format!("thrust_max_n = {limit}"));
    let err = Vehicle::from_toml(&text, "skewed.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("skewed.toml")
            && err.contains("thrust_max_n")
            && err.contains(&format!("{top:.3} N on a rotor")),
        "{err}"
    );
    let text = base.replace(
        "thrust_max_n = 12.0",
        &format!("thrust_max_n = {}", top + 0.01),
    );
    assert!(Vehicle::from_toml(&text, "skewed.toml").is_ok());
}

//! From the linear model's input u = (δf, τ_x, τ_y, τ_z) to rotor thrusts.
//!
//! The hover model predicts a horizontal acceleration g·φ where the plant gives g·tan φ and loses
//! vertical thrust as cos φ cos θ, so the collective thrust is tilt-compensated (DESIGN.md §2):
//!
//! ```text
//! f = (m g + δf) / (cos φ cos θ)
//! ```
//!
//! then (f, τ) is mapped to rotor thrusts by the pseudo-inverse of the allocation M(l, κ)⁺.
//! Clipping to the rotor limits is left to the episode runner (it logs what was applied).

use nalgebra::{SVector, Vector3};
use sama_sim::{EnvParams, RotorThrusts, State, Vehicle, GRAVITY};

/// Smallest cos φ cos θ used in the compensation (≈ 60° of combined tilt), so that the thrust
/// stays bounded when the vehicle is far from level.
pub const MIN_TILT_COSINE: f64 = 0.5;

/// Rotor thrusts for input `u` at state `x` on a vehicle with parameters `e` (mass, arm).
pub fn rotor_thrusts(
    vehicle: &Vehicle,
    e: &EnvParams,
    x: &State,
    u: &SVector<f64, 4>,
) -> RotorThrusts {
    let tilt = (x[6].cos() * x[7].cos()).max(MIN_TILT_COSINE);
    let thrust = (e.mass * GRAVITY + u[0]) / tilt;
    vehicle.mix(thrust, &Vector3::new(u[1], u[2], u[3]), e.arm)
}

/// x − x_ref with the yaw difference wrapped to (−π, π].
pub fn state_error(x: &State, x_ref: &State) -> State {
    let mut d = x - x_ref;
    d[8] = wrap_angle(d[8]);
    d
}

/// An angle wrapped to (−π, π] [rad].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI {
        PI
    } else {
        w
    }
}

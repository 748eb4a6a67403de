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

/// What the plant's acceleration at the tilt of `x` exceeds the hover model's by, with the
/// compensated thrust above at collective δf [N] on mass m [kg], in the frame of the model
/// (yaw 0) [m/s²]. With a = g + δf/m (the collective acceleration) and
/// s = max(cos φ cos θ, MIN_TILT_COSINE):
///
/// ```text
/// plant: a (cos φ sin θ, −sin φ, cos φ cos θ) / s − (0, 0, g)
/// model: (g θ, −g φ, δf/m)
/// r = a (tan θ, −tan φ / cos θ, 1) − (g θ, −g φ, a)      while s is not clipped
/// ```
///
/// The hover model's g·θ falls short of g·tan θ by 26 % at the 0.77 rad that the heart under
/// wind needs, and it ignores that a collective δf ≠ 0 (holding up a vertical external force,
/// or, for RTMPC + DO, the weight that the nominal mass misses) tilts with the vehicle too. The
/// RTMPC adds m·r at the current tilt and the equilibrium collective to the known external
/// force of its planning model (docs/expert.md).
pub fn tilt_residual(x: &State, mass_kg: f64, delta_f_n: f64) -> Vector3<f64> {
    let (sin_phi, cos_phi) = x[6].sin_cos();
    let (sin_theta, cos_theta) = x[7].sin_cos();
    let s = (cos_phi * cos_theta).max(MIN_TILT_COSINE);
    let a = GRAVITY + delta_f_n / mass_kg;
    Vector3::new(
        a * cos_phi * sin_theta / s - GRAVITY * x[7],
        -a * sin_phi / s + GRAVITY * x[6],
        a * (cos_phi * cos_theta / s - 1.0),
    )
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

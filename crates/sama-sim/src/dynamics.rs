//! The nonlinear multirotor model (paper eq. 8, `eqn:sim_nonlinear_model`) and its RK4
//! integration.
//!
//! ```text
//! ṗ = v
//! m v̇ = f_cmd R(q) z − m g z + f_drag + f_ext,     f_drag = −c_dv v      (world frame)
//! q̇ = ½ q ⊗ (0, ω)                                (ω in the body frame)
//! J ω̇ = −ω × Jω + τ_cmd + τ_drag + τ_ext,         τ_drag = −c_dω ω      (body frame)
//! ```
//!
//! The rotor thrusts are held constant over a step (zero-order hold), so (f_cmd, τ_cmd) =
//! M(l, κ) f is computed once per step. RK4 integrates the 13 numbers (p, v, q, ω) and the
//! quaternion is renormalized after every step.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::params::EnvParams;
use crate::{State, GRAVITY};

/// The simulator's full state: position, velocity, attitude quaternion and body rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Position of the centre of mass in the world frame [m].
    pub position_world: Vector3<f64>,
    /// Velocity in the world frame [m/s].
    pub velocity_world: Vector3<f64>,
    /// Attitude: rotation from body to world frame, unit quaternion (w, x, y, z).
    pub attitude: Quaternion<f64>,
    /// Angular velocity in the body frame [rad/s].
    pub rate_body: Vector3<f64>,
}

/// Collective thrust and body torque produced by the rotors, held over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Total thrust f_cmd along +z_B [N].
    pub thrust_n: f64,
    /// Torque τ_cmd in the body frame [N m].
    pub torque_body: Vector3<f64>,
}

/// Time derivative of a [`RigidBodyState`], same layout.
#[derive(Debug, Clone, Copy)]
struct Derivative {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
}

impl RigidBodyState {
    /// At rest at `position_world`, level, zero yaw.
    pub fn at_rest(position_world: Vector3<f64>) -> Self {
        RigidBodyState {
            position_world,
            velocity_world: Vector3::zeros(),
            attitude: Quaternion::identity(),
            rate_body: Vector3::zeros(),
        }
    }

    /// From the 12-dim controller state (p, v, roll/pitch/yaw ZYX, ω).
    pub fn from_state(x: &State) -> Self {
        let q = UnitQuaternion::from_euler_angles(x[6], x[7], x[8]);
        RigidBodyState {
            position_world: Vector3::new(x[0], x[1], x[2]),
            velocity_world: Vector3::new(x[3], x[4], x[5]),
            attitude: q.into_inner(),
            rate_body: Vector3::new(x[9], x[10], x[11]),
        }
    }

    /// The 12-dim controller state: p, v, Euler angles ZYX (roll, pitch, yaw), ω.
    pub fn to_state(&self) -> State {
        let (roll, pitch, yaw) = UnitQuaternion::new_unchecked(self.attitude).euler_angles();
        let (p, v, w) = (self.position_world, self.velocity_world, self.rate_body);
        State::from([
            p.x, p.y, p.z, v.x, v.y, v.z, roll, pitch, yaw, w.x, w.y, w.z,
        ])
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.position_world.iter().all(|v| v.is_finite())
            && self.velocity_world.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
            && self.rate_body.iter().all(|v| v.is_finite())
    }

    fn add_scaled(&self, d: &Derivative, h: f64) -> Self {
        RigidBodyState {
            position_world: self.position_world + d.p * h,
            velocity_world: self.velocity_world + d.v * h,
            attitude: self.attitude + d.q * h,
            rate_body: self.rate_body + d.w * h,
        }
    }
}

/// Third column of the rotation matrix of q (body z axis in world coordinates), for a
/// quaternion that need not be exactly unit (the RK4 stages are not renormalized).
#[inline]
fn body_z_world(q: &Quaternion<f64>) -> Vector3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Vector3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        w * w - x * x - y * y + z * z,
    )
}

/// Right-hand side of eq. 8.
#[inline]
fn derivative(s: &RigidBodyState, u: &Wrench, e: &EnvParams) -> Derivative {
    let inv_m = 1.0 / e.mass;
    let gravity = Vector3::new(0.0, 0.0, -GRAVITY);
    let v_dot = body_z_world(&s.attitude) * (u.thrust_n * inv_m)
        + gravity
        + (e.force_ext_world() - s.velocity_world * e.cdv) * inv_m;
    let q_dot = s.attitude * Quaternion::from_imag(s.rate_body) * 0.5;
    let j = e.inertia();
    let w = s.rate_body;
    let jw = j.component_mul(&w);
    let torque = -w.cross(&jw) + u.torque_body - w * e.cdw + e.torque_ext_body();
    Derivative {
        p: s.velocity_world,
        v: v_dot,
        q: q_dot,
        w: torque.component_div(&j),
    }
}

/// One classical Runge–Kutta (RK4) step of eq. 8 over `dt` [s] with the wrench held constant,
/// then renormalizes the quaternion.
#[inline]
pub fn rk4_step(s: &RigidBodyState, u: &Wrench, e: &EnvParams, dt: f64) -> RigidBodyState {
    let k1 = derivative(s, u, e);
    let k2 = derivative(&s.add_scaled(&k1, 0.5 * dt), u, e);
    let k3 = derivative(&s.add_scaled(&k2, 0.5 * dt), u, e);
    let k4 = derivative(&s.add_scaled(&k3, dt), u, e);
    let sixth = dt / 6.0;
    let mut next = RigidBodyState {
        position_world: s.position_world + (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * sixth,
        velocity_world: s.velocity_world + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * sixth,
        attitude: s.attitude + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * sixth,
        rate_body: s.rate_body + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * sixth,
    };
    next.attitude /= next.attitude.norm();
    next
}

/// Eq. 8 written in the 12-dim controller coordinates (p, v, roll/pitch/yaw ZYX, ω):
/// the same forces and torques, with the Euler-angle kinematics
/// [φ̇, θ̇, ψ̇]ᵀ = W(φ, θ) ω in place of the quaternion.
///
/// This is the nonlinear model that the hover linearization differentiates (and the finite
/// differences in the tests check). Singular at θ = ±π/2.
pub fn state_derivative(
    x: &State,
    thrust_n: f64,
    torque_body: &Vector3<f64>,
    e: &EnvParams,
) -> State {
    let q = UnitQuaternion::from_euler_angles(x[6], x[7], x[8]).into_inner();
    let s = RigidBodyState {
        position_world: Vector3::new(x[0], x[1], x[2]),
        velocity_world: Vector3::new(x[3], x[4], x[5]),
        attitude: q,
        rate_body: Vector3::new(x[9], x[10], x[11]),
    };
    let d = derivative(
        &s,
        &Wrench {
            thrust_n,
            torque_body: *torque_body,
        },
        e,
    );
    let (sr, cr) = x[6].sin_cos();
    let (tp, cp) = (x[7].tan(), x[7].cos());
    let w = s.rate_body;
    let roll_dot = w.x + sr * tp * w.y + cr * tp * w.z;
    let pitch_dot = cr * w.y - sr * w.z;
    let yaw_dot = (sr * w.y + cr * w.z) / cp;
    State::from([
        d.p.x, d.p.y, d.p.z, d.v.x, d.v.y, d.v.z, roll_dot, pitch_dot, yaw_dot, d.w.x, d.w.y, d.w.z,
    ])
}

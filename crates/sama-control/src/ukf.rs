//! An unscented Kalman filter that estimates the external force and torque (paper ref.
//! "tagliabue2019robust"), and `rtmpc-do`: RTMPC on the nominal model with that estimate as its
//! affine term — the paper's adaptive model-based baseline.
//!
//! Filter state s = (x (12), f_ext (3, world) [N], τ_ext (3, body) [N m]) ∈ R¹⁸. Process: eq. 8
//! in the controller coordinates ([`sama_sim::state_derivative`]) at the *nominal* mass,
//! inertia, drag and arm, driven by the wrench of the last commanded rotor thrusts (clipped
//! as the plant clips them), one RK4 step of 2 ms; the disturbance is a random walk. Whatever
//! the nominal model gets wrong (mass, drag, arm) therefore shows up in the estimate too, which
//! is what lets the MPC compensate it. Measurement: the full 12-dim state, so the update is
//! the linear Kalman update; the prediction propagates 2n + 1 sigma points with the spherical
//! (cubature) weights α = 1, β = 0, κ = 0: W_0 = 0, W_i = 1/(2n).
#![allow(non_snake_case)]

use nalgebra::{Cholesky, SMatrix, SVector, Vector3};

use sama_sim::{
    state_derivative, Controller, ControllerStats, EnvParams, Observation, RotorThrusts, State,
    Vehicle, DT_S,
};

use crate::input::{rotor_thrusts, wrap_angle};
use crate::linearize::NX;
use crate::rtmpc::{Rtmpc, RtmpcConfig};

/// Filter state dimension.
pub const NS: usize = 18;
type Vs = SVector<f64, NS>;
type Ms = SMatrix<f64, NS, NS>;

/// Noise levels of the filter (standard deviations; process noise per 2 ms step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UkfNoise {
    /// Process noise on (p, v, angles, ω) per step.
    pub process_state: [f64; 4],
    /// Random-walk step of f_ext [N] and τ_ext [N m].
    pub process_disturbance: [f64; 2],
    /// Measurement noise on (p [m], v [m/s], angles [rad], ω [rad/s]).
    pub measurement: [f64; 4],
    /// Initial standard deviation of f_ext [N] and τ_ext [N m].
    pub initial_disturbance: [f64; 2],
}

impl Default for UkfNoise {
    fn default() -> Self {
        UkfNoise {
            process_state: [1e-5, 1e-4, 1e-5, 1e-3],
            process_disturbance: [0.1, 0.01],
            measurement: [1e-3, 1e-3, 1e-3, 1e-2],
            initial_disturbance: [3.0, 0.5],
        }
    }
}

fn group_diag(state: [f64; 4], dist: Option<[f64; 2]>) -> Vs {
    Vs::from_fn(|i, _| {
        let s = if i < 12 {
            state[i / 3]
        } else {
            dist.map_or(0.0, |d| d[(i - 12) / 3])
        };
        s * s
    })
}

/// The disturbance-observer UKF.
#[derive(Debug, Clone)]
pub struct DisturbanceUkf {
    vehicle: Vehicle,
    nominal: EnvParams,
    noise: UkfNoise,
    s: Vs,
    P: Ms,
    Qn: Ms,
    Rn: SMatrix<f64, NX, NX>,
    initialized: bool,
}

impl DisturbanceUkf {
    /// A filter on the nominal model of `vehicle`.
    pub fn new(vehicle: &Vehicle, noise: UkfNoise) -> Self {
        DisturbanceUkf {
            vehicle: vehicle.clone(),
            nominal: vehicle.nominal_params(),
            noise,
            s: Vs::zeros(),
            P: Ms::zeros(),
            Qn: Ms::from_diagonal(&group_diag(
                noise.process_state,
                Some(noise.process_disturbance),
            )),
            Rn: SMatrix::from_diagonal(&group_diag(noise.measurement, None).fixed_rows::<NX>(0)),
            initialized: false,
        }
    }

    /// Forgets the estimate.
    pub fn reset(&mut self) {
        self.initialized = false;
    }

    /// The estimated external force, world frame [N].
    pub fn force(&self) -> Vector3<f64> {
        Vector3::new(self.s[12], self.s[13], self.s[14])
    }

    /// The estimated external torque, body frame [N m].
    pub fn torque(&self) -> Vector3<f64> {
        Vector3::new(self.s[15], self.s[16], self.s[17])
    }

    /// The nominal e with the estimated force and torque: what `rtmpc-do` plans with.
    pub fn params(&self) -> EnvParams {
        self.params_of(&self.s)
    }

    /// The nominal e with the disturbance entries of the filter state `s`.
    fn params_of(&self, s: &Vs) -> EnvParams {
        let mut e = self.nominal;
        e.fext_x = s[12];
        e.fext_y = s[13];
        e.fext_z = s[14];
        e.text_x = s[15];
        e.text_y = s[16];
        e.text_z = s[17];
        e
    }

    fn process(&self, s: &Vs, thrust_n: f64, torque: &Vector3<f64>) -> Vs {
        let e = self.params_of(s);
        let x: State = s.fixed_rows::<NX>(0).into_owned();
        let f = |x: &State| state_derivative(x, thrust_n, torque, &e);
        let h = DT_S;
        let k1 = f(&x);
        let k2 = f(&(x + k1 * (0.5 * h)));
        let k3 = f(&(x + k2 * (0.5 * h)));
        let k4 = f(&(x + k3 * h));
        let xn = x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        let mut out = *s;
        out.fixed_rows_mut::<NX>(0).copy_from(&xn);
        out
    }

    /// Prediction over one step with the rotor thrusts `applied` (clipped), then the update
    /// with the measured state `x`. The first call only initializes from `x`.
    pub fn step(&mut self, x: &State, applied: Option<&RotorThrusts>) {
        if !self.initialized {
            self.s = Vs::zeros();
            self.s.fixed_rows_mut::<NX>(0).copy_from(x);
            let mut p0 = group_diag(self.noise.measurement, Some(self.noise.initial_disturbance));
            for i in 0..NX {
                p0[i] = p0[i].max(1e-12);
            }
            self.P = Ms::from_diagonal(&p0);
            self.initialized = true;
            return;
        }
        if let Some(f) = applied {
            let (thrust, torque) = self.vehicle.wrench(f, self.nominal.arm);
            self.predict(thrust, &torque);
        }
        self.update(x);
    }

    fn predict(&mut self, thrust_n: f64, torque: &Vector3<f64>) {
        let Some(chol) = Cholesky::new((self.P + self.P.transpose()) * 0.5) else {
            // keep the mean, reinflate the covariance
            self.P = self.Qn * 100.0 + Ms::identity() * 1e-12;
            return;
        };
        let L = chol.l() * (NS as f64).sqrt();
        let w = 1.0 / (2 * NS) as f64;
        let mut mean = Vs::zeros();
        let mut pts = [Vs::zeros(); 2 * NS];
        for j in 0..NS {
            let col = L.column(j).into_owned();
            pts[2 * j] = self.process(&(self.s + col), thrust_n, torque);
            pts[2 * j + 1] = self.process(&(self.s - col), thrust_n, torque);
        }
        for p in &pts {
            mean += p * w;
        }
        let mut P = self.Qn;
        for p in &pts {
            let d = p - mean;
            P += d * d.transpose() * w;
        }
        self.s = mean;
        self.P = P;
    }

    fn update(&mut self, x: &State) {
        let Pxx: SMatrix<f64, NX, NX> = self.P.fixed_view::<NX, NX>(0, 0).into_owned();
        let Psx: SMatrix<f64, NS, NX> = self.P.fixed_view::<NS, NX>(0, 0).into_owned();
        let Some(S) = Cholesky::new(Pxx + self.Rn) else {
            return;
        };
        let mut y: State = x - self.s.fixed_rows::<NX>(0);
        y[8] = wrap_angle(y[8]);
        // K = Psx S⁻¹, computed as (S⁻¹ Psxᵀ)ᵀ
        let K = S.solve(&Psx.transpose()).transpose();
        self.s += K * y;
        let P = self.P - K * Psx.transpose();
        self.P = (P + P.transpose()) * 0.5;
    }
}

/// `rtmpc-do`: the RTMPC on the nominal model with the UKF's force and torque estimate as its
/// affine term. Sees only the state (no privileged e).
#[derive(Debug, Clone)]
pub struct RtmpcDo {
    core: Rtmpc,
    ukf: DisturbanceUkf,
    vehicle: Vehicle,
    last: Option<RotorThrusts>,
}

impl RtmpcDo {
    /// An RTMPC+DO for `vehicle`.
    pub fn new(vehicle: &Vehicle, cfg: &RtmpcConfig, noise: UkfNoise) -> Self {
        RtmpcDo {
            core: Rtmpc::new(vehicle, cfg),
            ukf: DisturbanceUkf::new(vehicle, noise),
            vehicle: vehicle.clone(),
            last: None,
        }
    }

    /// The observer (its current estimate).
    pub fn observer(&self) -> &DisturbanceUkf {
        &self.ukf
    }

    /// The RTMPC inside.
    pub fn core(&self) -> &Rtmpc {
        &self.core
    }
}

impl Controller for RtmpcDo {
    fn name(&self) -> &str {
        "rtmpc-do"
    }

    fn reset(&mut self) {
        self.core.reset();
        self.ukf.reset();
        self.last = None;
    }

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        self.ukf.step(obs.state, self.last.as_ref());
        let e = self.ukf.params();
        let u = self.core.control(obs.state, obs.reference, &e);
        let f = rotor_thrusts(&self.vehicle, &e, obs.state, &u);
        self.last = Some(self.vehicle.clip(f));
        f
    }

    fn stats(&self) -> ControllerStats {
        ControllerStats {
            solver_failures: self.core.stats().solver_failures,
        }
    }
}

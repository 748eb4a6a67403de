//! The episode runner: the 500 Hz loop of DESIGN.md §1, its per-step log, end status and
//! metrics.
//!
//! One step k (t = k·dt):
//! 1. e_k = the scenario's e at the current position (base process + regions);
//! 2. the controller sees x_k, the reference window at t and, if privileged, e_k;
//! 3. its thrusts are clipped to the rotor limits and held over the step (zero-order hold);
//! 4. RK4 integrates eq. 8 over dt; the base process advances.
//!
//! The episode ends `Completed` after the trajectory's duration, or `Diverged` as soon as the
//! controller returns a non-finite thrust, the state becomes non-finite, or the position error
//! exceeds the safety bound.

use std::io::Write;

use nalgebra::Vector3;

use crate::controller::{Access, Controller, Latent, Observation, N_LATENT};
use crate::dynamics::{rk4_step, RigidBodyState, Wrench};
use crate::params::EnvParams;
use crate::scenario::Environment;
use crate::trajectory::{RefPoint, Trajectory};
use crate::vehicle::{RotorThrusts, Vehicle};
use crate::State;

/// Simulation and control step [s]: 500 Hz (paper §V-A).
pub const DT_S: f64 = 0.002;

/// Settings of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeConfig {
    /// Integration and control step [s]; 0.002.
    pub dt_s: f64,
    /// Episode length [s]; `None` takes the trajectory's duration (10 s for the curves).
    pub duration_s: Option<f64>,
    /// Position error beyond which the episode is stopped as diverged [m]; typical 5.
    pub max_position_error_m: f64,
    /// Keep the per-step log (needed for CSV output and replay).
    pub record: bool,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            dt_s: DT_S,
            duration_s: None,
            max_position_error_m: 5.0,
            record: true,
        }
    }
}

/// Why an episode stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DivergeReason {
    /// The controller returned a NaN or infinite thrust.
    NonFiniteAction,
    /// The integrated state became NaN or infinite.
    NonFiniteState,
    /// The position error exceeded [`EpisodeConfig::max_position_error_m`].
    PositionErrorExceeded,
}

impl DivergeReason {
    /// Short name for reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            DivergeReason::NonFiniteAction => "non_finite_action",
            DivergeReason::NonFiniteState => "non_finite_state",
            DivergeReason::PositionErrorExceeded => "position_error_exceeded",
        }
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// Ran for the whole duration.
    Completed,
    /// Stopped at `step`.
    Diverged {
        /// The step at which it stopped.
        step: usize,
        /// Why.
        reason: DivergeReason,
    },
}

impl EpisodeEnd {
    /// `completed` or `diverged: <reason>`.
    pub fn describe(&self) -> String {
        match self {
            EpisodeEnd::Completed => "completed".into(),
            EpisodeEnd::Diverged { step, reason } => {
                format!("diverged at step {step}: {}", reason.as_str())
            }
        }
    }
}

/// One logged step: the state at t, what acted over [t, t + dt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// Time [s].
    pub t: f64,
    /// Full simulator state at t.
    pub state: RigidBodyState,
    /// The 12-dim controller state at t.
    pub x: State,
    /// The reference at t.
    pub reference: RefPoint,
    /// Commanded rotor thrusts after clipping [N].
    pub thrusts: RotorThrusts,
    /// The e applied over the step.
    pub params: EnvParams,
    /// z and ẑ, for controllers that have them.
    pub latent: Option<Latent>,
}

/// Metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSummary {
    /// How it ended.
    pub end: EpisodeEnd,
    /// Steps simulated.
    pub steps: usize,
    /// Average position error: mean of ‖p − p_ref‖ over the steps simulated [m].
    pub ape_m: f64,
    /// Largest position error [m], the one that ended a diverged episode included.
    pub max_error_m: f64,
    /// Steps at which the state was outside the state constraint set X.
    pub violations: usize,
    /// The controller's solver failures.
    pub solver_failures: usize,
}

impl EpisodeSummary {
    /// Robust: it ran for the whole duration and never left the state constraint set X
    /// (docs/reproduce.md, "Tolerances of robustness").
    pub fn is_robust(&self) -> bool {
        self.end == EpisodeEnd::Completed && self.violations == 0
    }
}

/// The result of [`run_episode`].
#[derive(Debug, Clone)]
pub struct Episode {
    /// Metrics.
    pub summary: EpisodeSummary,
    /// Per-step log (empty unless [`EpisodeConfig::record`]).
    pub log: Vec<StepRecord>,
}

/// Runs one episode of `controller` on `trajectory` in the environment realization `env`,
/// starting at rest at the trajectory's first point.
pub fn run_episode(
    vehicle: &Vehicle,
    env: &mut Environment,
    trajectory: &Trajectory,
    controller: &mut dyn Controller,
    config: &EpisodeConfig,
) -> Episode {
    let dt = config.dt_s;
    let duration = config.duration_s.unwrap_or_else(|| trajectory.duration_s());
    let n_steps = (duration / dt).round() as usize;
    let bounds = *vehicle.state_bounds();
    let privileged = controller.access() == Access::Privileged;
    controller.reset();

    let mut state = RigidBodyState::at_rest(trajectory.sample(0.0).position_world);
    let mut log = Vec::with_capacity(if config.record { n_steps } else { 0 });
    let (mut sum_err, mut max_err, mut violations) = (0.0, 0.0f64, 0usize);
    let mut end = EpisodeEnd::Completed;
    let mut steps = 0;

    for k in 0..n_steps {
        let t = k as f64 * dt;
        let x = state.to_state();
        let reference = trajectory.sample(t);
        let err = (state.position_world - reference.position_world).norm();
        if err > config.max_position_error_m {
            // The error that ended the episode is its largest; the APE stays the mean over
            // the steps the controller flew (this state was never handed to it).
            max_err = max_err.max(err);
            end = EpisodeEnd::Diverged {
                step: k,
                reason: DivergeReason::PositionErrorExceeded,
            };
            break;
        }
        let e = env.params_at(&state.position_world);
        let window = trajectory.window(t);
        let obs = Observation {
            t,
            state: &x,
            reference: &window,
            privileged: privileged.then_some(&e),
        };
        let raw = controller.act(&obs);
        if !raw.is_finite() || raw.len() != vehicle.rotor_count() {
            end = EpisodeEnd::Diverged {
                step: k,
                reason: DivergeReason::NonFiniteAction,
            };
            break;
        }
        let thrusts = vehicle.clip(raw);
        let (thrust_n, torque_body) = vehicle.wrench(&thrusts, e.arm);

        sum_err += err;
        max_err = max_err.max(err);
        violations += usize::from(!bounds.contains(&x));
        steps += 1;
        if config.record {
            log.push(StepRecord {
                t,
                state,
                x,
                reference,
                thrusts,
                params: e,
                latent: controller.latent(),
            });
        }

        state = rk4_step(
            &state,
            &Wrench {
                thrust_n,
                torque_body,
            },
            &e,
            dt,
        );
        if !state.is_finite() {
            end = EpisodeEnd::Diverged {
                step: k + 1,
                reason: DivergeReason::NonFiniteState,
            };
            break;
        }
        env.advance();
    }

    Episode {
        summary: EpisodeSummary {
            end,
            steps,
            ape_m: if steps > 0 {
                sum_err / steps as f64
            } else {
                f64::NAN
            },
            max_error_m: max_err,
            violations,
            solver_failures: controller.stats().solver_failures,
        },
        log,
    }
}

/// The CSV header of DESIGN.md §4 for `n_rotors` rotors, with z/ẑ columns if `latent`.
pub fn csv_header(n_rotors: usize, latent: bool) -> Vec<String> {
    let mut h: Vec<String> = [
        "t", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz", "qw",
        "qx", "qy", "qz", "ref_px", "ref_py", "ref_pz", "ref_vx", "ref_vy", "ref_vz",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    h.extend((1..=n_rotors).map(|i| format!("f{i}")));
    h.extend(EnvParams::NAMES.iter().map(|s| s.to_string()));
    if latent {
        h.extend((1..=N_LATENT).map(|i| format!("z{i}")));
        h.extend((1..=N_LATENT).map(|i| format!("zhat{i}")));
    }
    h
}

/// Writes the per-step log as CSV (DESIGN.md §4). Numbers are written in Rust's shortest
/// round-trip form, so parsing them back gives the same bits (the replay test relies on it).
pub fn write_csv(log: &[StepRecord], n_rotors: usize, out: &mut dyn Write) -> std::io::Result<()> {
    let latent = log.iter().any(|r| r.latent.is_some());
    writeln!(out, "{}", csv_header(n_rotors, latent).join(","))?;
    let mut line = String::with_capacity(1024);
    for r in log {
        line.clear();
        let s = &r.state;
        let q = &s.attitude;
        let mut fields: Vec<f64> = Vec::with_capacity(64);
        fields.push(r.t);
        fields.extend(r.x.iter());
        fields.extend([q.w, q.i, q.j, q.k]);
        fields.extend(r.reference.position_world.iter());
        fields.extend(r.reference.velocity_world.iter());
        fields.extend(r.thrusts.as_slice());
        fields.extend(r.params.to_array());
        if latent {
            let l = r.latent.unwrap_or(Latent {
                z: [f64::NAN; N_LATENT],
                z_hat: [f64::NAN; N_LATENT],
            });
            fields.extend(l.z);
            fields.extend(l.z_hat);
        }
        for (i, v) in fields.iter().enumerate() {
            use std::fmt::Write as _;
            if i > 0 {
                line.push(',');
            }
            write!(line, "{v}").expect("writing to a String cannot fail");
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// The state of a CSV row's `px … wz` and `qw … qz` columns, as the replay needs it.
pub fn state_from_columns(p: [f64; 3], v: [f64; 3], q: [f64; 4], w: [f64; 3]) -> RigidBodyState {
    RigidBodyState {
        position_world: Vector3::from(p),
        velocity_world: Vector3::from(v),
        attitude: nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]),
        rate_body: Vector3::from(w),
    }
}

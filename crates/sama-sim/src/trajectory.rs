//! Reference trajectories (DESIGN.md §3) and the reference window x_ref that the expert and the
//! policies see (paper §V-A: the next 1 s at 0.04 s, N = 25, a 300-dim input).
//!
//! The built-in curves are traversed once in [`TRAVERSE_S`] with the minimum-jerk timing
//! s(t) = 2π(10τ³ − 15τ⁴ + 6τ⁵), τ = (t − 1 s)/8 s, with [`HOLD_S`] of hover before and after:
//!
//! * heart: x = k·16 sin³s, y = k(13 cos s − 5 cos 2s − 2 cos 3s − cos 4s), k = 3/32 m;
//! * eight: x = A sin s, y = A sin s cos s, A = 1.536 m;
//!
//! both at z = 1 m with a top speed of about 3.2 m/s. A user trajectory is a CSV file
//! `t,px,py,pz[,vx,vy,vz]`, linearly interpolated; without velocity columns the velocities are
//! central differences of the samples. Past its end the last point is held at rest.

use std::f64::consts::PI;
use std::path::Path;

use nalgebra::Vector3;

use crate::error::{num, read_text, ConfigError};
use crate::State;

/// Number of points in the reference window (the MPC horizon N).
pub const WINDOW_LEN: usize = 25;
/// Spacing of the window's points [s] (the MPC's planning step).
pub const WINDOW_DT: f64 = 0.04;
/// Hover before and after the built-in curves [s].
pub const HOLD_S: f64 = 1.0;
/// Duration of one traversal of a built-in curve [s].
pub const TRAVERSE_S: f64 = 8.0;
/// Height of the built-in curves [m].
pub const HEIGHT_M: f64 = 1.0;
/// Heart scale k [m].
pub const HEART_SCALE_M: f64 = 3.0 / 32.0;
/// Eight amplitude A [m].
pub const EIGHT_AMPLITUDE_M: f64 = 1.536;

/// A reference position and velocity at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefPoint {
    /// Desired position, world frame [m].
    pub position_world: Vector3<f64>,
    /// Desired velocity, world frame [m/s].
    pub velocity_world: Vector3<f64>,
}

impl RefPoint {
    /// As a 12-dim state: position and velocity, all other entries zero (DESIGN.md §2).
    pub fn to_state(&self) -> State {
        let (p, v) = (self.position_world, self.velocity_world);
        State::from([p.x, p.y, p.z, v.x, v.y, v.z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    }
}

/// The reference window x_ref: [`WINDOW_LEN`] reference states at t, t + 0.04 s, …, t + 0.96 s.
///
/// # Shapes
/// `points`: 25 × 12 (positions and velocities; angles and rates zero), flattened row-major it
/// is the paper's 300-dim input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefWindow {
    /// The reference states, first at the current time.
    pub points: [State; WINDOW_LEN],
}

impl RefWindow {
    /// The reference state at the current time.
    pub fn first(&self) -> &State {
        &self.points[0]
    }

    /// The window flattened row-major (25 × 12 → 300).
    pub fn flatten(&self) -> [f64; WINDOW_LEN * 12] {
        let mut out = [0.0; WINDOW_LEN * 12];
        for (k, p) in self.points.iter().enumerate() {
            out[12 * k..12 * k + 12].copy_from_slice(p.as_slice());
        }
        out
    }
}

/// A closed curve of DESIGN.md §3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curve {
    /// The heart.
    Heart,
    /// The figure eight.
    Eight,
}

/// A trajectory: a built-in curve or samples from a CSV file.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// A built-in closed curve with hover before and after.
    Curve(Curve),
    /// Samples read from a file.
    Samples(SampledTrajectory),
}

/// Minimum-jerk phase s(τ) = 2π(10τ³ − 15τ⁴ + 6τ⁵) and ds/dτ for τ clamped to [0, 1].
fn min_jerk(tau: f64) -> (f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0);
    }
    if tau >= 1.0 {
        return (2.0 * PI, 0.0);
    }
    let t2 = tau * tau;
    let t3 = t2 * tau;
    let s = 2.0 * PI * (10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2);
    let ds = 2.0 * PI * (30.0 * t2 - 60.0 * t3 + 30.0 * t3 * tau);
    (s, ds)
}

impl Curve {
    /// Position in the plane and its derivative with respect to the phase s.
    fn shape(&self, s: f64) -> ([f64; 2], [f64; 2]) {
        match self {
            Curve::Heart => {
                let k = HEART_SCALE_M;
                let (sn, cs) = s.sin_cos();
                let x = k * 16.0 * sn.powi(3);
                let y = k
                    * (13.0 * cs - 5.0 * (2.0 * s).cos() - 2.0 * (3.0 * s).cos() - (4.0 * s).cos());
                let dx = k * 48.0 * sn * sn * cs;
                let dy = k
                    * (-13.0 * sn
                        + 10.0 * (2.0 * s).sin()
                        + 6.0 * (3.0 * s).sin()
                        + 4.0 * (4.0 * s).sin());
                ([x, y], [dx, dy])
            }
            Curve::Eight => {
                let a = EIGHT_AMPLITUDE_M;
                let (sn, cs) = s.sin_cos();
                ([a * sn, a * sn * cs], [a * cs, a * (cs * cs - sn * sn)])
            }
        }
    }

    fn sample(&self, t: f64) -> RefPoint {
        let tau = (t - HOLD_S) / TRAVERSE_S;
        let (s, ds_dtau) = min_jerk(tau);
        let ([x, y], [dx, dy]) = self.shape(s);
        let ds_dt = ds_dtau / TRAVERSE_S;
        RefPoint {
            position_world: Vector3::new(x, y, HEIGHT_M),
            velocity_world: Vector3::new(dx * ds_dt, dy * ds_dt, 0.0),
        }
    }
}

/// The built-in trajectories, which [`Trajectory::resolve`] takes by name before any file.
pub const BUILTIN_TRAJECTORIES: [&str; 2] = ["heart", "eight"];

impl Trajectory {
    /// The built-in heart.
    pub fn heart() -> Self {
        Trajectory::Curve(Curve::Heart)
    }

    /// The built-in figure eight.
    pub fn eight() -> Self {
        Trajectory::Curve(Curve::Eight)
    }

    /// Whether `name` is a built-in trajectory, which [`Trajectory::resolve`] takes before any
    /// file.
    pub fn is_builtin(name: &str) -> bool {
        BUILTIN_TRAJECTORIES.contains(&name)
    }

    /// `heart`, `eight`, or a path to a CSV file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ConfigError> {
        match name_or_path {
            "heart" => Ok(Self::heart()),
            "eight" => Ok(Self::eight()),
            other => {
                let path = Path::new(other);
                if path.extension().is_some_and(|e| e == "csv") || path.exists() {
                    Ok(Trajectory::Samples(SampledTrajectory::from_file(path)?))
                } else {
                    Err(ConfigError::UnknownName {
                        kind: "trajectory",
                        name: other.to_string(),
                        expected: BUILTIN_TRAJECTORIES.join(", "),
                        extension: "csv",
                    })
                }
            }
        }
    }

    /// Name for reports: `heart`, `eight`, or the file name.
    pub fn name(&self) -> String {
        match self {
            Trajectory::Curve(Curve::Heart) => "heart".into(),
            Trajectory::Curve(Curve::Eight) => "eight".into(),
            Trajectory::Samples(s) => s.name.clone(),
        }
    }

    /// Episode length [s]: 10 s for the curves, the last sample's time for a file.
    pub fn duration_s(&self) -> f64 {
        match self {
            Trajectory::Curve(_) => HOLD_S + TRAVERSE_S + HOLD_S,
            Trajectory::Samples(s) => *s.t.last().expect("checked non-empty"),
        }
    }

    /// The reference at time `t` [s].
    pub fn sample(&self, t: f64) -> RefPoint {
        match self {
            Trajectory::Curve(c) => c.sample(t),
            Trajectory::Samples(s) => s.sample(t),
        }
    }

    /// Where the reference first leaves the state constraint set X of `bounds` (its positions
    /// and velocities, sampled every 10 ms over the episode and the window past its end), as
    /// a sentence for a note; None if it stays inside. A reference outside X asks the expert
    /// for plans it cannot make (its QP keeps the state in X ⊖ Z).
    pub fn leaves(&self, bounds: &crate::StateBounds) -> Option<String> {
        let (lo, hi) = bounds.as_box();
        let names = ["p_x", "p_y", "p_z", "v_x", "v_y", "v_z"];
        let end = self.duration_s() + (WINDOW_LEN - 1) as f64 * WINDOW_DT;
        let steps = (end / 0.01).ceil() as usize;
        (0..=steps).find_map(|k| {
            let t = k as f64 * 0.01;
            let x = self.sample(t).to_state();
            (0..6).find(|&j| x[j] < lo[j] || x[j] > hi[j]).map(|j| {
                let unit = if j < 3 { "m" } else { "m/s" };
                format!(
                    "at t = {t:.2} s its {} = {:.3} {unit} is outside [{}, {}] {unit}",
                    names[j], x[j], lo[j], hi[j]
                )
            })
        })
    }

    /// The reference window at time `t`: samples at t + n·0.04 s, n = 0…24.
    pub fn window(&self, t: f64) -> RefWindow {
        let mut points = [State::zeros(); WINDOW_LEN];
        for (n, p) in points.iter_mut().enumerate() {
            *p = self.sample(t + n as f64 * WINDOW_DT).to_state();
        }
        RefWindow { points }
    }
}

/// A trajectory given by samples (t, p, v), linearly interpolated.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledTrajectory {
    name: String,
    t: Vec<f64>,
    p: Vec<Vector3<f64>>,
    v: Vec<Vector3<f64>>,
}

/// The columns a trajectory CSV must have, and the velocity columns it may have (all or none).
const REQUIRED: [&str; 4] = ["t", "px", "py", "pz"];
const VELOCITY: [&str; 3] = ["vx", "vy", "vz"];

/// The shortest trajectory file [s]: one 2 ms control step.
pub const MIN_DURATION_S: f64 = crate::episode::DT_S;
/// The longest trajectory file [s]: an hour, 1.8 M control steps.
pub const MAX_DURATION_S: f64 = 3600.0;

impl SampledTrajectory {
    /// Reads `t,px,py,pz[,vx,vy,vz]` with a header row.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        Self::from_csv(&text, &path.display().to_string(), name)
    }

    /// Parses CSV text; `file` names it in errors.
    pub fn from_csv(text: &str, file: &str, name: String) -> Result<Self, ConfigError> {
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let headers = reader
            .headers()
            .map_err(|e| ConfigError::Parse {
                file: file.into(),
                line: 1,
                message: e.to_string(),
            })?
            .clone();
        for (i, h) in headers.iter().enumerate() {
            if !REQUIRED.contains(&h) && !VELOCITY.contains(&h) {
                return Err(ConfigError::invalid(
                    file,
                    "header",
                    format!("unknown column `{h}`: the columns are t,px,py,pz[,vx,vy,vz]"),
                ));
            }
            if headers.iter().take(i).any(|g| g == h) {
                return Err(ConfigError::invalid(
                    file,
                    "header",
                    format!("column `{h}` appears twice"),
                ));
            }
        }
        let col = |name: &str| headers.iter().position(|h| h == name);
        let mut idx = [0usize; 4];
        for (k, name) in REQUIRED.iter().enumerate() {
            idx[k] = col(name).ok_or_else(|| {
                ConfigError::invalid(
                    file,
                    *name,
                    format!(
                        "header must have columns t,px,py,pz[,vx,vy,vz], got `{}`",
                        headers.iter().collect::<Vec<_>>().join(",")
                    ),
                )
            })?;
        }
        let vel: Vec<Option<usize>> = VELOCITY.iter().map(|n| col(n)).collect();
        let has_vel = match vel.iter().filter(|v| v.is_some()).count() {
            0 => false,
            3 => true,
            _ => {
                return Err(ConfigError::invalid(
                    file,
                    "vx,vy,vz",
                    "give all three velocity columns or none",
                ))
            }
        };
        let (mut t, mut p, mut v) = (Vec::new(), Vec::new(), Vec::new());
        for (row, record) in reader.records().enumerate() {
            let line = row + 2;
            let record = record.map_err(|e| ConfigError::Parse {
                file: file.into(),
                line,
                message: e.to_string(),
            })?;
            let get = |i: usize, name: &str| -> Result<f64, ConfigError> {
                let s = record.get(i).unwrap_or("");
                let x: f64 = s.parse().map_err(|_| ConfigError::Parse {
                    file: file.into(),
                    line,
                    message: format!("column `{name}`: expected a number, got `{s}`"),
                })?;
                if x.is_finite() {
                    Ok(x)
                } else {
                    Err(ConfigError::Parse {
                        file: file.into(),
                        line,
                        message: format!("column `{name}`: must be finite, got `{s}`"),
                    })
                }
            };
            let ti = get(idx[0], "t")?;
            if let Some(&prev) = t.last() {
                if ti <= prev {
                    return Err(ConfigError::Parse {
                        file: file.into(),
                        line,
                        message: format!(
                            "column `t`: must increase strictly, got {} after {}",
                            num(ti),
                            num(prev)
                        ),
                    });
                }
            } else if ti < 0.0 {
                return Err(ConfigError::Parse {
                    file: file.into(),
                    line,
                    message: format!("column `t`: must be >= 0, got {}", num(ti)),
                });
            }
            t.push(ti);
            p.push(Vector3::new(
                get(idx[1], "px")?,
                get(idx[2], "py")?,
                get(idx[3], "pz")?,
            ));
            if has_vel {
                let vi: Vec<usize> = vel.iter().map(|c| c.expect("checked")).collect();
                v.push(Vector3::new(
                    get(vi[0], "vx")?,
                    get(vi[1], "vy")?,
                    get(vi[2], "vz")?,
                ));
            }
        }
        if t.len() < 2 {
            return Err(ConfigError::invalid(
                file,
                "rows",
                format!("needs at least 2 samples, got {}", t.len()),
            ));
        }
        let end = t[t.len() - 1];
        if !(MIN_DURATION_S..=MAX_DURATION_S).contains(&end) {
            return Err(ConfigError::invalid(
                file,
                "t",
                format!(
                    "the last sample must be at {MIN_DURATION_S} s to {MAX_DURATION_S} s \
                     (one control step to an hour), got {} s",
                    num(end)
                ),
            ));
        }
        if !has_vel {
            v = central_differences(&t, &p);
        }
        Ok(SampledTrajectory { name, t, p, v })
    }

    fn sample(&self, t: f64) -> RefPoint {
        let n = self.t.len();
        if t <= self.t[0] {
            return RefPoint {
                position_world: self.p[0],
                velocity_world: if t == self.t[0] {
                    self.v[0]
                } else {
                    Vector3::zeros()
                },
            };
        }
        if t >= self.t[n - 1] {
            return RefPoint {
                position_world: self.p[n - 1],
                velocity_world: if t == self.t[n - 1] {
                    self.v[n - 1]
                } else {
                    Vector3::zeros()
                },
            };
        }
        // First index with self.t[i] > t; then t lies in [t[i-1], t[i]).
        let i = self.t.partition_point(|&ti| ti <= t);
        let a = (t - self.t[i - 1]) / (self.t[i] - self.t[i - 1]);
        RefPoint {
            position_world: self.p[i - 1].lerp(&self.p[i], a),
            velocity_world: self.v[i - 1].lerp(&self.v[i], a),
        }
    }
}

/// Velocities by central differences on a non-uniform grid, one-sided at the ends.
fn central_differences(t: &[f64], p: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let n = t.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            (p[b] - p[a]) / (t[b] - t[a])
        })
        .collect()
}

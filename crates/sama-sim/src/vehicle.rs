//! The vehicle as data: rotor geometry, spin directions, yaw-moment coefficient κ, thrust limits,
//! the state constraint set X and the train/test ranges of e (paper Table I).
//!
//! # Allocation
//! Rotor i sits at l·(cos α_i, sin α_i, 0) in the body frame and pushes f_i along +z_B, with a
//! reaction torque s_i κ f_i about z_B (s_i = ±1). The allocation (mixer) matrix M(l, κ) maps the
//! n rotor thrusts to the total thrust and body torques:
//!
//! ```text
//! [f_cmd]   [ 1          …  1          ]
//! [τ_x  ] = [ l sin α_1  …  l sin α_n  ] f,      M(l, κ) = D(l) M₁,  D(l) = diag(1, l, l, 1)
//! [τ_y  ]   [ −l cos α_1 … −l cos α_n  ]
//! [τ_z  ]   [ s_1 κ      …  s_n κ      ]
//! ```
//!
//! M has full row rank, so its pseudo-inverse is M⁺ = Mᵀ(MMᵀ)⁻¹ = M₁⁺ D(l)⁻¹: the unit-arm
//! pseudo-inverse is computed once and only scaled when l changes.

use std::path::Path;

use nalgebra::{DMatrix, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_name, num, parse_toml, read_text, ConfigError};
use crate::params::{EnvParams, ParamRanges};

/// The most rotors a vehicle may have (fixed so that thrust vectors live on the stack).
pub const MAX_ROTORS: usize = 12;

/// One thrust per rotor [N], in the vehicle's rotor order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorThrusts {
    len: usize,
    f: [f64; MAX_ROTORS],
}

impl RotorThrusts {
    /// `n` zero thrusts. Panics if `n > MAX_ROTORS` (a programming error: vehicles are checked).
    pub fn zeros(n: usize) -> Self {
        assert!(n <= MAX_ROTORS, "at most {MAX_ROTORS} rotors");
        RotorThrusts {
            len: n,
            f: [0.0; MAX_ROTORS],
        }
    }

    /// Thrusts from a slice; `None` if it has more than [`MAX_ROTORS`] entries.
    pub fn from_slice(f: &[f64]) -> Option<Self> {
        if f.len() > MAX_ROTORS {
            return None;
        }
        let mut t = Self::zeros(f.len());
        t.f[..f.len()].copy_from_slice(f);
        Some(t)
    }

    /// The thrusts [N].
    pub fn as_slice(&self) -> &[f64] {
        &self.f[..self.len]
    }

    /// The thrusts, mutable [N].
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.f[..self.len]
    }

    /// Number of rotors.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no rotors.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether every thrust is finite.
    pub fn is_finite(&self) -> bool {
        self.as_slice().iter().all(|f| f.is_finite())
    }
}

/// The state constraint set X: flight space, velocity, tilt and body-rate limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateBounds {
    /// Lower corner of the flight space, world frame [m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub position_min_m: [f64; 3],
    /// Upper corner of the flight space, world frame [m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub position_max_m: [f64; 3],
    /// Largest |v| per world axis [m/s]; typical 5.
    pub velocity_max_m_s: f64,
    /// Largest |roll| and |pitch| [rad]; typical 0.8–1.0 (the heart under wind needs 0.77).
    pub tilt_max_rad: f64,
    /// Largest |ω| per body axis [rad/s]; typical 10.
    pub rate_max_rad_s: f64,
}

impl StateBounds {
    /// Whether the 12-dim controller state x (p, v, roll/pitch/yaw, ω) lies in X.
    /// Yaw is unbounded.
    pub fn contains(&self, x: &crate::State) -> bool {
        (0..3).all(|i| self.position_min_m[i] <= x[i] && x[i] <= self.position_max_m[i])
            && (3..6).all(|i| x[i].abs() <= self.velocity_max_m_s)
            && (6..8).all(|i| x[i].abs() <= self.tilt_max_rad)
            && (9..12).all(|i| x[i].abs() <= self.rate_max_rad_s)
    }

    /// Lower and upper bounds of X per state entry (yaw: ±∞), in the 12-state order.
    pub fn as_box(&self) -> ([f64; 12], [f64; 12]) {
        let (v, a, w) = (
            self.velocity_max_m_s,
            self.tilt_max_rad,
            self.rate_max_rad_s,
        );
        let p0 = self.position_min_m;
        let p1 = self.position_max_m;
        let inf = f64::INFINITY;
        (
            [p0[0], p0[1], p0[2], -v, -v, -v, -a, -a, -inf, -w, -w, -w],
            [p1[0], p1[1], p1[2], v, v, v, a, a, inf, w, w, w],
        )
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        for i in 0..3 {
            check_finite(file, "state_bounds.position_min_m", self.position_min_m[i])?;
            check_finite(file, "state_bounds.position_max_m", self.position_max_m[i])?;
            if self.position_min_m[i] >= self.position_max_m[i] {
                return Err(ConfigError::invalid(
                    file,
                    "state_bounds.position_max_m",
                    format!(
                        "must exceed position_min_m on every axis, got {:?} and {:?}",
                        self.position_min_m, self.position_max_m
                    ),
                ));
            }
        }
        for (name, v) in [
            ("velocity_max_m_s", self.velocity_max_m_s),
            ("tilt_max_rad", self.tilt_max_rad),
            ("rate_max_rad_s", self.rate_max_rad_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ConfigError::invalid(
                    file,
                    format!("state_bounds.{name}"),
                    format!("must be > 0 and finite, got {}", num(v)),
                ));
            }
        }
        if self.tilt_max_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(ConfigError::invalid(
                file,
                "state_bounds.tilt_max_rad",
                format!("must be < pi/2, got {}", num(self.tilt_max_rad)),
            ));
        }
        Ok(())
    }
}

/// One rotor as written in the vehicle file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotorConfig {
    /// Arm angle in the body x–y plane, from +x_B towards +y_B [deg].
    pub angle_deg: f64,
    /// Spin direction: +1 gives reaction torque +κ f about z_B, −1 gives −κ f.
    pub spin: i32,
}

/// The train and test ranges of e.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangesConfig {
    /// Ranges of the training environment (Table I, train column).
    pub train: ParamRanges,
    /// Ranges of the test environment (Table I, test column).
    pub test: ParamRanges,
}

/// A vehicle file as written (`configs/vehicles/*.toml`), before checking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Short name, e.g. `hexacopter`.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// κ: yaw torque per newton of thrust [m]; AscTec Firefly 0.016.
    pub yaw_moment_coefficient_m: f64,
    /// Lowest rotor thrust [N]; typical 0.
    pub thrust_min_n: f64,
    /// Highest rotor thrust [N]; 8 for the default hexacopter.
    pub thrust_max_n: f64,
    /// The rotors, in the order of the thrust vector.
    pub rotors: Vec<RotorConfig>,
    /// The state constraint set X.
    pub state_bounds: StateBounds,
    /// Train and test ranges of e.
    pub params: RangesConfig,
}

/// A checked vehicle: only valid vehicles exist.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    config: VehicleConfig,
    /// Unit-arm allocation M₁, one column per rotor: (1, sin α, −cos α, s κ).
    columns: Vec<[f64; 4]>,
    /// Unit-arm pseudo-inverse M₁⁺, one row per rotor.
    pinv_rows: Vec<[f64; 4]>,
}

/// The built-in vehicles, by name.
pub const BUILTIN_VEHICLES: [(&str, &str); 2] = [
    (
        "hexacopter",
        include_str!("../../../configs/vehicles/hexacopter.toml"),
    ),
    (
        "quadrotor",
        include_str!("../../../configs/vehicles/quadrotor.toml"),
    ),
];

impl Vehicle {
    /// The default vehicle: `configs/vehicles/hexacopter.toml`.
    pub fn hexacopter() -> Self {
        Self::builtin("hexacopter").expect("the built-in hexacopter is valid")
    }

    /// A built-in vehicle by name (`hexacopter`, `quadrotor`).
    pub fn builtin(name: &str) -> Result<Self, ConfigError> {
        let (_, text) = BUILTIN_VEHICLES
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ConfigError::UnknownName {
                kind: "vehicle",
                name: name.to_string(),
                expected: BUILTIN_VEHICLES.map(|(n, _)| n).join(", "),
                extension: "toml",
            })?;
        Self::from_toml(text, &format!("<built-in {name}>"))
    }

    /// A built-in name, or else a path to a vehicle TOML file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ConfigError> {
        if Self::is_builtin(name_or_path) {
            return Self::builtin(name_or_path);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            return Self::from_file(path);
        }
        Self::builtin(name_or_path)
    }

    /// Whether `name` is a built-in vehicle, which [`Vehicle::resolve`] takes before any file.
    pub fn is_builtin(name: &str) -> bool {
        BUILTIN_VEHICLES.iter().any(|(n, _)| *n == name)
    }

    /// Loads and checks a vehicle file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and checks a vehicle from TOML text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let config: VehicleConfig = parse_toml(text, file)?;
        Self::new(config, file)
    }

    /// Checks a vehicle config and precomputes the allocation.
    pub fn new(config: VehicleConfig, file: &str) -> Result<Self, ConfigError> {
        check_name(file, &config.name)?;
        let kappa = config.yaw_moment_coefficient_m;
        if !(kappa > 0.0 && kappa.is_finite()) {
            return Err(ConfigError::invalid(
                file,
                "yaw_moment_coefficient_m",
                format!("must be > 0 and finite, got {}", num(kappa)),
            ));
        }
        check_finite(file, "thrust_min_n", config.thrust_min_n)?;
        check_finite(file, "thrust_max_n", config.thrust_max_n)?;
        if config.thrust_min_n < 0.0 {
            return Err(ConfigError::invalid(
                file,
                "thrust_min_n",
                format!("must be >= 0, got {}", num(config.thrust_min_n)),
            ));
        }
        if config.thrust_max_n <= config.thrust_min_n {
            return Err(ConfigError::invalid(
                file,
                "thrust_max_n",
                format!(
                    "must exceed thrust_min_n = {}, got {}",
                    num(config.thrust_min_n),
                    num(config.thrust_max_n)
                ),
            ));
        }
        let n = config.rotors.len();
        if !(4..=MAX_ROTORS).contains(&n) {
            return Err(ConfigError::invalid(
                file,
                "rotors",
                format!("needs 4 to {MAX_ROTORS} rotors, got {n}"),
            ));
        }
        for (i, r) in config.rotors.iter().enumerate() {
            if !(-360.0..=360.0).contains(&r.angle_deg) {
                return Err(ConfigError::invalid(
                    file,
                    format!("rotors[{i}].angle_deg"),
                    format!("must be in [-360, 360], got {}", num(r.angle_deg)),
                ));
            }
            if r.spin != 1 && r.spin != -1 {
                return Err(ConfigError::invalid(
                    file,
                    format!("rotors[{i}].spin"),
                    format!("must be +1 or -1, got {}", r.spin),
                ));
            }
        }
        config.state_bounds.validate(file)?;
        config.params.train.validate(file, "params.train.")?;
        config.params.test.validate(file, "params.test.")?;

        let columns: Vec<[f64; 4]> = config
            .rotors
            .iter()
            .map(|r| {
                let a = r.angle_deg.to_radians();
                [1.0, a.sin(), -a.cos(), f64::from(r.spin) * kappa]
            })
            .collect();
        let m1 = DMatrix::from_fn(4, n, |i, j| columns[j][i]);
        let mmt: Matrix4<f64> = Matrix4::from_fn(|i, j| (m1.row(i) * m1.row(j).transpose())[0]);
        let inv = mmt
            .try_inverse()
            .filter(|_| mmt.determinant().abs() > 1e-12)
            .ok_or_else(|| {
                ConfigError::invalid(
                    file,
                    "rotors",
                    "the allocation matrix must have rank 4 (thrust, roll, pitch and yaw \
                     torque independently reachable)",
                )
            })?;
        let pinv = m1.transpose() * DMatrix::from_fn(4, 4, |i, j| inv[(i, j)]);
        let pinv_rows = (0..n)
            .map(|i| [pinv[(i, 0)], pinv[(i, 1)], pinv[(i, 2)], pinv[(i, 3)]])
            .collect();
        let vehicle = Vehicle {
            config,
            columns,
            pinv_rows,
        };
        // the nominal vehicle (`nominal_params`: the train ranges' midpoint) must be able to
        // hover, by the rule `sama inspect --params` applies to any e
        let nominal = vehicle.nominal_params();
        if let Some(f) = vehicle.hover_outside_limits(&nominal) {
            let (lo, hi) = vehicle.thrust_limits();
            return Err(ConfigError::invalid(
                file,
                if f < lo {
                    "thrust_min_n"
                } else {
                    "thrust_max_n"
                },
                format!(
                    "the nominal vehicle ({} kg, the middle of params.train.mass) hovers with \
                     {f:.3} N on a rotor, outside the rotor limits [{lo}, {hi}] N",
                    nominal.mass
                ),
            ));
        }
        Ok(vehicle)
    }

    /// The configuration this vehicle was built from.
    pub fn config(&self) -> &VehicleConfig {
        &self.config
    }

    /// Short name.
    pub fn name(&self) -> &str {
        &self.config.name
    }

    /// Number of rotors n.
    pub fn rotor_count(&self) -> usize {
        self.columns.len()
    }

    /// Rotor thrust limits [f_min, f_max] [N].
    pub fn thrust_limits(&self) -> (f64, f64) {
        (self.config.thrust_min_n, self.config.thrust_max_n)
    }

    /// The state constraint set X.
    pub fn state_bounds(&self) -> &StateBounds {
        &self.config.state_bounds
    }

    /// Ranges of the training environment.
    pub fn train_ranges(&self) -> &ParamRanges {
        &self.config.params.train
    }

    /// Ranges of the test environment.
    pub fn test_ranges(&self) -> &ParamRanges {
        &self.config.params.test
    }

    /// The nominal e: midpoint of the train ranges (paper Table I caption).
    pub fn nominal_params(&self) -> EnvParams {
        self.config.params.train.midpoint()
    }

    /// Total thrust [N] and body torque τ_cmd [N m] of the rotor thrusts `f`: M(l, κ) f.
    #[inline]
    pub fn wrench(&self, f: &RotorThrusts, arm_m: f64) -> (f64, Vector3<f64>) {
        let mut w = [0.0; 4];
        for (c, fi) in self.columns.iter().zip(f.as_slice()) {
            for k in 0..4 {
                w[k] += c[k] * fi;
            }
        }
        (w[0], Vector3::new(arm_m * w[1], arm_m * w[2], w[3]))
    }

    /// Rotor thrusts M(l, κ)⁺ (f_cmd, τ) for a total thrust [N] and body torque [N m], not
    /// clipped.
    #[inline]
    pub fn mix(&self, thrust_n: f64, torque_body: &Vector3<f64>, arm_m: f64) -> RotorThrusts {
        let w = [
            thrust_n,
            torque_body.x / arm_m,
            torque_body.y / arm_m,
            torque_body.z,
        ];
        let mut f = RotorThrusts::zeros(self.rotor_count());
        for (fi, r) in f.as_mut_slice().iter_mut().zip(&self.pinv_rows) {
            *fi = r[0] * w[0] + r[1] * w[1] + r[2] * w[2] + r[3] * w[3];
        }
        f
    }

    /// Clips each thrust to [f_min, f_max] (NaN stays NaN, so the runner can see it).
    #[inline]
    pub fn clip(&self, mut f: RotorThrusts) -> RotorThrusts {
        let (lo, hi) = self.thrust_limits();
        for fi in f.as_mut_slice() {
            *fi = fi.clamp(lo, hi);
        }
        f
    }

    /// The thrusts that hold hover at rest for `e` without external disturbances: M⁺ (m g, 0).
    pub fn hover_thrusts(&self, e: &EnvParams) -> RotorThrusts {
        self.mix(e.mass * crate::GRAVITY, &Vector3::zeros(), e.arm)
    }

    /// The first of [`Self::hover_thrusts`] outside [f_min, f_max] [N], if any: `e` cannot
    /// hover (an RTMPC design for it has empty input bounds).
    pub fn hover_outside_limits(&self, e: &EnvParams) -> Option<f64> {
        let (lo, hi) = self.thrust_limits();
        self.hover_thrusts(e)
            .as_slice()
            .iter()
            .copied()
            .find(|f| !(lo..=hi).contains(f))
    }

    /// The allocation matrix M(l, κ) (4 × n).
    pub fn allocation_matrix(&self, arm_m: f64) -> DMatrix<f64> {
        let scale = [1.0, arm_m, arm_m, 1.0];
        DMatrix::from_fn(4, self.rotor_count(), |i, j| scale[i] * self.columns[j][i])
    }

    /// The pseudo-inverse M(l, κ)⁺ (n × 4).
    pub fn allocation_pinv(&self, arm_m: f64) -> DMatrix<f64> {
        let scale = [1.0, arm_m, arm_m, 1.0];
        DMatrix::from_fn(self.rotor_count(), 4, |i, j| {
            self.pinv_rows[i][j] / scale[j]
        })
    }
}

//! Scenarios as data (DESIGN.md §3): a base parameter process plus half-space regions that
//! override entries of e while the vehicle is inside them.
//!
//! ```toml
//! name = "wind"
//! [base]
//! ranges = "test"             # nominal | train | test (from the vehicle file)
//! switch_probability = 0.002  # per 2 ms step and entry
//! initial = "sample"          # sample | nominal
//! [[regions]]
//! normal = [1.0, 0.0, 0.0]    # region = { p : normal · p <= offset_m }
//! offset_m = 0.0
//! set = { fext_y = 6.0 }              # absolute values
//! scale_nominal = { mass = 2.0 }      # multiples of the nominal value
//! ```
//!
//! Inside a region, `scale_nominal` entries become factor × nominal and `set` entries take the
//! given value; later regions win over earlier ones.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_name, num, parse_toml, read_text, ConfigError};
use crate::params::{EnvParams, ParamRanges, PartialParams, N_PARAMS};
use crate::process::{InitialParams, ParamProcess};
use crate::vehicle::Vehicle;

/// Which ranges of the vehicle file the base process draws from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RangesChoice {
    /// e fixed at the nominal vector.
    Nominal,
    /// Paper Table I, train column.
    Train,
    /// Paper Table I, test column.
    Test,
}

/// How e is set at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialChoice {
    /// Drawn uniformly from the ranges.
    #[default]
    Sample,
    /// The nominal vector.
    Nominal,
}

/// The base process of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseProcess {
    /// Which ranges to draw from.
    pub ranges: RangesChoice,
    /// Probability that an entry re-draws at a 2 ms step (train 0.001, test 0.002).
    pub switch_probability: f64,
    /// How e is set at t = 0.
    #[serde(default)]
    pub initial: InitialChoice,
}

/// A half-space { p : n · p <= offset } in which some entries of e are overridden.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// Normal n of the half-space, world frame (need not be unit).
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub normal: [f64; 3],
    /// Offset [m]: the region holds the positions with n · p <= offset.
    pub offset_m: f64,
    /// Entries set to absolute values inside the region.
    #[serde(default)]
    pub set: PartialParams,
    /// Entries set to factor × nominal inside the region.
    #[serde(default)]
    pub scale_nominal: PartialParams,
}

impl Region {
    /// Whether a world position lies in the region.
    pub fn contains(&self, position_world: &Vector3<f64>) -> bool {
        Vector3::from(self.normal).dot(position_world) <= self.offset_m
    }

    fn apply(&self, e: &mut [f64; N_PARAMS], nominal: &[f64; N_PARAMS]) {
        for (i, f) in self.scale_nominal.as_array().into_iter().enumerate() {
            if let Some(f) = f {
                e[i] = f * nominal[i];
            }
        }
        for (i, v) in self.set.as_array().into_iter().enumerate() {
            if let Some(v) = v {
                e[i] = v;
            }
        }
    }
}

/// A scenario file as written (`configs/scenarios/*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, e.g. `wind`.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// The random process that regions override.
    pub base: BaseProcess,
    /// Regions, applied in order.
    #[serde(default)]
    pub regions: Vec<Region>,
}

/// The built-in scenarios, by name.
pub const BUILTIN_SCENARIOS: [(&str, &str); 5] = [
    (
        "nominal",
        include_str!("../../../configs/scenarios/nominal.toml"),
    ),
    (
        "train",
        include_str!("../../../configs/scenarios/train.toml"),
    ),
    ("test", include_str!("../../../configs/scenarios/test.toml")),
    ("wind", include_str!("../../../configs/scenarios/wind.toml")),
    (
        "model-error",
        include_str!("../../../configs/scenarios/model-error.toml"),
    ),
];

impl Scenario {
    /// A built-in scenario by name (`nominal`, `train`, `test`, `wind`, `model-error`).
    pub fn builtin(name: &str) -> Result<Self, ConfigError> {
        let (_, text) = BUILTIN_SCENARIOS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ConfigError::UnknownName {
                kind: "scenario",
                name: name.to_string(),
                expected: BUILTIN_SCENARIOS.map(|(n, _)| n).join(", "),
                extension: "toml",
            })?;
        Self::from_toml(text, &format!("<built-in scenario {name}>"))
    }

    /// A built-in name, or else a path to a scenario TOML file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ConfigError> {
        if Self::is_builtin(name_or_path) {
            return Self::builtin(name_or_path);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            let text = read_text(path)?;
            return Self::from_toml(&text, &path.display().to_string());
        }
        Self::builtin(name_or_path)
    }

    /// Whether `name` is a built-in scenario, which [`Scenario::resolve`] takes before any file.
    pub fn is_builtin(name: &str) -> bool {
        BUILTIN_SCENARIOS.iter().any(|(n, _)| *n == name)
    }

    /// [`Scenario::resolve`], then [`Scenario::check_for`] the vehicle it is flown with.
    pub fn resolve_for(name_or_path: &str, vehicle: &Vehicle) -> Result<Self, ConfigError> {
        let s = Self::resolve(name_or_path)?;
        s.check_for(vehicle, name_or_path)?;
        Ok(s)
    }

    /// Parses and checks a scenario; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let s: Scenario = parse_toml(text, file)?;
        s.validate(file)?;
        Ok(s)
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        check_name(file, &self.name)?;
        let p = self.base.switch_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(ConfigError::invalid(
                file,
                "base.switch_probability",
                format!("must be in [0, 1], got {}", num(p)),
            ));
        }
        for (k, r) in self.regions.iter().enumerate() {
            let field = |f: &str| format!("regions[{k}].{f}");
            for v in r.normal {
                check_finite(file, &field("normal"), v)?;
            }
            if r.normal.iter().all(|v| *v == 0.0) {
                return Err(ConfigError::invalid(
                    file,
                    field("normal"),
                    "must not be zero",
                ));
            }
            check_finite(file, &field("offset_m"), r.offset_m)?;
            let acts = |t: &PartialParams| t.as_array().iter().any(Option::is_some);
            if !acts(&r.set) && !acts(&r.scale_nominal) {
                return Err(ConfigError::invalid(
                    file,
                    field("set"),
                    "the region sets and scales nothing: give it `set` or `scale_nominal` \
                     entries (or remove it)",
                ));
            }
            // The overridden entries must still form a physical e: apply each table to a
            // vector of ones (scales act on a positive nominal, so their sign is what matters);
            // the rules are per entry, so the tables can be checked one at a time.
            for (table, values) in [("set", &r.set), ("scale_nominal", &r.scale_nominal)] {
                let mut e = [1.0; N_PARAMS];
                for (x, v) in e.iter_mut().zip(values.as_array()) {
                    if let Some(v) = v {
                        *x = v;
                    }
                }
                let e = EnvParams::from_array(e);
                let prefix = format!("regions[{k}].{table}.");
                if table == "set" {
                    e.validate_magnitudes(file, &prefix)?;
                } else {
                    e.validate(file, &prefix)?;
                }
            }
        }
        Ok(())
    }

    /// Checks the regions against `vehicle`: a `scale_nominal` entry multiplies the vehicle's
    /// nominal value, so whether the result is a mass, inertia or arm a vehicle can have
    /// ([`EnvParams::validate_magnitudes`], the rule `set` entries meet on their own) is known
    /// only here. `file` names the scenario in errors.
    pub fn check_for(&self, vehicle: &Vehicle, file: &str) -> Result<(), ConfigError> {
        let builtin;
        let file = if Self::is_builtin(file) {
            builtin = format!("<built-in scenario {file}>");
            builtin.as_str()
        } else {
            file
        };
        let nominal = vehicle.nominal_params().to_array();
        for (k, r) in self.regions.iter().enumerate() {
            let mut e = nominal;
            r.apply(&mut e, &nominal);
            EnvParams::from_array(e)
                .validate_magnitudes(file, &format!("regions[{k}].scale_nominal."))
                .map_err(|err| match err {
                    ConfigError::Invalid { file, field, rule } => ConfigError::Invalid {
                        file,
                        field,
                        rule: format!(
                            "factor × the nominal value of vehicle `{}`: {rule}",
                            vehicle.name()
                        ),
                    },
                    other => other,
                })?;
        }
        Ok(())
    }

    /// The ranges the base process draws from, for `vehicle`.
    pub fn base_ranges(&self, vehicle: &Vehicle) -> ParamRanges {
        match self.base.ranges {
            RangesChoice::Nominal => ParamRanges::point(&vehicle.nominal_params()),
            RangesChoice::Train => *vehicle.train_ranges(),
            RangesChoice::Test => *vehicle.test_ranges(),
        }
    }
}

/// One realization of a scenario: the seeded base process and the regions.
#[derive(Debug, Clone)]
pub struct Environment {
    regions: Vec<Region>,
    nominal: [f64; N_PARAMS],
    process: ParamProcess,
}

impl Environment {
    /// Realization number `seed` of `scenario` for `vehicle`.
    pub fn new(scenario: &Scenario, vehicle: &Vehicle, seed: u64) -> Self {
        let nominal = vehicle.nominal_params();
        let initial = match scenario.base.initial {
            InitialChoice::Sample => InitialParams::Sample,
            InitialChoice::Nominal => InitialParams::Nominal,
        };
        Environment {
            regions: scenario.regions.clone(),
            nominal: nominal.to_array(),
            process: ParamProcess::new(
                &scenario.base_ranges(vehicle),
                scenario.base.switch_probability,
                initial,
                &nominal,
                seed,
            ),
        }
    }

    /// The e that acts on a vehicle at `position_world` now: the base process with the
    /// overrides of every region that contains the position.
    pub fn params_at(&self, position_world: &Vector3<f64>) -> EnvParams {
        let base = self.process.current();
        if self.regions.is_empty() {
            return *base;
        }
        let mut e = base.to_array();
        for r in self.regions.iter().filter(|r| r.contains(position_world)) {
            r.apply(&mut e, &self.nominal);
        }
        EnvParams::from_array(e)
    }

    /// Advances the base process by one step.
    pub fn advance(&mut self) -> bool {
        self.process.advance()
    }
}

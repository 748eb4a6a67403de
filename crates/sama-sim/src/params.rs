//! The environment parameter vector e (paper Table I) and its train/test ranges.
//!
//! e has 13 entries in this fixed order (DESIGN.md §2, the CSV columns and [`EnvParams::NAMES`]):
//! mass, Jx, Jy, Jz, c_dv, c_dω, arm length l, f_ext (x, y, z in W), τ_ext (x, y, z in B).

use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, num, ConfigError};

/// Number of entries of e.
pub const N_PARAMS: usize = 13;

/// The environment parameter vector e: the ground truth that only the simulator, the expert and
/// the encoder mu may see (paper eq. `env_factor_encoder`, Table I).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvParams {
    /// Mass m [kg]; nominal 1.3.
    pub mass: f64,
    /// Inertia about x_B, J_x [kg m²]; nominal 8.2e-3.
    pub jx: f64,
    /// Inertia about y_B, J_y [kg m²]; nominal 8.2e-3.
    pub jy: f64,
    /// Inertia about z_B, J_z [kg m²]; nominal 1.25e-2.
    pub jz: f64,
    /// Translational drag coefficient c_dv [N s/m]: f_drag = −c_dv v; nominal 0.1.
    pub cdv: f64,
    /// Rotational drag coefficient c_dω [N m s/rad]: τ_drag = −c_dω ω; nominal 1e-4.
    pub cdw: f64,
    /// Arm length l, rotor distance from the centre of mass [m]; nominal 0.165.
    pub arm: f64,
    /// External force along x_W [N].
    pub fext_x: f64,
    /// External force along y_W [N].
    pub fext_y: f64,
    /// External force along z_W [N].
    pub fext_z: f64,
    /// External torque about x_B [N m].
    pub text_x: f64,
    /// External torque about y_B [N m].
    pub text_y: f64,
    /// External torque about z_B [N m].
    pub text_z: f64,
}

impl EnvParams {
    /// The entries' names in vector order; also the CSV column names and TOML keys.
    pub const NAMES: [&'static str; N_PARAMS] = [
        "mass", "jx", "jy", "jz", "cdv", "cdw", "arm", "fext_x", "fext_y", "fext_z", "text_x",
        "text_y", "text_z",
    ];

    /// e as a vector in [`EnvParams::NAMES`] order.
    pub fn to_vector(&self) -> SVector<f64, N_PARAMS> {
        SVector::from(self.to_array())
    }

    /// e as an array in [`EnvParams::NAMES`] order.
    pub fn to_array(&self) -> [f64; N_PARAMS] {
        [
            self.mass,
            self.jx,
            self.jy,
            self.jz,
            self.cdv,
            self.cdw,
            self.arm,
            self.fext_x,
            self.fext_y,
            self.fext_z,
            self.text_x,
            self.text_y,
            self.text_z,
        ]
    }

    /// Builds e from an array in [`EnvParams::NAMES`] order.
    pub fn from_array(a: [f64; N_PARAMS]) -> Self {
        EnvParams {
            mass: a[0],
            jx: a[1],
            jy: a[2],
            jz: a[3],
            cdv: a[4],
            cdw: a[5],
            arm: a[6],
            fext_x: a[7],
            fext_y: a[8],
            fext_z: a[9],
            text_x: a[10],
            text_y: a[11],
            text_z: a[12],
        }
    }

    /// Builds e from a vector in [`EnvParams::NAMES`] order.
    pub fn from_vector(v: &SVector<f64, N_PARAMS>) -> Self {
        Self::from_array(v.data.0[0])
    }

    /// Entry `i` in vector order.
    pub fn get(&self, i: usize) -> f64 {
        self.to_array()[i]
    }

    /// Sets entry `i` in vector order.
    pub fn set(&mut self, i: usize, value: f64) {
        let mut a = self.to_array();
        a[i] = value;
        *self = Self::from_array(a);
    }

    /// Diagonal of the inertia matrix J [kg m²].
    pub fn inertia(&self) -> Vector3<f64> {
        Vector3::new(self.jx, self.jy, self.jz)
    }

    /// External force f_ext in the world frame [N].
    pub fn force_ext_world(&self) -> Vector3<f64> {
        Vector3::new(self.fext_x, self.fext_y, self.fext_z)
    }

    /// External torque τ_ext in the body frame [N m].
    pub fn torque_ext_body(&self) -> Vector3<f64> {
        Vector3::new(self.text_x, self.text_y, self.text_z)
    }

    /// Checks the physical rules: positive mass, inertia and arm, non-negative drag, finite.
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), ConfigError> {
        for (name, v) in Self::NAMES.iter().zip(self.to_array()) {
            check_finite(file, &format!("{prefix}{name}"), v)?;
        }
        for (name, v) in [
            ("mass", self.mass),
            ("jx", self.jx),
            ("jy", self.jy),
            ("jz", self.jz),
            ("arm", self.arm),
        ] {
            if v <= 0.0 {
                return Err(ConfigError::invalid(
                    file,
                    format!("{prefix}{name}"),
                    format!("must be > 0, got {}", num(v)),
                ));
            }
        }
        for (name, v) in [("cdv", self.cdv), ("cdw", self.cdw)] {
            if v < 0.0 {
                return Err(ConfigError::invalid(
                    file,
                    format!("{prefix}{name}"),
                    format!("must be >= 0, got {}", num(v)),
                ));
            }
        }
        Ok(())
    }

    /// [`EnvParams::validate`] and magnitudes a vehicle can have (absolute values, not the
    /// scale factors of a region): mass in [1 g, 10 t], inertia in [1e-9, 1e4] kg m², arm in
    /// [1 mm, 100 m]. Outside them the hover model's design has no meaning (at a mass of
    /// 1e-300 kg the DARE did not converge).
    pub fn validate_magnitudes(&self, file: &str, prefix: &str) -> Result<(), ConfigError> {
        self.validate(file, prefix)?;
        for (name, v, lo, hi, unit) in [
            ("mass", self.mass, 1e-3, 1e4, "kg"),
            ("jx", self.jx, 1e-9, 1e4, "kg m^2"),
            ("jy", self.jy, 1e-9, 1e4, "kg m^2"),
            ("jz", self.jz, 1e-9, 1e4, "kg m^2"),
            ("arm", self.arm, 1e-3, 100.0, "m"),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(ConfigError::invalid(
                    file,
                    format!("{prefix}{name}"),
                    format!(
                        "must be in [{}, {}] {unit}, got {}",
                        num(lo),
                        num(hi),
                        num(v)
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Per-entry closed intervals [low, high] for e (one column of paper Table I).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamRanges {
    /// Mass [kg].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub mass: [f64; 2],
    /// J_x [kg m²].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub jx: [f64; 2],
    /// J_y [kg m²].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub jy: [f64; 2],
    /// J_z [kg m²].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub jz: [f64; 2],
    /// c_dv [N s/m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub cdv: [f64; 2],
    /// c_dω [N m s/rad].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub cdw: [f64; 2],
    /// Arm length [m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub arm: [f64; 2],
    /// f_ext x_W [N].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub fext_x: [f64; 2],
    /// f_ext y_W [N].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub fext_y: [f64; 2],
    /// f_ext z_W [N].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub fext_z: [f64; 2],
    /// τ_ext x_B [N m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub text_x: [f64; 2],
    /// τ_ext y_B [N m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub text_y: [f64; 2],
    /// τ_ext z_B [N m].
    #[serde(deserialize_with = "crate::error::exact_array")]
    pub text_z: [f64; 2],
}

impl ParamRanges {
    /// The lower bounds as e.
    pub fn low(&self) -> EnvParams {
        EnvParams::from_array(self.as_array().map(|r| r[0]))
    }

    /// The upper bounds as e.
    pub fn high(&self) -> EnvParams {
        EnvParams::from_array(self.as_array().map(|r| r[1]))
    }

    /// The midpoint of every range: the nominal e when these are the train ranges.
    pub fn midpoint(&self) -> EnvParams {
        EnvParams::from_array(self.as_array().map(|r| 0.5 * (r[0] + r[1])))
    }

    /// A degenerate range [v, v] for each entry of `e`.
    pub fn point(e: &EnvParams) -> Self {
        Self::from_array(e.to_array().map(|v| [v, v]))
    }

    /// The ranges in [`EnvParams::NAMES`] order.
    pub fn as_array(&self) -> [[f64; 2]; N_PARAMS] {
        [
            self.mass,
            self.jx,
            self.jy,
            self.jz,
            self.cdv,
            self.cdw,
            self.arm,
            self.fext_x,
            self.fext_y,
            self.fext_z,
            self.text_x,
            self.text_y,
            self.text_z,
        ]
    }

    fn from_array(a: [[f64; 2]; N_PARAMS]) -> Self {
        ParamRanges {
            mass: a[0],
            jx: a[1],
            jy: a[2],
            jz: a[3],
            cdv: a[4],
            cdw: a[5],
            arm: a[6],
            fext_x: a[7],
            fext_y: a[8],
            fext_z: a[9],
            text_x: a[10],
            text_y: a[11],
            text_z: a[12],
        }
    }

    /// Checks low <= high, finite values, and the rules of [`EnvParams::validate_magnitudes`]
    /// at both ends.
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), ConfigError> {
        for (name, [lo, hi]) in EnvParams::NAMES.iter().zip(self.as_array()) {
            let field = format!("{prefix}{name}");
            check_finite(file, &field, lo)?;
            check_finite(file, &field, hi)?;
            if lo > hi {
                return Err(ConfigError::invalid(
                    file,
                    field,
                    format!("low must be <= high, got [{lo}, {hi}]"),
                ));
            }
        }
        self.low().validate_magnitudes(file, prefix)?;
        self.high().validate_magnitudes(file, prefix)
    }

    /// Whether every entry of `e` lies in its range.
    pub fn contains(&self, e: &EnvParams) -> bool {
        self.as_array()
            .iter()
            .zip(e.to_array())
            .all(|([lo, hi], v)| *lo <= v && v <= *hi)
    }
}

/// A partial e: the entries a scenario region sets or scales (unknown names are rejected).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // the fields are those of EnvParams
pub struct PartialParams {
    pub mass: Option<f64>,
    pub jx: Option<f64>,
    pub jy: Option<f64>,
    pub jz: Option<f64>,
    pub cdv: Option<f64>,
    pub cdw: Option<f64>,
    pub arm: Option<f64>,
    pub fext_x: Option<f64>,
    pub fext_y: Option<f64>,
    pub fext_z: Option<f64>,
    pub text_x: Option<f64>,
    pub text_y: Option<f64>,
    pub text_z: Option<f64>,
}

impl PartialParams {
    /// The entries in [`EnvParams::NAMES`] order.
    pub fn as_array(&self) -> [Option<f64>; N_PARAMS] {
        [
            self.mass,
            self.jx,
            self.jy,
            self.jz,
            self.cdv,
            self.cdw,
            self.arm,
            self.fext_x,
            self.fext_y,
            self.fext_z,
            self.text_x,
            self.text_y,
            self.text_z,
        ]
    }
}

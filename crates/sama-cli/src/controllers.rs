//! Controller names of DESIGN.md §4 and how each is built.

use anyhow::{bail, Result};
use sama_control::{Lqr, LqrWeights};
use sama_sim::{Controller, Vehicle, DT_S};

/// The controllers this build can fly.
pub const CONTROLLER_NAMES: [&str; 1] = ["lqr"];

/// Builds the controller called `name` for `vehicle`.
pub fn build(name: &str, vehicle: &Vehicle) -> Result<Box<dyn Controller>> {
    match name {
        "lqr" => Ok(Box::new(Lqr::new(vehicle, &LqrWeights::default(), DT_S)?)),
        other => bail!(
            "unknown controller `{other}` (--controller): expected one of {}",
            CONTROLLER_NAMES.join(", ")
        ),
    }
}

//! Controller names of DESIGN.md §4 and how each is built.

use anyhow::{bail, Result};
use sama_control::{Expert, Lqr, LqrWeights, RtmpcConfig, RtmpcDo, UkfNoise};
use sama_sim::{Controller, Vehicle, DT_S};

/// The controllers this build can fly.
pub const CONTROLLER_NAMES: [&str; 3] = ["lqr", "expert", "rtmpc-do"];

/// Builds the controller called `name` for `vehicle`; the RTMPC controllers use `expert`.
pub fn build(name: &str, vehicle: &Vehicle, expert: &RtmpcConfig) -> Result<Box<dyn Controller>> {
    match name {
        "lqr" => Ok(Box::new(Lqr::new(vehicle, &LqrWeights::default(), DT_S)?)),
        "expert" => Ok(Box::new(Expert::new(vehicle, expert))),
        "rtmpc-do" => Ok(Box::new(RtmpcDo::new(vehicle, expert, UkfNoise::default()))),
        other => bail!(
            "unknown controller `{other}` (--controller): expected one of {}",
            CONTROLLER_NAMES.join(", ")
        ),
    }
}

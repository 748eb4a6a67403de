//! Controller names of DESIGN.md §4 and how each is built.

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Result};
use sama_control::{Expert, Lqr, LqrWeights, RtmpcConfig, RtmpcDo, UkfNoise};
use sama_learn::{PolicyController, RunDir};
use sama_sim::{Controller, Vehicle, DT_S};

/// The controllers this build can fly.
pub const CONTROLLER_NAMES: [&str; 5] = ["lqr", "expert", "rtmpc-do", "sama-true-z", "sa"];

/// Builds the controller called `name` for `vehicle`; the RTMPC controllers use `expert`, the
/// learned ones read the policy of the run directory `run`.
pub fn build(
    name: &str,
    vehicle: &Vehicle,
    expert: &RtmpcConfig,
    run: Option<&Path>,
) -> Result<Box<dyn Controller>> {
    match name {
        "lqr" => Ok(Box::new(Lqr::new(vehicle, &LqrWeights::default(), DT_S)?)),
        "expert" => Ok(Box::new(Expert::new(vehicle, expert))),
        "rtmpc-do" => Ok(Box::new(RtmpcDo::new(vehicle, expert, UkfNoise::default()))),
        "sama-true-z" | "sa" => {
            let Some(dir) = run else {
                bail!("controller `{name}` flies a trained policy: give its run directory with --run DIR");
            };
            let (run, _) = RunDir::open(dir)?;
            let bytes: Arc<[u8]> = run.read_weights_bytes()?.into();
            let file = run.weights_path().display().to_string();
            // the errors of PolicyController name the file already
            let c = if name == "sa" {
                PolicyController::sa(bytes, &file)?
            } else {
                PolicyController::true_z(bytes, &file)?
            };
            if c.n_act() != vehicle.rotor_count() {
                bail!(
                    "{file}: the policy gives {} rotor thrusts, the vehicle `{}` has {} rotors (--vehicle)",
                    c.n_act(),
                    vehicle.name(),
                    vehicle.rotor_count()
                );
            }
            Ok(Box::new(c))
        }
        other => bail!(
            "unknown controller `{other}` (--controller): expected one of {}",
            CONTROLLER_NAMES.join(", ")
        ),
    }
}

//! Controller names of DESIGN.md §4 and how each is built.

use std::path::Path;
use std::sync::Arc;

use sama_control::{Expert, Lqr, LqrWeights, RtmpcConfig, RtmpcDo, UkfNoise};
use sama_learn::{LearnError, PolicyController, PolicyWeights, RunDir, SamaController};
use sama_sim::{Controller, Vehicle, DT_S};

use crate::EvalError;

/// The controllers this build can fly.
pub const CONTROLLER_NAMES: [&str; 6] = ["lqr", "expert", "rtmpc-do", "sama", "sama-true-z", "sa"];

/// A controller that can be made once per episode, also on several threads: the learned ones
/// read their file once and are cloned; the model-based ones are designed afresh (their plan
/// caches are per thread).
#[derive(Debug, Clone)]
pub enum Prototype {
    /// `lqr`, `expert` or `rtmpc-do` for this vehicle and expert config.
    Model {
        /// The controller's name.
        name: &'static str,
        /// The vehicle.
        vehicle: Box<Vehicle>,
        /// The RTMPC settings.
        expert: Box<RtmpcConfig>,
    },
    /// `sama`.
    Sama(SamaController),
    /// `sama-true-z`, `sa`.
    Policy(PolicyController),
}

impl Prototype {
    /// The [`Prototype`] of the controller called `name` for `vehicle`; the RTMPC controllers
    /// use `expert`, the learned ones read the policy of the run directory `run`.
    pub fn new(
        name: &str,
        vehicle: &Vehicle,
        expert: &RtmpcConfig,
        run: Option<&Path>,
    ) -> Result<Prototype, EvalError> {
        match name {
            "lqr" | "expert" | "rtmpc-do" => {
                if name == "lqr" {
                    Lqr::new(vehicle, &LqrWeights::default(), DT_S).map_err(|error| {
                        EvalError::Design {
                            vehicle: vehicle.name().to_string(),
                            error,
                        }
                    })?;
                }
                let name = CONTROLLER_NAMES
                    .iter()
                    .find(|n| **n == name)
                    .expect("a listed name");
                Ok(Prototype::Model {
                    name,
                    vehicle: Box::new(vehicle.clone()),
                    expert: Box::new(expert.clone()),
                })
            }
            "sama" => {
                let (bytes, file) = policy_bytes(name, run)?;
                let c =
                    SamaController::new(bytes, &file)?.with_thrust_limits(vehicle.thrust_limits());
                check_rotors(c.n_act(), vehicle, &file)?;
                Ok(Prototype::Sama(c))
            }
            "sama-true-z" | "sa" => {
                let (bytes, file) = policy_bytes(name, run)?;
                // the errors of PolicyController name the file already
                let c = if name == "sa" {
                    PolicyController::sa(bytes, &file)?
                } else {
                    PolicyController::true_z(bytes, &file)?
                };
                check_rotors(c.n_act(), vehicle, &file)?;
                Ok(Prototype::Policy(c))
            }
            other => Err(EvalError::UnknownController {
                name: other.to_string(),
                expected: CONTROLLER_NAMES.join(", "),
            }),
        }
    }

    /// A fresh controller.
    pub fn make(&self) -> Box<dyn Controller> {
        match self {
            Prototype::Model {
                name,
                vehicle,
                expert,
            } => match *name {
                "lqr" => Box::new(
                    // the same design succeeded in `new`
                    Lqr::new(vehicle, &LqrWeights::default(), DT_S)
                        .expect("designed once in Prototype::new"),
                ),
                "expert" => Box::new(Expert::new(vehicle, expert)),
                _ => Box::new(RtmpcDo::new(vehicle, expert, UkfNoise::default())),
            },
            Prototype::Sama(c) => Box::new(c.clone()),
            Prototype::Policy(c) => Box::new(c.clone()),
        }
    }
}

/// The bytes and path of the weights of run directory `run`, for the learned controller `name`.
/// The learned controller that a run's weights fly: `sama` when they hold phi, `sama-true-z`
/// with an encoder mu alone (a Phase-1 run), `sa` without a latent (an SA run).
pub fn learned_controller(run: &Path) -> Result<&'static str, EvalError> {
    let (bytes, file) = policy_bytes("a learned controller", Some(run))?;
    let w = PolicyWeights::from_safetensors(&bytes, &file, None).map_err(LearnError::from)?;
    Ok(match (w.phi.is_some(), w.n_latent() > 0) {
        (true, _) => "sama",
        (false, true) => "sama-true-z",
        (false, false) => "sa",
    })
}

fn policy_bytes(name: &str, run: Option<&Path>) -> Result<(Arc<[u8]>, String), EvalError> {
    let Some(dir) = run else {
        return Err(EvalError::Usage(format!(
            "controller `{name}` flies a trained policy: give its run directory with --run DIR"
        )));
    };
    let (run, config) = RunDir::open(dir)?;
    let bytes: Arc<[u8]> = run.read_weights_bytes()?.into();
    let file = run.weights_path().display().to_string();
    // the weights must be the networks that the run's config.toml describes (a file copied in
    // from another run would fly, but its config would misreport it); a file that does not
    // parse is left to the controller, whose error names the tensor
    if let Ok(w) = PolicyWeights::from_safetensors(&bytes, &file, None) {
        let got = w.architecture();
        let want = config.phase1.architecture(got.n_act);
        if got != want {
            return Err(EvalError::file(
                &run.config_path(),
                format!(
                    "phase1.method, pi_hidden and mu_hidden describe {want}, but {file} holds \
                     {got}"
                ),
            ));
        }
        // and read the inputs it names (phi's only where phi flies): the weights fly as their
        // own metadata says, so a config that names others would misreport them
        let p2 = &config.phase2;
        let mismatch = if w.ref_frame != config.phase1.ref_frame {
            Some(format!(
                "phase1.ref_frame is `{}`, but {file} was trained with `{}`",
                config.phase1.ref_frame.as_str(),
                w.ref_frame.as_str()
            ))
        } else if w.latent != config.phase1.latent() {
            Some(format!(
                "phase1.latent is `{}`, but {file} was trained with `{}`",
                config.phase1.latent().as_str(),
                w.latent.as_str()
            ))
        } else {
            w.phi.as_ref().filter(|_| name == "sama").and_then(|phi| {
                let (input, skip) = (w.phi_input, phi.skip.is_some());
                (input != p2.phi_input || skip != p2.phi_skip).then(|| {
                    format!(
                        "phase2.phi_input `{}` and phi_skip = {}, but {file}'s phi reads `{}` \
                         with phi_skip = {skip}",
                        p2.phi_input.as_str(),
                        p2.phi_skip,
                        input.as_str()
                    )
                })
            })
        };
        if let Some(rule) = mismatch {
            return Err(EvalError::file(&run.config_path(), rule));
        }
    }
    Ok((bytes, file))
}

fn check_rotors(n_act: usize, vehicle: &Vehicle, file: &str) -> Result<(), EvalError> {
    if n_act != vehicle.rotor_count() {
        return Err(EvalError::Usage(format!(
            "{file}: the policy gives {n_act} rotor thrusts, the vehicle `{}` has {} rotors (--vehicle)",
            vehicle.name(),
            vehicle.rotor_count()
        )));
    }
    Ok(())
}

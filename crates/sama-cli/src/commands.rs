//! The subcommands.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use serde::Serialize;
use serde_json::json;

use sama_control::{LqrDesign, LqrWeights};
use sama_sim::error::{parse_toml, read_text};
use sama_sim::{
    run_episode, write_csv, EnvParams, Environment, EpisodeConfig, EpisodeEnd, Scenario,
    Trajectory, Vehicle, DT_S, WINDOW_DT,
};

use crate::controllers;
use crate::output::{atomic_write, rows, rows_dyn};

/// Arguments of `sama simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Controller: lqr.
    #[arg(long, default_value = "lqr")]
    controller: String,
    /// Trajectory: heart, eight, or a CSV file t,px,py,pz[,vx,vy,vz].
    #[arg(long, default_value = "heart")]
    trajectory: String,
    /// Scenario: nominal, train, test, wind, model-error, or a TOML file.
    #[arg(long, default_value = "nominal")]
    scenario: String,
    /// Vehicle: hexacopter, quadrotor, or a TOML file.
    #[arg(long, default_value = "hexacopter")]
    vehicle: String,
    /// Run directory of a trained policy (learned controllers).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Seed of the environment realization.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the per-step log here as CSV.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct SimulateSummary {
    controller: String,
    trajectory: String,
    scenario: String,
    vehicle: String,
    seed: u64,
    status: String,
    ape_m: f64,
    max_error_m: f64,
    violations: usize,
    solver_failures: usize,
    steps: usize,
    wall_s: f64,
    csv: Option<String>,
}

/// `sama simulate`: one episode.
pub fn simulate(args: &SimulateArgs) -> Result<()> {
    let vehicle = Vehicle::resolve(&args.vehicle)?;
    let scenario = Scenario::resolve(&args.scenario)?;
    let trajectory = Trajectory::resolve(&args.trajectory)?;
    let mut controller = controllers::build(&args.controller, &vehicle)?;
    let _ = &args.run; // read by learned controllers

    let config = EpisodeConfig {
        record: args.out.is_some(),
        ..EpisodeConfig::default()
    };
    let mut env = Environment::new(&scenario, &vehicle, args.seed);
    let start = Instant::now();
    let episode = run_episode(
        &vehicle,
        &mut env,
        &trajectory,
        controller.as_mut(),
        &config,
    );
    let wall_s = start.elapsed().as_secs_f64();

    if let Some(path) = &args.out {
        atomic_write(path, |w| write_csv(&episode.log, vehicle.rotor_count(), w))?;
    }
    let s = &episode.summary;
    let summary = SimulateSummary {
        controller: controller.name().to_string(),
        trajectory: trajectory.name(),
        scenario: scenario.name.clone(),
        vehicle: vehicle.name().to_string(),
        seed: args.seed,
        status: match s.end {
            EpisodeEnd::Completed => "completed".into(),
            EpisodeEnd::Diverged { reason, .. } => format!("diverged:{}", reason.as_str()),
        },
        ape_m: s.ape_m,
        max_error_m: s.max_error_m,
        violations: s.violations,
        solver_failures: s.solver_failures,
        steps: s.steps,
        wall_s,
        csv: args.out.as_ref().map(|p| p.display().to_string()),
    };
    eprintln!(
        "{} on {} / {} (seed {}): {}, APE {:.4} m, max error {:.4} m, {} violations, {} solver failures, {} steps in {:.3} s",
        summary.controller,
        summary.trajectory,
        summary.scenario,
        summary.seed,
        s.end.describe(),
        s.ape_m,
        s.max_error_m,
        s.violations,
        s.solver_failures,
        s.steps,
        wall_s
    );
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    }
    Ok(())
}

/// Arguments of `sama inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Parameter vector: `nominal` or a TOML file with the 13 entries of e.
    #[arg(long, default_value = "nominal")]
    params: String,
    /// Vehicle: hexacopter, quadrotor, or a TOML file.
    #[arg(long, default_value = "hexacopter")]
    vehicle: String,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// `sama inspect`: the hover model and LQR design at the planning step, and the allocation.
pub fn inspect(args: &InspectArgs) -> Result<()> {
    let vehicle = Vehicle::resolve(&args.vehicle)?;
    let e = if args.params == "nominal" {
        vehicle.nominal_params()
    } else {
        let path = PathBuf::from(&args.params);
        let file = path.display().to_string();
        let e: EnvParams = parse_toml(&read_text(&path)?, &file)?;
        e.validate(&file, "")?;
        e
    };
    let weights = LqrWeights::default();
    let plan = LqrDesign::hover(&e, &weights, WINDOW_DT)?;
    let control = LqrDesign::hover(&e, &weights, DT_S)?;
    let doc = json!({
        "vehicle": vehicle.name(),
        "params": e,
        "dt_plan": WINDOW_DT,
        "dt_control": DT_S,
        "A": rows(&plan.model.A),
        "B": rows(&plan.model.B),
        "Q": rows(&plan.Q),
        "R": rows(&plan.R),
        "K": rows(&plan.K),
        "P": rows(&plan.P),
        "K_control": rows(&control.K),
        "allocation": rows_dyn(&vehicle.allocation_matrix(e.arm)),
        "allocation_pinv": rows_dyn(&vehicle.allocation_pinv(e.arm)),
        "hover_thrusts_n": vehicle.hover_thrusts(&e).as_slice(),
        "thrust_limits_n": [vehicle.thrust_limits().0, vehicle.thrust_limits().1],
        "state_bounds": vehicle.state_bounds(),
    });
    if args.json {
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        eprintln!(
            "{}: {} rotors, hover thrust {:.3} N each (limits {:?} N)",
            vehicle.name(),
            vehicle.rotor_count(),
            vehicle.hover_thrusts(&e).as_slice()[0],
            vehicle.thrust_limits()
        );
        eprintln!(
            "LQR gain K at dt_plan = {WINDOW_DT} s (u = K x):\n{:.4}",
            plan.K
        );
        eprintln!("use --json for every matrix");
    }
    Ok(())
}

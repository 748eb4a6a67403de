//! The subcommands.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use serde::Serialize;
use serde_json::json;

use sama_control::{InputBox, LqrDesign, LqrWeights, RtmpcConfig, RtmpcDesign};
use sama_eval::controllers::learned_controller;
use sama_eval::{EvalError, Prototype};
use sama_learn::policy::latent_r2;
use sama_learn::RunDir;
use sama_sim::error::{parse_toml, read_text};
use sama_sim::{
    run_episode, write_csv, ConfigError, EnvParams, Environment, EpisodeConfig, EpisodeEnd,
    EpisodeSummary, Scenario, Trajectory, Vehicle, DT_S, N_LATENT,
};

use crate::output::{atomic_write, count, rows, rows_dyn};

/// Arguments of `sama simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Controller: lqr, expert, rtmpc-do, sama-true-z, sa, sama (the last three with --run).
    #[arg(long, default_value = "lqr")]
    controller: String,
    #[command(flatten)]
    flown: FlownArgs,
    /// Scenario: nominal, train, test, wind, model-error, or a TOML file.
    #[arg(long, default_value = "nominal")]
    scenario: String,
    /// Run directory of a trained policy (learned controllers).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Seed of the environment realization.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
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
    /// `sama`: pooled R² of ẑ against z = mu(e) over the episode (`null` where z does not
    /// vary, as in `sama eval`).
    #[serde(skip_serializing_if = "Option::is_none")]
    latent_r2: Option<f64>,
    /// `sama`: mean over the latent dimensions of their R² (`null` likewise).
    #[serde(skip_serializing_if = "Option::is_none")]
    latent_r2_per_dim: Option<f64>,
}

/// `sama simulate`: one episode.
pub fn simulate(args: &SimulateArgs) -> Result<()> {
    let (vehicle, trajectory, expert, notes) = args.flown.resolve(args.run.as_deref())?;
    let scenario = Scenario::resolve_for(&args.scenario, &vehicle)?;
    let proto = Prototype::new(&args.controller, &vehicle, &expert, args.run.as_deref())
        .map_err(name_flag("--controller"))?;
    notes.iter().for_each(|n| say!("{n}"));
    if let Some(path) = &args.out {
        sama_sim::io::check_target(path).map_err(anyhow::Error::msg)?;
        let mut inputs: Vec<(&str, PathBuf)> = [
            ("--trajectory", args.flown.trajectory.as_deref()),
            ("--vehicle", args.flown.vehicle.as_deref()),
            ("--scenario", Some(args.scenario.as_str())),
        ]
        .into_iter()
        .filter_map(|(flag, p)| Some((flag, PathBuf::from(p?))))
        .chain(
            args.flown
                .expert_config
                .clone()
                .map(|p| ("--expert-config", p)),
        )
        .collect();
        if let Some(dir) = args.run.as_deref() {
            let config = RunDir::open(dir)?.1;
            inputs.push(("the run's trajectory", config.trajectory.into()));
            inputs.push(("the run's vehicle", config.vehicle.into()));
            for f in [
                "config.toml",
                "weights.safetensors",
                "metrics.jsonl",
                "summary.json",
            ] {
                inputs.push(("--run", dir.join(f)));
            }
        }
        if let Some((what, _)) = inputs.iter().find(|(_, p)| same_file(p, path)) {
            anyhow::bail!(
                "--out: {} is a file this command reads ({what}); write the log to another path",
                path.display()
            );
        }
    }
    let mut controller = proto.make();
    // `sama` never sees e: z = mu(e) is filled into its log afterwards, for the CSV and R²
    let probe = match &proto {
        Prototype::Sama(c) => Some(c),
        _ => None,
    };
    let config = EpisodeConfig {
        record: args.out.is_some() || probe.is_some(),
        ..EpisodeConfig::default()
    };
    let mut env = Environment::new(&scenario, &vehicle, args.seed);
    let start = Instant::now();
    let mut episode = run_episode(
        &vehicle,
        &mut env,
        &trajectory,
        controller.as_mut(),
        &config,
    );
    let wall_s = start.elapsed().as_secs_f64();
    let mut r2 = None;
    if let Some(p) = &probe {
        p.log_true_latent(&mut episode.log);
        let (mut z, mut z_hat) = (Vec::new(), Vec::new());
        for l in episode.log.iter().filter_map(|r| r.latent) {
            z.extend(l.z.iter().map(|v| *v as f32));
            z_hat.extend(l.z_hat.iter().map(|v| *v as f32));
        }
        r2 = latent_r2(&z, &z_hat, N_LATENT);
    }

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
        status: status(&s.end),
        ape_m: s.ape_m,
        max_error_m: s.max_error_m,
        violations: s.violations,
        solver_failures: s.solver_failures,
        steps: s.steps,
        wall_s,
        csv: args.out.as_ref().map(|p| p.display().to_string()),
        // NaN is written as `null`
        latent_r2: probe.map(|_| r2.map_or(f64::NAN, |r| r.0)),
        latent_r2_per_dim: probe.map(|_| r2.map_or(f64::NAN, |r| r.1)),
    };
    say!(
        "{} on {} / {} (seed {}): {}, APE {:.4} m, max error {:.4} m, {}, {}, {} in {:.3} s",
        summary.controller,
        summary.trajectory,
        summary.scenario,
        summary.seed,
        s.end.describe(),
        s.ape_m,
        s.max_error_m,
        count(s.violations, "violation"),
        count(s.solver_failures, "solver failure"),
        count(s.steps, "step"),
        wall_s
    );
    match r2 {
        Some((pooled, per_dim)) => {
            say!("ẑ against z = mu(e): R² {pooled:.3} (mean over dimensions {per_dim:.3})")
        }
        None if probe.is_some() => {
            say!("ẑ against z = mu(e): no R², z does not vary in this episode")
        }
        None => {}
    }
    if args.json {
        crate::output::print_json(&summary)?;
    }
    Ok(())
}

/// The expert settings from `path`, or the defaults.
pub fn load_expert_config(path: Option<&Path>) -> Result<RtmpcConfig> {
    Ok(match path {
        None => RtmpcConfig::default(),
        Some(p) => RtmpcConfig::from_toml(&read_text(p)?, &p.display().to_string())?,
    })
}

/// A wrong controller name reported with the flag that gave it; other errors as they are.
fn name_flag(flag: &'static str) -> impl Fn(EvalError) -> anyhow::Error {
    move |e| match e {
        e @ EvalError::UnknownController { .. } => anyhow::anyhow!("{flag}: {e}"),
        e => e.into(),
    }
}

/// Whether `a` and `b` are the same existing file, however each is spelled.
fn same_file(a: &Path, b: &Path) -> bool {
    matches!(
        (std::fs::canonicalize(a), std::fs::canonicalize(b)),
        (Ok(a), Ok(b)) if a == b
    )
}

/// What a command flies: the vehicle, trajectory and expert settings named by flags, else by
/// the run's `config.toml` (what its policy was trained on), else the built-in defaults. A
/// flag that differs from the run's is flown, with a note on stderr.
#[derive(Args, Debug)]
pub struct FlownArgs {
    /// Trajectory: heart, eight, or a CSV file t,px,py,pz[,vx,vy,vz] [default: the run's with
    /// --run, else heart].
    #[arg(long)]
    trajectory: Option<String>,
    /// Vehicle: hexacopter, quadrotor, or a TOML file [default: the run's with --run, else
    /// hexacopter].
    #[arg(long)]
    vehicle: Option<String>,
    /// Expert (RTMPC) settings as TOML [default: the run's `[expert]` with --run, else the
    /// built-in ones, configs/expert.toml].
    #[arg(long)]
    expert_config: Option<PathBuf>,
}

impl FlownArgs {
    /// The vehicle, trajectory and expert settings, and the notes to print once the
    /// command's controllers are built.
    fn resolve(
        &self,
        run: Option<&Path>,
    ) -> Result<(Vehicle, Trajectory, RtmpcConfig, Vec<String>)> {
        let trained = match run {
            Some(dir) => Some(RunDir::open(dir)?.1),
            None => None,
        };
        let mut notes = Vec::new();
        // a new run names its files by their absolute paths, a flag as the user typed it
        let same = |a: &str, b: &str| a == b || same_file(Path::new(a), Path::new(b));
        let mut pick = |flag: Option<&str>, field: &str, of_run: Option<&str>, default: &str| {
            if let (Some(flag), Some(of_run), Some(dir)) = (flag, of_run, run) {
                if !same(flag, of_run) {
                    notes.push(format!(
                        "note: {} was trained with {field} `{of_run}`; flying `{flag}` (--{field})",
                        dir.display()
                    ));
                }
            }
            if let (None, Some(of_run), Some(dir)) = (flag, of_run, run) {
                let builtin = Vehicle::is_builtin(of_run) || Trajectory::is_builtin(of_run);
                if !builtin && Path::new(of_run).is_relative() {
                    notes.push(format!(
                        "note: {} names its {field} file `{of_run}` relative to where it was trained (a run made before sama named such files by absolute path); read from the current directory",
                        dir.join("config.toml").display()
                    ));
                }
            }
            flag.or(of_run).unwrap_or(default).to_string()
        };
        // a name read from the run's config.toml that does not resolve: say where it came from
        let from_run = |flag: Option<&String>, field: &'static str| {
            let file = match (flag, run) {
                (None, Some(dir)) => Some(dir.join("config.toml").display().to_string()),
                _ => None,
            };
            move |e: ConfigError| -> anyhow::Error {
                match file {
                    Some(file) => e.named_by(&file, field).into(),
                    None => e.into(),
                }
            }
        };
        let vehicle = pick(
            self.vehicle.as_deref(),
            "vehicle",
            trained.as_ref().map(|c| c.vehicle.as_str()),
            "hexacopter",
        );
        let trajectory = pick(
            self.trajectory.as_deref(),
            "trajectory",
            trained.as_ref().map(|c| c.trajectory.as_str()),
            "heart",
        );
        // the expert and the file it came from (none: the built-in defaults)
        let (expert, from) = match (self.expert_config.as_deref(), trained) {
            (None, Some(c)) => (c.expert, run.map(|dir| dir.join("config.toml"))),
            (path, _) => (load_expert_config(path)?, path.map(Path::to_path_buf)),
        };
        if let (false, Some(from)) = (expert.tilt_residual, from) {
            notes.push(format!(
                "note: the expert and rtmpc-do plan on the hover linearization alone, without the tilt residual (`tilt_residual = false` in {}; the paper's planner, docs/expert.md)",
                from.display()
            ));
        }
        let (vehicle, trajectory) = (
            Vehicle::resolve(&vehicle).map_err(from_run(self.vehicle.as_ref(), "vehicle"))?,
            Trajectory::resolve(&trajectory)
                .map_err(from_run(self.trajectory.as_ref(), "trajectory"))?,
        );
        notes.extend(outside_x_note(&trajectory, &vehicle));
        Ok((vehicle, trajectory, expert, notes))
    }
}

/// A note where the reference leaves the vehicle's state constraint set X.
pub fn outside_x_note(trajectory: &Trajectory, vehicle: &Vehicle) -> Option<String> {
    trajectory.leaves(vehicle.state_bounds()).map(|why| {
        format!(
            "note: the trajectory `{}` leaves the state bounds of the vehicle `{}` ({why}): \
             the expert's plans keep the state inside them",
            trajectory.name(),
            vehicle.name()
        )
    })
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
    /// Expert (RTMPC) settings as TOML.
    #[arg(long)]
    expert_config: Option<PathBuf>,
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
        e.validate_magnitudes(&file, "")?;
        // a design for a vehicle that cannot hover has no meaning (empty input bounds)
        if let Some(f) = vehicle.hover_outside_limits(&e) {
            let (lo, hi) = vehicle.thrust_limits();
            return Err(ConfigError::invalid(
                &file,
                "mass",
                format!(
                    "vehicle `{}` hovers with {} kg on a rotor thrust of {f:.3} N, outside its rotor limits [{lo}, {hi}] N",
                    vehicle.name(),
                    e.mass
                ),
            )
            .into());
        }
        e
    };
    let expert = load_expert_config(args.expert_config.as_deref())?;
    let design = RtmpcDesign::new(&vehicle, &e, &expert)?;
    let input = InputBox::new(&vehicle, &e, &design.kz, &expert);
    let weights = LqrWeights::default();
    // the hover model and LQR at the expert's planning step (the paper's 0.04 s by default)
    let dt_plan = expert.dt_plan_s;
    let plan = LqrDesign::hover(&e, &weights, dt_plan)?;
    let control = LqrDesign::hover(&e, &weights, DT_S)?;
    let doc = json!({
        "vehicle": vehicle.name(),
        "params": e,
        "dt_plan": dt_plan,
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
        "expert": {
            "Q": rows(&design.Q),
            "R": rows(&design.R),
            "P": rows(&design.P),
            "K_ancillary": rows(&design.K),
            "w_max": design.w_max.as_slice(),
        },
        "tube_half_widths": design.tube.as_slice(),
        "x_bounds_tightened": [design.x_lo.as_slice(), design.x_hi.as_slice()],
        "u_equilibrium": input.u_eq.as_slice(),
        "u_bounds": [input.lo.as_slice(), input.hi.as_slice()],
        "u_bounds_tightened": [input.lo_tight.as_slice(), input.hi_tight.as_slice()],
    });
    if args.json {
        crate::output::print_json(&doc)?;
    } else {
        let hover = vehicle.hover_thrusts(&e);
        let (lo, hi) = hover
            .as_slice()
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), f| {
                (a.min(*f), b.max(*f))
            });
        let each = if hi - lo <= 1e-9 * hi.abs() {
            format!("{lo:.3} N each")
        } else {
            format!("{lo:.3}–{hi:.3} N (rotor by rotor in --json)")
        };
        say!(
            "{}: {} rotors, hover thrust {each} (limits {:?} N)",
            vehicle.name(),
            vehicle.rotor_count(),
            vehicle.thrust_limits()
        );
        say!(
            "LQR gain K at dt_plan = {dt_plan} s (u = K x):\n{:.4}",
            plan.K
        );
        say!("use --json for every matrix");
    }
    Ok(())
}

/// The names in a comma-separated `--controllers` list (at least one).
fn controller_list(list: &str) -> Result<Vec<String>> {
    let names: Vec<String> = list
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    for (i, n) in names.iter().enumerate() {
        if let Some(j) = names[..i].iter().position(|m| m == n) {
            anyhow::bail!(
                "--controllers: names `{n}` twice (entries {} and {})",
                j + 1,
                i + 1
            );
        }
    }
    if names.is_empty() {
        anyhow::bail!(
            "--controllers: names no controller (a comma-separated list, e.g. expert,rtmpc-do)"
        );
    }
    Ok(names)
}

/// Most episodes one command flies: `--episodes` and `--final-eval` take 1 to this.
pub const MAX_EPISODES: u64 = 100_000;

/// Parser of an episode count: 1 to [`MAX_EPISODES`].
pub fn episodes_parser() -> impl clap::builder::TypedValueParser<Value = usize> {
    use clap::builder::TypedValueParser;
    clap::value_parser!(u64)
        .range(1..=MAX_EPISODES)
        .map(|n| n as usize)
}

/// Arguments of `sama bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Comma-separated controllers to time (default: lqr, expert, rtmpc-do, and with --run the
    /// run's learned controller: sama after Phase 2, sa, or else sama-true-z).
    #[arg(long)]
    controllers: Option<String>,
    #[command(flatten)]
    flown: FlownArgs,
    /// Scenario flown while timing (paper Table III: heart + wind).
    #[arg(long, default_value = "wind")]
    scenario: String,
    /// Run directory of a trained policy (learned controllers).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Seed of the environment realization.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    seed: u64,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// `sama bench`: time per action of each controller over one episode of the trajectory (10 s
/// for the heart and the eight) at 500 Hz, one thread (paper Table III).
pub fn bench(args: &BenchArgs) -> Result<()> {
    let (vehicle, trajectory, expert, notes) = args.flown.resolve(args.run.as_deref())?;
    let scenario = Scenario::resolve_for(&args.scenario, &vehicle)?;
    let setup = sama_learn::CollectSetup {
        vehicle: &vehicle,
        expert: &expert,
        scenario: &scenario,
        trajectory: &trajectory,
    };
    let names = match (&args.controllers, &args.run) {
        (Some(list), _) => controller_list(list)?,
        (None, run) => {
            let mut v: Vec<String> = ["lqr", "expert", "rtmpc-do"].map(String::from).into();
            if let Some(run) = run {
                v.push(learned_controller(run)?.to_string());
            }
            v
        }
    };
    // every controller is built (files read, names checked) before any is timed
    let protos = names
        .iter()
        .map(|name| {
            Prototype::new(name, &vehicle, &expert, args.run.as_deref())
                .map_err(name_flag("--controllers"))
        })
        .collect::<Result<Vec<_>>>()?;
    notes.iter().for_each(|n| say!("{n}"));
    let mut rows_out = Vec::new();
    for (name, proto) in names.iter().zip(&protos) {
        let t = sama_eval::time_actions(name, proto, &setup, args.seed);
        say!(
            "{name:>12}: median {:.4} ms, mean {:.4} ± {:.4} ms, min {:.4}, p99 {:.4}, max {:.4} ms over {} actions",
            t.median_ms, t.mean_ms, t.sd_ms, t.min_ms, t.p99_ms, t.max_ms, t.actions
        );
        rows_out.push(t);
    }
    if args.json {
        crate::output::print_json(&json!({
            "trajectory": trajectory.name(), "scenario": scenario.name,
            "vehicle": vehicle.name(), "controllers": rows_out,
        }))?;
    }
    Ok(())
}

/// An episode's end as the JSON of `simulate` and `eval` spell it: `completed` or
/// `diverged:<reason>`.
fn status(end: &EpisodeEnd) -> String {
    match end {
        EpisodeEnd::Completed => "completed".into(),
        EpisodeEnd::Diverged { reason, .. } => format!("diverged:{}", reason.as_str()),
    }
}

/// The median of `v` (the mean of the middle two for an even count; NaN for none).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The episodes of `seeds` that were not robust, as `eval` writes them: in JSON (seed, status,
/// APE, violation steps) and as one line for the table.
fn not_robust(seeds: &[u64], episodes: &[EpisodeSummary]) -> (Vec<serde_json::Value>, String) {
    let bad: Vec<(u64, &EpisodeSummary)> = seeds
        .iter()
        .copied()
        .zip(episodes)
        .filter(|(_, e)| !e.is_robust())
        .collect();
    let json = bad
        .iter()
        .map(|(seed, e)| {
            json!({"seed": seed, "status": status(&e.end), "ape_m": e.ape_m,
                   "violations": e.violations})
        })
        .collect();
    let line = bad
        .iter()
        .map(|(seed, e)| match e.end {
            EpisodeEnd::Completed => format!("{seed} ({} outside X)", count(e.violations, "step")),
            EpisodeEnd::Diverged { reason, .. } => format!(
                "{seed} (diverged at {:.2} s: {})",
                e.steps as f64 * DT_S,
                reason.as_str()
            ),
        })
        .collect::<Vec<_>>()
        .join(", ");
    (json, line)
}

/// Arguments of `sama eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Run directory of the trained policy (`sama`, `sama-true-z`).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Run directory of an SA policy (`sama train --method sa`), for controller `sa`.
    #[arg(long)]
    sa_run: Option<PathBuf>,
    #[command(flatten)]
    flown: FlownArgs,
    /// Scenario name or TOML file.
    #[arg(long, default_value = "wind")]
    scenario: String,
    /// Comma-separated controllers (default: the --run policy's (sama and sama-true-z after
    /// Phase 2, sa for an SA run, else sama-true-z), sa with --sa-run, expert, rtmpc-do).
    #[arg(long)]
    controllers: Option<String>,
    /// Episodes per controller: the realizations of seeds 0…N−1 (as `simulate --seed k`).
    #[arg(long, default_value_t = 30, value_parser = episodes_parser())]
    episodes: usize,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// `sama eval`: APE and robustness of each controller over the same seeded episodes (in
/// parallel), and for `sama` the R² of ẑ against z = mu(e).
pub fn eval(args: &EvalArgs) -> Result<()> {
    let (vehicle, trajectory, expert, notes) = args
        .flown
        .resolve(args.run.as_deref().or(args.sa_run.as_deref()))?;
    let scenario = Scenario::resolve_for(&args.scenario, &vehicle)?;
    let names: Vec<String> = match &args.controllers {
        Some(list) => controller_list(list)?,
        None => {
            let mut v: Vec<&str> = match &args.run {
                Some(run) => match learned_controller(run)? {
                    "sama" => vec!["sama", "sama-true-z"],
                    other => vec![other],
                },
                None => Vec::new(),
            };
            if args.sa_run.is_some() && !v.contains(&"sa") {
                v.push("sa");
            }
            v.extend(["expert", "rtmpc-do"]);
            v.into_iter().map(String::from).collect()
        }
    };
    let seeds: Vec<u64> = (0..args.episodes as u64).collect();
    // every controller is built (files read, names checked) before any flies
    let protos = names
        .iter()
        .map(|name| {
            let run = if name == "sa" {
                args.sa_run.as_deref().or(args.run.as_deref())
            } else {
                args.run.as_deref()
            };
            Prototype::new(name, &vehicle, &expert, run).map_err(|e| match e {
                // `sa` flies the SA run of --sa-run, which the generic message does not name
                EvalError::Usage(_) if name == "sa" && run.is_none() => anyhow::anyhow!(
                    "controller `sa` flies a trained SA policy: give its run directory with --sa-run DIR"
                ),
                e if name == "sa" && args.sa_run.is_some() => anyhow::anyhow!("--sa-run: {e}"),
                // `sa` fell back to --run, a sama policy
                e if name == "sa" => anyhow::anyhow!(
                    "--controllers: {e}; to fly an SA policy beside it, give the SA run with --sa-run DIR"
                ),
                e => name_flag("--controllers")(e),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    notes.iter().for_each(|n| say!("{n}"));
    let setup = sama_learn::CollectSetup {
        vehicle: &vehicle,
        expert: &expert,
        scenario: &scenario,
        trajectory: &trajectory,
    };
    let mut results: Vec<serde_json::Value> = Vec::new();
    for (name, proto) in names.iter().zip(&protos) {
        let start = Instant::now();
        let (row, episodes) = sama_eval::evaluate_episodes(name, proto, &setup, &seeds)?;
        let ape: Vec<f64> = episodes.iter().map(|e| e.ape_m).collect();
        let median = median(&ape);
        say!(
            "{name:>12}: APE {:.4} ± {:.4} m (median {median:.4}), robustness {:.0} %{}{} over {} ({:.1} s)",
            row.summary.ape_mean_m,
            row.summary.ape_std_m,
            100.0 * row.summary.robustness,
            row.latent_r2.map_or(String::new(), |r| if r.is_nan() {
                ", no R² of ẑ (z does not vary)".to_string()
            } else {
                format!(", R² of ẑ {r:.3}")
            }),
            row.summary.diverged_note(),
            count(args.episodes, "episode"),
            start.elapsed().as_secs_f64()
        );
        let (bad, line) = not_robust(&seeds, &episodes);
        if !bad.is_empty() {
            say!("{:>12}  not robust: seed {line}", "");
        }
        let mut value = serde_json::to_value(&row)?;
        value["not_robust"] = bad.into();
        // (serde_json writes a non-finite number as null)
        value["ape_median_m"] = median.into();
        value["episode_ape_m"] = ape.into();
        results.push(value);
    }
    if args.json {
        crate::output::print_json(&json!({
            "trajectory": trajectory.name(), "scenario": scenario.name,
            "vehicle": vehicle.name(), "episodes": args.episodes, "results": results,
        }))?;
    }
    Ok(())
}

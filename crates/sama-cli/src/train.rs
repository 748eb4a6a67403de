//! `sama train`: Phase 1 (DAgger + tube-guided augmentation from the RTMPC expert) and Phase 2
//! (the adaptation module) into a run directory, with a progress bar per stage, a checkpoint
//! per iteration and `--resume`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::output::count;
use sama_eval::train::TrainWorld;
use sama_learn::phase1::{evaluate_student, final_eval_seeds, IterationMetrics, Method, Progress};
use sama_learn::phase2::evaluate_sama;
use sama_learn::{RunDir, TrainConfig};
use sama_sim::error::read_text;

/// Arguments of `sama train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training config (TOML: seed, trajectory, scenario, vehicle, [expert], [phase1],
    /// [phase2]); flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Method: dagger, sama-25, sama-50, sama-100, sama-100-ft, sa.
    #[arg(long)]
    method: Option<String>,
    /// Trajectory to learn: heart, eight, or a CSV file.
    #[arg(long)]
    trajectory: Option<String>,
    /// Vehicle: hexacopter, quadrotor, or a TOML file (docs/vehicle.md).
    #[arg(long)]
    vehicle: Option<String>,
    /// Training environment: train (the paper's), another scenario name, or a TOML file.
    #[arg(long)]
    scenario: Option<String>,
    /// Seed of the run.
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// DAgger iterations after the first demonstration.
    #[arg(long)]
    iterations: Option<usize>,
    /// Demonstrations per DAgger iteration.
    #[arg(long)]
    demos: Option<usize>,
    /// Phase-2 iterations (rollouts and updates of phi; 0 stops after Phase 1, as --phase 1).
    #[arg(long)]
    phase2_iterations: Option<usize>,
    /// Run directory to create (default runs/<method>-<trajectory>-seed<N>, with the vehicle
    /// and the scenario before the seed where they are not the hexacopter and `train`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last finished iteration, as the killed
    /// command would have (its --phase and --final-eval); a finished `--phase 1` run goes on
    /// with Phase 2.
    #[arg(long, conflicts_with_all = ["config", "method", "trajectory", "vehicle", "scenario", "seed", "iterations", "demos", "phase2_iterations", "out"])]
    resume: Option<PathBuf>,
    /// Stop after this phase: 1 (pi and mu) or 2 (and the adaptation module phi) [default: 2;
    /// with --resume, what the killed command asked for].
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=2))]
    phase: Option<u8>,
    /// Realizations of the training environment for the final evaluation [default: 10; with
    /// --resume, what the killed command asked for].
    #[arg(long, value_parser = crate::commands::episodes_parser())]
    final_eval: Option<usize>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Progress bars on stderr, one per stage, and a line per iteration.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    /// No bar yet.
    pub fn new() -> Self {
        Bars {
            bar: Mutex::new(None),
        }
    }
}

impl Progress for Bars {
    fn stage(&self, name: &str, total: u64) {
        let bar = ProgressBar::new(total).with_style(
            ProgressStyle::with_template(
                "{msg:<32} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_message(name.to_string());
        *self.bar.lock().expect("progress lock") = Some(bar);
    }

    fn advance(&self, n: u64) {
        if let Some(b) = self.bar.lock().expect("progress lock").as_ref() {
            b.inc(n);
        }
    }

    fn finish(&self) {
        if let Some(b) = self.bar.lock().expect("progress lock").take() {
            b.finish_and_clear();
        }
    }

    fn iteration(&self, m: &IterationMetrics) {
        let (what, runs, rows) = match m.phase {
            2 => ("phase 2 iteration", "rollout", "window"),
            _ => ("iteration", "demo", "sample"),
        };
        let r2 = m
            .latent_r2
            .map_or(String::new(), |r| format!(", R² of ẑ {r:.3}"))
            + &m.action_loss
                .map_or(String::new(), |l| format!(", action loss {l:.5}"))
            + &m.pi_loss.map_or(String::new(), |l| {
                format!(", pi fine-tuned on ẑ: loss {l:.5}")
            });
        say!(
            "{what} {}: {}, {}, loss {:.5}, eval APE {:.4} m, robustness {:.0} %{r2}, {:.1} s so far",
            m.iteration,
            count(m.demos, runs),
            count(m.samples, rows),
            m.loss,
            m.eval_ape_m,
            100.0 * m.eval_robustness,
            m.wall_s
        );
    }
}

fn resolve_config(args: &TrainArgs) -> Result<TrainConfig> {
    let mut c = match &args.config {
        Some(p) => TrainConfig::from_user_toml(&read_text(p)?, &p.display().to_string())?,
        None => TrainConfig::defaults(),
    };
    if let Some(m) = &args.method {
        c.phase1.method = m
            .parse::<Method>()
            .map_err(|e| anyhow::anyhow!("--method: {e}"))?;
    }
    if let Some(t) = &args.trajectory {
        c.trajectory = t.clone();
    }
    if let Some(v) = &args.vehicle {
        c.vehicle = v.clone();
    }
    if let Some(s) = &args.scenario {
        c.scenario = s.clone();
    }
    if let Some(s) = args.seed {
        c.seed = s;
    }
    if let Some(n) = args.iterations {
        c.phase1.iterations = n;
    }
    if let Some(n) = args.demos {
        c.phase1.demos_per_iteration = n;
    }
    if let Some(n) = args.phase2_iterations {
        c.phase2.iterations = n;
    }
    let flags = args.method.is_some()
        || args.iterations.is_some()
        || args.demos.is_some()
        || args.phase2_iterations.is_some();
    let origin = match (&args.config, flags) {
        (Some(p), false) => p.display().to_string(),
        (Some(p), true) => format!("{} with the flags", p.display()),
        (None, _) => "the flags on the built-in defaults".to_string(),
    };
    c.validate(&origin)?;
    absolute_files(&mut c);
    Ok(c)
}

/// The vehicle, scenario and trajectory files a new run names, made absolute: the run's
/// `config.toml` is read again by `--run DIR` and `--resume DIR`, from whatever directory
/// those are called in. Built-in names stay names; a name that is no file stays as given (its
/// error comes when it is resolved), and so does a path that is not UTF-8. A symbolic link
/// stays the link (`std::path::absolute`, not `canonicalize`).
fn absolute_files(c: &mut TrainConfig) {
    use sama_sim::{Scenario, Trajectory, Vehicle};
    type IsBuiltin = fn(&str) -> bool;
    let fields: [(&mut String, IsBuiltin); 3] = [
        (&mut c.vehicle, Vehicle::is_builtin),
        (&mut c.scenario, Scenario::is_builtin),
        (&mut c.trajectory, Trajectory::is_builtin),
    ];
    for (name, is_builtin) in fields {
        if is_builtin(name) || !Path::new(name.as_str()).is_file() {
            continue;
        }
        if let Some(abs) = std::path::absolute(name.as_str())
            .ok()
            .and_then(|p| p.to_str().map(str::to_string))
        {
            *name = abs;
        }
    }
}

fn default_out(c: &TrainConfig) -> PathBuf {
    let stem = |name: &str, fallback: &str| {
        Path::new(name)
            .file_stem()
            .map_or(fallback.into(), |s| s.to_string_lossy().to_string())
    };
    let mut name = format!("{}-{}", c.phase1.method, stem(&c.trajectory, "trajectory"));
    // the defaults' names stay as they were; another vehicle or environment is named too
    for (value, default, fallback) in [
        (&c.vehicle, "hexacopter", "vehicle"),
        (&c.scenario, "train", "scenario"),
    ] {
        let s = stem(value, fallback);
        if s != default {
            name = format!("{name}-{s}");
        }
    }
    PathBuf::from("runs").join(format!("{name}-seed{}", c.seed))
}

/// The flags of the command that started, or last resumed, a run that change what it trains
/// or evaluates but not its config: kept in `checkpoint/train-flags.json`, so that `--resume`
/// of a killed run does what the killed command would have done.
#[derive(serde::Serialize, serde::Deserialize)]
struct StopFlags {
    /// `--phase`: the phase to stop after.
    phase: u8,
    /// `--final-eval`: realizations of the final evaluation.
    final_eval: usize,
}

impl StopFlags {
    const DEFAULT: StopFlags = StopFlags {
        phase: 2,
        final_eval: 10,
    };

    fn path(run: &RunDir) -> PathBuf {
        run.root().join("checkpoint").join("train-flags.json")
    }

    /// This command's flags; with `--resume`, those not given are the run's recorded ones. A
    /// run whose Phase-1-only command finished (`summary.json`) goes on into Phase 2, as the
    /// README says.
    fn resolve(args: &TrainArgs, run: Option<&RunDir>) -> Result<Self> {
        let mut base = Self::DEFAULT;
        if let Some(run) = run {
            let path = Self::path(run);
            if path.exists() {
                let text = read_text(&path)?;
                base = serde_json::from_str(&text).map_err(|e| {
                    anyhow::anyhow!(
                        "{}: not the flags of a training command: {e}",
                        path.display()
                    )
                })?;
                if base.phase == 1 && run.summary_path().exists() {
                    base.phase = 2;
                }
            }
        }
        Ok(StopFlags {
            phase: args.phase.unwrap_or(base.phase),
            final_eval: args.final_eval.unwrap_or(base.final_eval),
        })
    }

    fn write(&self, run: &RunDir) -> Result<()> {
        let text = serde_json::to_string(self)?;
        crate::output::atomic_write(&Self::path(run), |w| writeln!(w, "{text}"))
    }
}

/// `sama train`.
pub fn train(args: &TrainArgs) -> Result<()> {
    let (mut run, config, world) = match &args.resume {
        Some(dir) => {
            let (run, config) = RunDir::open(dir)?;
            if args.phase == Some(1) && run.has_phase2() {
                bail!(
                    "{}: --phase 1: this run has gone on to Phase 2 already (its weights hold phi); resume it without --phase 1",
                    run.root().display()
                );
            }
            let file = run.root().join("config.toml").display().to_string();
            let this = env!("CARGO_PKG_VERSION");
            // a run trained part by one version and part by another is neither's result
            if !config.sama_version.is_empty() && config.sama_version != this {
                bail!(
                    "{file}: field `sama_version`: this run was started by sama {}, this is sama {this}; resume it with sama {}, or train it again with this one (`sama train --config {file} --out NEW_DIR`)",
                    config.sama_version,
                    config.sama_version
                );
            }
            let world = TrainWorld::resolve(&config, |_| file.clone())?;
            if !run.has_phase1() && !run.has_phase2() {
                // a finished run, or one with weights whose checkpoint/ was removed: starting
                // over would replace its weights with a new training's, which is not resuming
                let finished = run.summary_path().exists();
                if finished || (run.weights_path().exists() && !run.has_checkpoint_dir()) {
                    bail!(
                        "{}: this run {}, but checkpoint/ holds no iteration, so there is nothing to resume from; train it again into a new directory (`sama train --config {file} --out NEW_DIR`)",
                        run.root().display(),
                        if finished { "finished (summary.json)" } else { "has weights" }
                    );
                }
                say!(
                    "{}: no checkpoint yet: training starts from the beginning",
                    run.root().display()
                );
            }
            run.ensure_checkpoint_dir()?;
            (run, config, world)
        }
        None => {
            let config = resolve_config(args)?;
            // the names and files first: a bad one leaves no run directory behind
            let world = TrainWorld::resolve(&config, |field| match (field, &args.config) {
                ("trajectory", _) if args.trajectory.is_some() => "--trajectory".to_string(),
                (_, Some(file)) => file.display().to_string(),
                (_, None) => "the built-in defaults".to_string(),
            })?;
            let out = args.out.clone().unwrap_or_else(|| default_out(&config));
            (RunDir::create(&out, &config)?, config, world)
        }
    };
    let flags = StopFlags::resolve(args, args.resume.is_some().then_some(&run))?;
    if args.resume.is_some() && args.phase.is_none() && flags.phase == 1 {
        say!(
            "{}: started with --phase 1: stopping after Phase 1 (resume with --phase 2 to go on into Phase 2)",
            run.root().display()
        );
    }
    flags.write(&run)?;
    if let Some(note) = crate::commands::outside_x_note(&world.trajectory, &world.vehicle) {
        say!("{note}");
    }
    let setup = world.setup(&config);
    let (scenario, trajectory) = (&world.scenario, &world.trajectory);
    let p1 = &config.phase1;
    // our additions to the paper's Phase 1 that this run takes (by default or by the config)
    let mut ours = Vec::new();
    if !p1.latent().is_learned() {
        ours.push(format!("latent {}", p1.latent().as_str()));
    }
    if !p1.plan_stages().is_empty() {
        let k: Vec<String> = p1.plan_stages().iter().map(usize::to_string).collect();
        ours.push(format!("plan stages {}", k.join(", ")));
    }
    if p1.final_learning_rate() < p1.learning_rate {
        ours.push(format!(
            "the last iteration's rate falling to {:e}",
            p1.final_learning_rate()
        ));
    }
    let ours = if ours.is_empty() {
        String::new()
    } else {
        format!(" ({})", ours.join("; "))
    };
    say!(
        "Phase 1: {}{ours} on {} with the {} in `{}`, seed {}: 1 + {} × {} demonstrations → {}",
        p1.method,
        trajectory.name(),
        world.vehicle.name(),
        scenario.name,
        config.seed,
        p1.iterations,
        p1.demos_per_iteration,
        run.root().display()
    );
    let p2 = &config.phase2;
    let adaptive = p1.method.has_latent();
    let phase2 = flags.phase >= 2 && adaptive && p2.iterations > 0;
    if phase2 {
        let frozen = match p2.first_finetune_iteration() {
            None => "pi and mu frozen".to_string(),
            Some(f) => format!(
                "mu frozen, pi fine-tuned on ẑ in the last {} (iterations {f}…{}{})",
                p2.iterations - f,
                p2.iterations - 1,
                if p2.iterations - f < p2.finetune_iterations {
                    format!(
                        "; phase2.finetune_iterations = {} asks for more, but iteration 0 trains phi alone",
                        p2.finetune_iterations
                    )
                } else {
                    String::new()
                }
            ),
        };
        say!(
            "then Phase 2: phi (history rows: {}{}) from {} × {} rollouts in `{}`, {frozen}",
            p2.phi_input.as_str(),
            if p2.phi_skip {
                ", linear skip path"
            } else {
                ""
            },
            p2.iterations,
            p2.rollouts_per_iteration,
            scenario.name
        );
    } else if flags.phase >= 2 && !adaptive {
        say!("Phase 2 skipped: an SA policy has no latent to estimate");
    }
    let start = Instant::now();
    let trained = sama_eval::train::train(&mut run, &config, phase2, None, &Bars::new())?;
    let last1 = trained.phase1.last();
    let phase1_s = last1.map_or(0.0, |m| m.wall_s);
    let phase1_demos = last1.map_or(0, |m| m.demos);
    let samples = last1.map_or(0, |m| m.samples);
    let weights = trained.weights;
    let phase2 = match trained.phase2.last() {
        Some(last) => json!({
            "iterations": p2.iterations,
            "rollouts": last.demos,
            "windows": last.samples,
            "train_wall_s": last.wall_s,
        }),
        None => serde_json::Value::Null,
    };

    // final evaluation on fresh realizations: pi with the true z, and sama with ẑ
    let seeds = final_eval_seeds(flags.final_eval);
    let eval = evaluate_student(&setup, scenario, &weights, &seeds)?;
    let eval_sama = match weights.phi {
        Some(_) => Some(evaluate_sama(
            &setup,
            scenario,
            &weights.to_safetensors().into(),
            &seeds,
        )?),
        None => None,
    };
    let controller = if weights.phi.is_some() {
        "sama"
    } else if adaptive {
        "sama-true-z"
    } else {
        "sa"
    };
    let summary = json!({
        "run": run.root().display().to_string(),
        "method": p1.method.to_string(),
        "trajectory": trajectory.name(),
        "scenario": scenario.name,
        "seed": config.seed,
        "phase": if weights.phi.is_some() { 2 } else { 1 },
        "iterations": p1.iterations,
        "demos": phase1_demos,
        "samples": samples,
        "train_wall_s": phase1_s,
        "phase2": phase2,
        "session_wall_s": start.elapsed().as_secs_f64(),
        "final_eval": eval,
        "final_eval_sama": eval_sama,
        "controller": controller,
    });
    run.write_summary(&summary)?;
    say!(
        "done: {} (Phase 1 {:.1} s{}, this session {:.1} s)",
        run.root().display(),
        phase1_s,
        match phase2.get("train_wall_s") {
            Some(v) => format!(", Phase 2 {:.1} s", v.as_f64().unwrap_or(f64::NAN)),
            None => String::new(),
        },
        start.elapsed().as_secs_f64()
    );
    say!(
        "final evaluation over {} of `{}`: {} APE {:.4} ± {:.4} m, robustness {:.0} %{}",
        count(eval.episodes, "realization"),
        scenario.name,
        if adaptive {
            "with the true z"
        } else {
            "sa (no latent)"
        },
        eval.ape_mean_m,
        eval.ape_std_m,
        100.0 * eval.robustness,
        eval.diverged_note()
    );
    if let Some(s) = &eval_sama {
        say!(
            "                 sama (ẑ from phi): APE {:.4} ± {:.4} m, robustness {:.0} %, R² of ẑ {:.3}{}",
            s.eval.ape_mean_m,
            s.eval.ape_std_m,
            100.0 * s.eval.robustness,
            s.latent_r2,
            s.eval.diverged_note()
        );
    }
    // the paper's test of the trajectory (Table II); a user trajectory under wind
    let scenario = sama_eval::experiments::TABLE_CASES
        .iter()
        .find(|(t, _)| *t == config.trajectory)
        .map_or("wind", |(_, s)| s);
    say!(
        "next: sama simulate --controller {controller} --run {} --trajectory {} --scenario {scenario}",
        run.root().display(),
        config.trajectory
    );
    if args.json {
        crate::output::print_json(&summary)?;
    }
    Ok(())
}

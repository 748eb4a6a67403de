//! `sama train`: Phase 1 (DAgger + tube-guided augmentation) into a run directory, with a
//! progress bar per stage, a checkpoint per iteration and `--resume`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use sama_learn::collect::CollectSetup;
use sama_learn::phase1::{
    evaluate_student, final_eval_seeds, run_phase1, IterationMetrics, Method, Progress,
};
use sama_learn::{RunDir, TrainConfig};
use sama_sim::error::read_text;
use sama_sim::{Scenario, Trajectory, Vehicle};

/// Arguments of `sama train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training config (TOML: seed, trajectory, scenario, vehicle, [expert], [phase1]); flags
    /// below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Method: dagger, sama-25, sama-50, sama-100, sama-100-ft, sa.
    #[arg(long)]
    method: Option<String>,
    /// Trajectory to learn: heart, eight, or a CSV file.
    #[arg(long)]
    trajectory: Option<String>,
    /// Seed of the run.
    #[arg(long)]
    seed: Option<u64>,
    /// DAgger iterations after the first demonstration.
    #[arg(long)]
    iterations: Option<usize>,
    /// Demonstrations per DAgger iteration.
    #[arg(long)]
    demos: Option<usize>,
    /// Run directory to create (default runs/<method>-<trajectory>-seed<N>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last finished iteration.
    #[arg(long, conflicts_with_all = ["config", "method", "trajectory", "seed", "iterations", "demos", "out"])]
    resume: Option<PathBuf>,
    /// Stop after this phase (1; Phase 2, the adaptation module, is not in this build yet).
    #[arg(long, default_value_t = 1)]
    phase: u8,
    /// Realizations of the training environment for the final evaluation.
    #[arg(long, default_value_t = 10)]
    final_eval: usize,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Progress bars on stderr, one per stage, and a line per iteration.
struct Bars {
    bar: Mutex<Option<ProgressBar>>,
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
        eprintln!(
            "iteration {}: {} demos, {} samples, loss {:.5}, eval APE {:.4} m, robustness {:.0} %, {:.1} s so far",
            m.iteration,
            m.demos,
            m.samples,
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
    if let Some(s) = args.seed {
        c.seed = s;
    }
    if let Some(n) = args.iterations {
        c.phase1.iterations = n;
    }
    if let Some(n) = args.demos {
        c.phase1.demos_per_iteration = n;
    }
    c.validate("--config")?;
    Ok(c)
}

fn default_out(c: &TrainConfig) -> PathBuf {
    let traj = Path::new(&c.trajectory)
        .file_stem()
        .map_or("trajectory".into(), |s| s.to_string_lossy().to_string());
    PathBuf::from("runs").join(format!("{}-{traj}-seed{}", c.phase1.method, c.seed))
}

/// `sama train`.
pub fn train(args: &TrainArgs) -> Result<()> {
    if args.phase != 1 {
        bail!("--phase {}: this build trains Phase 1 (--phase 1); Phase 2, the adaptation module, is not implemented yet", args.phase);
    }
    let (mut run, config) = match &args.resume {
        Some(dir) => RunDir::open(dir)?,
        None => {
            let config = resolve_config(args)?;
            let out = args.out.clone().unwrap_or_else(|| default_out(&config));
            (RunDir::create(&out, &config)?, config)
        }
    };
    let vehicle = Vehicle::resolve(&config.vehicle)?;
    let scenario = Scenario::resolve(&config.scenario)?;
    let trajectory = Trajectory::resolve(&config.trajectory)?;
    let setup = CollectSetup {
        vehicle: &vehicle,
        expert: &config.expert,
        scenario: &scenario,
        trajectory: &trajectory,
    };
    let p1 = &config.phase1;
    eprintln!(
        "Phase 1: {} on {} in `{}`, seed {}: 1 + {} × {} demonstrations → {}",
        p1.method,
        trajectory.name(),
        scenario.name,
        config.seed,
        p1.iterations,
        p1.demos_per_iteration,
        run.root().display()
    );
    let start = Instant::now();
    let bars = Bars {
        bar: Mutex::new(None),
    };
    let outcome = run_phase1(&setup, p1, config.seed, &scenario, &mut run, &bars)?;
    run.write_weights(&outcome.weights)?;

    // final evaluation of the policy with the true z on fresh realizations
    let seeds = final_eval_seeds(args.final_eval);
    let eval = evaluate_student(&setup, &scenario, &outcome.weights, &seeds)?;
    let last = outcome.metrics.last();
    let summary = json!({
        "run": run.root().display().to_string(),
        "method": p1.method.to_string(),
        "trajectory": trajectory.name(),
        "scenario": scenario.name,
        "seed": config.seed,
        "phase": 1,
        "iterations": p1.iterations,
        "demos": last.map_or(0, |m| m.demos),
        "samples": outcome.samples,
        "train_wall_s": last.map_or(0.0, |m| m.wall_s),
        "session_wall_s": start.elapsed().as_secs_f64(),
        "final_eval": eval,
        "controller": if outcome.weights.mu.is_some() { "sama-true-z" } else { "sa" },
    });
    run.write_summary(&summary)?;
    let controller = summary["controller"].as_str().unwrap_or("sama-true-z");
    eprintln!(
        "done: {} (Phase 1 {:.1} s). Final evaluation over {} realizations of `{}`: APE {:.4} ± {:.4} m, robustness {:.0} %",
        run.root().display(),
        last.map_or(0.0, |m| m.wall_s),
        eval.episodes,
        scenario.name,
        eval.ape_mean_m,
        eval.ape_std_m,
        100.0 * eval.robustness
    );
    eprintln!(
        "next: sama simulate --controller {controller} --run {} --trajectory {} --scenario wind",
        run.root().display(),
        config.trajectory
    );
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    }
    Ok(())
}

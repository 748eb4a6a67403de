//! The paper's experiments (§V), one function each, and `reproduce`, which runs them all into
//! a directory that can be resumed after a kill.
//!
//! ```text
//! OUT/reproduce.json         the sizes (ReproduceConfig); a resumed run must have the same
//! OUT/runs/<name>/           every training run (a run directory, resumable by itself)
//! OUT/data/<step>.json       each finished step's numbers (a step whose file exists is skipped)
//! OUT/results.json           every number that follows from the seeds (deterministic)
//! OUT/timing.json            every number read from a clock (Table III, training times)
//! OUT/report.md, OUT/figures/*.{png,svg}
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use rayon::prelude::*;
use sama_control::RtmpcConfig;
use sama_learn::phase1::eval_seeds;
use sama_learn::{CollectSetup, IterationMetrics, Method, Phase1Config, Phase2Config, Progress};
use sama_learn::{RunDir, TrainConfig};
use sama_sim::{Scenario, Trajectory, Vehicle, N_LATENT};

use crate::controllers::Prototype;
use crate::metrics::{evaluate, fly_recorded, time_actions, ActionTiming, ControllerEval};
use crate::train::train;
use crate::EvalError;

/// The controllers of Table II and III, in the paper's order.
pub const TABLE_CONTROLLERS: [&str; 4] = ["expert", "rtmpc-do", "sa", "sama"];

/// The two evaluations of Table II: (trajectory, scenario).
pub const TABLE_CASES: [(&str, &str); 2] = [("heart", "wind"), ("eight", "model-error")];

/// The sizes of a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReproduceConfig {
    /// `--quick`: everything at a reduced size.
    pub quick: bool,
    /// Seed of the Table II policies.
    pub seed: u64,
    /// The vehicle (name or TOML path).
    pub vehicle: String,
    /// The expert.
    pub expert: RtmpcConfig,
    /// Phase 1 of the sama-100-ft and SA policies of Table II (one per trajectory).
    pub policy_phase1: Phase1Config,
    /// Phase 2 of the sama-100-ft policies.
    pub policy_phase2: Phase2Config,
    /// Realizations per controller in Table II (paper: 30), seeds 0…N−1.
    pub table_episodes: usize,
    /// The methods of Fig. 3 and 4.
    pub curve_methods: Vec<Method>,
    /// Seeds per method in Fig. 3 and 4 (paper: 6), 0…N−1.
    pub curve_seeds: usize,
    /// Phase 1 of the Fig. 3–4 runs (the method is set per run; `eval_episodes` realizations
    /// of the training and of the test environment judge each iteration; paper: 10).
    pub curve_phase1: Phase1Config,
}

impl ReproduceConfig {
    /// The paper's sizes: Table II policies as `sama train` trains them, 30 realizations,
    /// 6 seeds of 10 realizations for Fig. 3–4.
    pub fn full() -> Self {
        let d = TrainConfig::defaults();
        ReproduceConfig {
            quick: false,
            seed: 0,
            vehicle: d.vehicle,
            expert: d.expert,
            policy_phase1: d.phase1.clone(),
            policy_phase2: d.phase2,
            table_episodes: 30,
            curve_methods: vec![
                Method::Dagger,
                Method::Sama(25),
                Method::Sama(50),
                Method::Sama(100),
                Method::SamaFt,
            ],
            curve_seeds: 6,
            // Fig. 3 compares the paper's Phase-1 methods: its latent and no plan stages for
            // each of them (sama-100-ft's defaults in `sama train` are ours; the constant
            // rate, `final_learning_rate` left out, is every method's default)
            curve_phase1: Phase1Config {
                iterations: 5,
                demos_per_iteration: 2,
                eval_episodes: 10,
                latent: Some(sama_learn::weights::Latent::Learned),
                plan_stages: Some(Vec::new()),
                ..d.phase1
            },
        }
    }

    /// Everything at a reduced size (≤ 10 min on 2 cores).
    pub fn quick() -> Self {
        let f = ReproduceConfig::full();
        ReproduceConfig {
            quick: true,
            policy_phase1: Phase1Config {
                iterations: 3,
                eval_episodes: 4,
                ..f.policy_phase1
            },
            policy_phase2: Phase2Config {
                iterations: 10,
                rollouts_per_iteration: 8,
                updates_per_iteration: 400,
                eval_episodes: 4,
                // 6 of its 10 iterations (the full default: 10 of 20 since session 30): the
                // quick run of sessions 28–29 bit for bit, in its time (docs/reproduce.md)
                finetune_iterations: 6,
                ..f.policy_phase2
            },
            table_episodes: 10,
            curve_seeds: 2,
            curve_phase1: Phase1Config {
                iterations: 2,
                demos_per_iteration: 2,
                epochs_first: 30,
                epochs: 15,
                eval_episodes: 4,
                ..f.curve_phase1
            },
            ..f
        }
    }

    fn train_config(
        &self,
        method: Method,
        trajectory: &str,
        seed: u64,
        p1: &Phase1Config,
    ) -> TrainConfig {
        TrainConfig {
            seed,
            trajectory: trajectory.into(),
            vehicle: self.vehicle.clone(),
            expert: self.expert.clone(),
            phase1: Phase1Config {
                method,
                ..p1.clone()
            },
            phase2: self.policy_phase2.clone(),
            ..TrainConfig::defaults()
        }
        // as the run directory records it, so that a resumed run compares equal
        .resolved()
    }

    /// Every step, in the order they run.
    pub fn steps(&self) -> Vec<Step> {
        let mut v = Vec::new();
        for (traj, _) in TABLE_CASES {
            v.push(Step::Policy {
                method: Method::SamaFt,
                trajectory: traj,
            });
            v.push(Step::Policy {
                method: Method::Sa,
                trajectory: traj,
            });
        }
        for (trajectory, scenario) in TABLE_CASES {
            v.push(Step::Table2 {
                trajectory,
                scenario,
            });
            v.push(Step::Traces {
                trajectory,
                scenario,
            });
        }
        v.push(Step::Table3);
        // the longest part last: the tables are there early in a full run
        for m in &self.curve_methods {
            for s in 0..self.curve_seeds as u64 {
                v.push(Step::Curve {
                    method: *m,
                    seed: s,
                });
            }
        }
        v
    }

    /// Expected wall time of the whole reproduction on a 2-core machine [s]: the training
    /// runs [`PARALLEL_RUNS`] at a time, then the rest.
    pub fn expected_total_s(&self) -> f64 {
        self.steps().iter().map(|s| self.expected_share_s(s)).sum()
    }

    /// A step's share of [`ReproduceConfig::expected_total_s`] [s]: a training run's expected
    /// time over the [`PARALLEL_RUNS`] that go at once, any other step's own.
    pub fn expected_share_s(&self, step: &Step) -> f64 {
        let e = self.expected_s(step);
        if step.is_training() {
            e / PARALLEL_RUNS as f64
        } else {
            e
        }
    }

    /// Expected wall time of a step on a 2-core machine [s] (a cost model calibrated on the
    /// measured quick and full runs, see docs/reproduce.md).
    pub fn expected_s(&self, step: &Step) -> f64 {
        match step {
            Step::Policy { method, .. } => {
                let p1 = phase1_cost_s(*method, &self.policy_phase1);
                if *method == Method::Sa {
                    p1
                } else {
                    p1 + phase2_cost_s(&self.policy_phase2)
                }
            }
            Step::Curve { method, .. } => {
                // the test-environment evaluation doubles the per-iteration evaluation
                phase1_cost_s(*method, &self.curve_phase1)
                    + (self.curve_phase1.iterations + 1) as f64
                        * self.curve_phase1.eval_episodes as f64
                        * EPISODE_POLICY_S
            }
            Step::Table2 { .. } => {
                self.table_episodes as f64
                    * (EPISODE_EXPERT_S + EPISODE_RTMPC_DO_S + 2.0 * EPISODE_POLICY_S)
                    / CORES
            }
            Step::Traces { .. } => EPISODE_EXPERT_S + EPISODE_RTMPC_DO_S + 2.0 * EPISODE_POLICY_S,
            Step::Table3 => 1.5 * (EPISODE_EXPERT_S + EPISODE_RTMPC_DO_S + 2.0 * EPISODE_POLICY_S),
        }
    }
}

// cost model (measured on the 2-core machine, docs/benchmarks.md)
const CORES: f64 = 2.0;
const PHI_WINDOWS_PER_S: f64 = 45_000.0;
const DEMO_S: f64 = 0.35;
const EPISODE_POLICY_S: f64 = 0.12;
// one 10 s episode with its controller set up [s]; session 9: Table II on heart + wind (30
// episodes each of expert, rtmpc-do, sa, sama and sama-true-z) took 11.9 s
const EPISODE_EXPERT_S: f64 = 0.2;
const EPISODE_RTMPC_DO_S: f64 = 0.35;

/// pi+mu training samples per second on a dataset of `n` samples, two runs side by side:
/// 65 k/s up to 20 k samples, 8 k/s less per doubling beyond (the data outgrow the caches),
/// at least 45 k/s. Measured in session 6: sama-100-ft (about 21 k samples) 60 k/s, sama-50
/// (60 k) 53 k/s, sama-100 (120 k) 47 k/s; `--quick` as predicted (7.0 min).
fn train_samples_per_s(n: f64) -> f64 {
    (65_000.0 - 8_000.0 * (n / 20_000.0).log2().max(0.0)).max(45_000.0)
}

fn phase1_cost_s(method: Method, p1: &Phase1Config) -> f64 {
    let p1 = Phase1Config {
        method,
        ..p1.clone()
    };
    let labels = 200.0;
    // samples per labelled step: the label, its tube samples, its plan-stage labels
    let per_label = |it: usize| (1 + method.n_augment(it) + p1.plan_stages().len()) as f64;
    let mut samples = labels * per_label(0);
    let mut cost = p1.epochs_first as f64 * samples / train_samples_per_s(samples) + DEMO_S;
    for it in 1..=p1.iterations {
        samples += p1.demos_per_iteration as f64 * labels * per_label(it);
        cost += p1.epochs as f64 * samples / train_samples_per_s(samples)
            + p1.demos_per_iteration as f64 * DEMO_S / CORES;
    }
    cost + (p1.iterations + 1) as f64 * p1.eval_episodes as f64 * EPISODE_POLICY_S / CORES
}

fn phase2_cost_s(p2: &Phase2Config) -> f64 {
    p2.iterations as f64
        * (p2.updates_per_iteration as f64 * (p2.chunks_per_batch * p2.windows_per_chunk) as f64
            / PHI_WINDOWS_PER_S
            + (p2.rollouts_per_iteration + p2.eval_episodes) as f64 * 2.0 * EPISODE_POLICY_S
                / CORES)
}

/// One step of a reproduction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Train a Table II policy: sama-100-ft (Phase 1 and 2) or sa (Phase 1) on a trajectory.
    Policy {
        /// sama-100-ft or sa.
        method: Method,
        /// heart or eight.
        trajectory: &'static str,
    },
    /// One Phase-1 run of Fig. 3–4 on the heart.
    Curve {
        /// The method.
        method: Method,
        /// Its seed.
        seed: u64,
    },
    /// A column of Table II.
    Table2 {
        /// The trajectory.
        trajectory: &'static str,
        /// The scenario.
        scenario: &'static str,
    },
    /// The recorded episodes of Fig. 5–7.
    Traces {
        /// The trajectory.
        trajectory: &'static str,
        /// The scenario.
        scenario: &'static str,
    },
    /// Table III.
    Table3,
}

impl Step {
    /// Whether the step trains a run.
    pub fn is_training(&self) -> bool {
        matches!(self, Step::Policy { .. } | Step::Curve { .. })
    }

    /// A short description.
    pub fn describe(&self) -> String {
        match self {
            Step::Policy { method, trajectory } => format!("train {method} on the {trajectory}"),
            Step::Curve { method, seed } => format!("Fig. 3-4: {method}, seed {seed}"),
            Step::Table2 {
                trajectory,
                scenario,
            } => format!("Table II: {trajectory} + {scenario}"),
            Step::Traces {
                trajectory,
                scenario,
            } => format!("Fig. 5-7: episodes on {trajectory} + {scenario}"),
            Step::Table3 => "Table III: time per action".into(),
        }
    }
}

/// Where a reproduction lives.
#[derive(Debug, Clone)]
pub struct ReproduceDir {
    root: PathBuf,
}

impl ReproduceDir {
    /// The directory `root` for `config`: created, or continued if it holds a reproduction of
    /// the same config (another config there is an error naming the file).
    pub fn open(root: &Path, config: &ReproduceConfig) -> Result<Self, EvalError> {
        let d = ReproduceDir {
            root: root.to_path_buf(),
        };
        // a training run's directory (`sama train --out`) is not a reproduction's
        let path = root.join("reproduce.json");
        if !path.exists() && root.join("config.toml").exists() {
            return Err(EvalError::file(
                root,
                "holds a training run (config.toml) and no reproduction (reproduce.json): give a new directory",
            ));
        }
        for sub in ["runs", "data", "figures"] {
            let p = root.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| EvalError::file(&p, e))?;
        }
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| EvalError::file(&path, e))?;
            let bad = |e: serde_json::Error| {
                EvalError::file(&path, format!("not a reproduction config: {e}"))
            };
            let mut value: serde_json::Value = serde_json::from_str(&text).map_err(bad)?;
            if let Some(p2) = value
                .get_mut("policy_phase2")
                .and_then(|v| v.as_object_mut())
            {
                // written before phi's input had a setting: phi read the paper's pairs
                p2.entry("phi_input").or_insert_with(|| "pairs".into());
                // written before the learning rate fell by default (session 13): it was constant
                if let Some(lr) = p2.get("learning_rate").cloned() {
                    p2.entry("learning_rate_final").or_insert(lr);
                }
                // written before Phase 2's loss was weighted by pi's sensitivity (session 16)
                p2.entry("loss").or_insert_with(|| "mse".into());
                // written before pi was fine-tuned on ẑ by default (session 19)
                p2.entry("finetune_iterations").or_insert(0.into());
                // written before phi had the skip path (session 27): it had none
                p2.entry("phi_skip").or_insert(false.into());
            }
            let old: ReproduceConfig = serde_json::from_value(value).map_err(bad)?;
            if &old != config {
                return Err(EvalError::file(
                    &path,
                    format!(
                        "this directory holds a reproduction with other settings (quick: {}); use another --out or the same settings",
                        old.quick
                    ),
                ));
            }
        } else {
            d.write_json(&path, config)?;
        }
        Ok(d)
    }

    /// The root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn write_json<T: Serialize>(&self, path: &Path, value: &T) -> Result<(), EvalError> {
        let text = serde_json::to_string_pretty(value).map_err(|e| EvalError::file(path, e))?;
        sama_sim::io::atomic_write(path, |w| w.write_all(text.as_bytes()))
            .map_err(|e| EvalError::file(path, e))
    }

    fn read_json<T: DeserializeOwned>(&self, path: &Path) -> Result<Option<T>, EvalError> {
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(path).map_err(|e| EvalError::file(path, e))?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| EvalError::file(path, format!("unreadable step result: {e}")))
    }

    /// The step result `data/<name>.json` if an earlier session wrote it (false), else
    /// `compute`'s, written there (true).
    fn cached<T: Serialize + DeserializeOwned>(
        &self,
        name: &str,
        compute: impl FnOnce() -> Result<T, EvalError>,
    ) -> Result<(T, bool), EvalError> {
        let path = self.data(name);
        if let Some(v) = self.read_json(&path)? {
            return Ok((v, false));
        }
        let v = compute()?;
        self.write_json(&path, &v)?;
        Ok((v, true))
    }

    fn data(&self, name: &str) -> PathBuf {
        self.root.join("data").join(format!("{name}.json"))
    }

    fn run_path(&self, name: &str) -> PathBuf {
        self.root.join("runs").join(name)
    }
}

/// A training run's numbers (the wall times are in [`Timing`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The run directory's name under `runs/`.
    pub run: String,
    /// The method.
    pub method: String,
    /// The trajectory.
    pub trajectory: String,
    /// The seed.
    pub seed: u64,
    /// One line per iteration (Phase 1, then Phase 2), wall times removed.
    pub metrics: Vec<IterationMetrics>,
    /// The cumulative training wall time (collection + training) after each line of
    /// `metrics` [s]; moved to [`Timing`] before the record enters the results.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub wall_s: Vec<f64>,
}

impl RunRecord {
    /// Whether the run is one of Fig. 3–4 (the others are the Table II policies).
    pub fn is_curve(&self) -> bool {
        self.run.starts_with(CURVE_PREFIX)
    }
}

/// A column of Table II: every controller on one (trajectory, scenario).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table2Column {
    /// The trajectory.
    pub trajectory: String,
    /// The scenario.
    pub scenario: String,
    /// Realizations (seeds 0…N−1).
    pub episodes: usize,
    /// One row per controller (TABLE_CONTROLLERS, then sama-true-z).
    pub rows: Vec<ControllerEval>,
}

/// One controller's recorded episode, every 10th step (50 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// The controller.
    pub controller: String,
    /// Time [s].
    pub t: Vec<f64>,
    /// Position x [m].
    pub px: Vec<f64>,
    /// Position y [m].
    pub py: Vec<f64>,
    /// Reference x [m].
    pub ref_px: Vec<f64>,
    /// Reference y [m].
    pub ref_py: Vec<f64>,
    /// ‖p − p_ref‖ [m].
    pub error_m: Vec<f64>,
    /// `sama`: z = mu(e), per latent dimension (N_LATENT rows).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub z: Vec<Vec<f64>>,
    /// `sama`: ẑ, per latent dimension.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub z_hat: Vec<Vec<f64>>,
    /// The episode's APE [m].
    pub ape_m: f64,
    /// The episode ended Completed.
    pub completed: bool,
}

/// The traces of one (trajectory, scenario), realization 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Traces {
    /// The trajectory.
    pub trajectory: String,
    /// The scenario.
    pub scenario: String,
    /// One per controller.
    pub traces: Vec<Trace>,
}

/// Everything read from a clock.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Table III: time per action over one episode of heart + wind.
    pub table3: Vec<ActionTiming>,
    /// Per training run: cumulative training wall time after each iteration [s].
    pub runs: Vec<(String, Vec<f64>)>,
    /// Per step: its wall time in the session that ran it [s] (training runs overlap, so
    /// these add up to more than the wall time).
    pub steps: Vec<(String, f64)>,
    /// Wall time of each session that ran to the end [s] (a killed session is not counted).
    pub sessions_s: Vec<f64>,
}

/// Every number that follows from the seeds: the same twice (results.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// The sizes.
    pub config: ReproduceConfig,
    /// The training runs (Table II policies, then Fig. 3–4).
    pub runs: Vec<RunRecord>,
    /// Table II.
    pub table2: Vec<Table2Column>,
    /// Fig. 5–7.
    pub traces: Vec<Traces>,
}

/// Traces keep every 10th step (50 Hz) …
const TRACE_EVERY: usize = 10;

/// … rounded to 1e-6 (of a metre, a second, a latent unit): they are drawn, not computed on.
fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

const CURVE_PREFIX: &str = "curve-";

/// The run directory name of a Table II policy (`curve` false) or a Fig. 3–4 run.
fn run_name(method: Method, trajectory: &str, seed: u64, curve: bool) -> String {
    let prefix = if curve { CURVE_PREFIX } else { "" };
    format!("{prefix}{method}-{trajectory}-seed{seed}")
}

/// What the steps see.
struct Context<'a> {
    cfg: &'a ReproduceConfig,
    dir: &'a ReproduceDir,
    vehicle: Vehicle,
}

impl Context<'_> {
    /// Trains (or resumes, or reads back) a run: its record (with the wall times), and the share
    /// of its iterations trained in this session (0: read back from `data/`, or from a run
    /// directory that had ended, e.g. one copied in). A run directory that is there already
    /// must hold the same config.
    fn train_run(
        &self,
        method: Method,
        trajectory: &str,
        seed: u64,
        p1: &Phase1Config,
        phase2: bool,
        test: bool,
    ) -> Result<(RunRecord, f64), EvalError> {
        let name = run_name(method, trajectory, seed, test);
        let trained_here = TrainedIterations::default();
        let (record, fresh) = self.dir.cached(&format!("run-{name}"), || {
            let path = self.dir.run_path(&name);
            let config = self.cfg.train_config(method, trajectory, seed, p1);
            let mut run = if path.join("config.toml").exists() {
                let (run, old) = RunDir::open(&path)?;
                let same = TrainConfig {
                    sama_version: config.sama_version.clone(),
                    ..old
                } == config;
                if !same {
                    return Err(EvalError::file(
                        &run.config_path(),
                        "this run was made with other settings than this reproduction's",
                    ));
                }
                run
            } else {
                RunDir::create(&path, &config)?
            };
            let test_scenario = Scenario::resolve("test")?;
            let seeds = eval_seeds(p1.eval_episodes);
            let trained = train(
                &mut run,
                &config,
                phase2,
                test.then_some((&test_scenario, seeds.as_slice())),
                &trained_here,
            )?;
            let mut metrics: Vec<IterationMetrics> =
                trained.phase1.into_iter().chain(trained.phase2).collect();
            let wall_s = metrics.iter().map(|m| m.wall_s).collect();
            for m in &mut metrics {
                (m.wall_s, m.collect_s, m.train_s) = (0.0, 0.0, 0.0);
            }
            Ok(RunRecord {
                run: name.clone(),
                method: method.to_string(),
                trajectory: trajectory.into(),
                seed,
                metrics,
                wall_s,
            })
        })?;
        // the share of the run's iterations trained here: 0 for a run that had ended (its 0.2 s
        // would skew the pace estimate), below 1 for one resumed from its checkpoint
        let here = trained_here.0.load(Ordering::Relaxed);
        let ran = if fresh && here > 0 {
            here as f64 / record.metrics.len().max(here) as f64
        } else {
            0.0
        };
        Ok((record, ran))
    }

    fn policy_dir(&self, method: Method, trajectory: &str) -> PathBuf {
        self.dir
            .run_path(&run_name(method, trajectory, self.cfg.seed, false))
    }

    /// The four controllers of Table II for `trajectory` (and sama-true-z).
    fn prototypes(&self, trajectory: &str) -> Result<Vec<(&'static str, Prototype)>, EvalError> {
        let mut v = Vec::new();
        for name in TABLE_CONTROLLERS.iter().chain(["sama-true-z"].iter()) {
            let run = match *name {
                "sa" => Some(self.policy_dir(Method::Sa, trajectory)),
                "sama" | "sama-true-z" => Some(self.policy_dir(Method::SamaFt, trajectory)),
                _ => None,
            };
            v.push((
                *name,
                Prototype::new(name, &self.vehicle, &self.cfg.expert, run.as_deref())?,
            ));
        }
        Ok(v)
    }
}

/// Table II for one (trajectory, scenario): each controller on realizations 0…N−1.
pub fn table2_column(
    vehicle: &Vehicle,
    expert: &RtmpcConfig,
    trajectory: &Trajectory,
    scenario: &Scenario,
    controllers: &[(&str, Prototype)],
    episodes: usize,
) -> Result<Table2Column, EvalError> {
    let setup = CollectSetup {
        vehicle,
        expert,
        scenario,
        trajectory,
    };
    let seeds: Vec<u64> = (0..episodes as u64).collect();
    let rows = controllers
        .iter()
        .map(|(name, p)| evaluate(name, p, &setup, &seeds))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Table2Column {
        trajectory: trajectory.name(),
        scenario: scenario.name.clone(),
        episodes,
        rows,
    })
}

/// The recorded episodes of realization 0 for Fig. 5–7.
pub fn traces(
    vehicle: &Vehicle,
    expert: &RtmpcConfig,
    trajectory: &Trajectory,
    scenario: &Scenario,
    controllers: &[(&str, Prototype)],
) -> Traces {
    let setup = CollectSetup {
        vehicle,
        expert,
        scenario,
        trajectory,
    };
    let traces = controllers
        .iter()
        .map(|(name, p)| {
            let ep = fly_recorded(p, &setup, 0);
            let rows: Vec<_> = ep.log.iter().step_by(TRACE_EVERY).collect();
            let col = |f: &dyn Fn(&sama_sim::StepRecord) -> f64| {
                rows.iter().map(|r| round6(f(r))).collect()
            };
            let latent = |hat: bool| -> Vec<Vec<f64>> {
                if rows.iter().all(|r| r.latent.is_none()) {
                    return Vec::new();
                }
                (0..N_LATENT)
                    .map(|d| {
                        rows.iter()
                            .map(|r| {
                                r.latent.map_or(f64::NAN, |l| {
                                    round6(if hat { l.z_hat[d] } else { l.z[d] })
                                })
                            })
                            .collect()
                    })
                    .collect()
            };
            Trace {
                controller: name.to_string(),
                t: col(&|r| r.t),
                px: col(&|r| r.x[0]),
                py: col(&|r| r.x[1]),
                ref_px: col(&|r| r.reference.position_world.x),
                ref_py: col(&|r| r.reference.position_world.y),
                error_m: col(&|r| {
                    ((r.x[0] - r.reference.position_world.x).powi(2)
                        + (r.x[1] - r.reference.position_world.y).powi(2)
                        + (r.x[2] - r.reference.position_world.z).powi(2))
                    .sqrt()
                }),
                z: if *name == "sama" {
                    latent(false)
                } else {
                    Vec::new()
                },
                z_hat: if *name == "sama" {
                    latent(true)
                } else {
                    Vec::new()
                },
                ape_m: ep.summary.ape_m,
                completed: ep.summary.end == sama_sim::EpisodeEnd::Completed,
            }
        })
        .collect();
    Traces {
        trajectory: trajectory.name(),
        scenario: scenario.name.clone(),
        traces,
    }
}

/// What a reproduction reports while it runs (the CLI prints; tests stay quiet).
pub trait ReproduceProgress: Sync {
    /// Step `k` of `n` starts; it should take about `expected_s`.
    fn started(&self, _k: usize, _n: usize, _step: &Step, _expected_s: f64) {}
    /// Step `k` ended after `wall_s`, having done the share `ran` of its work in this session:
    /// 0 when its result was read back, 1 when it ran whole, in between for a training resumed
    /// from its checkpoint (the share of its iterations trained here).
    fn finished(&self, _k: usize, _n: usize, _step: &Step, _wall_s: f64, _ran: f64) {}
}

/// Reports nothing.
pub struct QuietReproduce;
impl ReproduceProgress for QuietReproduce {}

/// Counts the iterations a training call trains (those resumed from a checkpoint are not
/// reported to the progress).
#[derive(Default)]
struct TrainedIterations(AtomicUsize);

impl Progress for TrainedIterations {
    fn iteration(&self, _metrics: &IterationMetrics) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

/// Training runs that go at the same time: training a network uses one core, so two runs fill
/// the two cores of a laptop-class machine (the results do not depend on it).
pub const PARALLEL_RUNS: usize = 2;

/// Runs (or resumes) every step into `dir`, in the order of [`ReproduceConfig::steps`]:
/// consecutive training steps go [`PARALLEL_RUNS`] at a time, every other step on its own (each
/// in parallel over its episodes; Table III on one thread with nothing else running). Returns
/// the deterministic results and the timings.
pub fn reproduce(
    dir: &ReproduceDir,
    cfg: &ReproduceConfig,
    progress: &dyn ReproduceProgress,
) -> Result<(Results, Timing), EvalError> {
    let ctx = Context {
        cfg,
        dir,
        vehicle: Vehicle::resolve(&cfg.vehicle)?,
    };
    let steps = cfg.steps();
    let n = steps.len();
    let mut results = Results {
        config: cfg.clone(),
        runs: Vec::new(),
        table2: Vec::new(),
        traces: Vec::new(),
    };
    let session = Instant::now();
    let mut timing: Timing = dir.read_json(&dir.data("timing"))?.unwrap_or_default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(PARALLEL_RUNS)
        .build()
        .map_err(|e| EvalError::Usage(format!("cannot start the training threads: {e}")))?;
    let mut k = 0;
    while k < n {
        let batch: Vec<(usize, Step)> = steps[k..]
            .iter()
            .copied()
            .take_while(Step::is_training)
            .enumerate()
            .map(|(i, s)| (k + i, s))
            .collect();
        if batch.is_empty() {
            let start = Instant::now();
            let fresh = ctx.run_step(&steps[k], k, n, progress, &mut results, &mut timing)?;
            let wall = start.elapsed().as_secs_f64();
            progress.finished(k, n, &steps[k], wall, if fresh { 1.0 } else { 0.0 });
            note(&mut timing, &steps[k], wall, fresh);
            k += 1;
        } else {
            let trained: Vec<Result<(RunRecord, f64, f64), EvalError>> = pool.install(|| {
                batch
                    .par_iter()
                    .map(|(k, step)| {
                        progress.started(*k, n, step, cfg.expected_s(step));
                        let start = Instant::now();
                        let (r, ran) = ctx.train_step(step)?;
                        let wall = start.elapsed().as_secs_f64();
                        progress.finished(*k, n, step, wall, ran);
                        Ok((r, ran, wall))
                    })
                    .collect()
            });
            for ((_, step), r) in batch.iter().zip(trained) {
                let (mut r, ran, wall) = r?;
                note(&mut timing, step, wall, ran > 0.0);
                record_wall(&mut timing, &mut r);
                results.runs.push(r);
            }
            k += batch.len();
        }
        dir.write_json(&dir.data("timing"), &timing)?;
    }
    timing.sessions_s.push(session.elapsed().as_secs_f64());
    dir.write_json(&dir.data("timing"), &timing)?;
    Ok((results, timing))
}

/// Keeps the wall time of a step that ran in this session.
fn note(timing: &mut Timing, step: &Step, wall: f64, fresh: bool) {
    if fresh {
        timing.steps.retain(|(name, _)| *name != step.describe());
        timing.steps.push((step.describe(), wall));
    }
}

impl Context<'_> {
    /// A training step: its run's record, and the share of it that ran in this session.
    fn train_step(&self, step: &Step) -> Result<(RunRecord, f64), EvalError> {
        let cfg = self.cfg;
        match *step {
            Step::Policy { method, trajectory } => self.train_run(
                method,
                trajectory,
                cfg.seed,
                &cfg.policy_phase1,
                method != Method::Sa,
                false,
            ),
            Step::Curve { method, seed } => {
                self.train_run(method, "heart", seed, &cfg.curve_phase1, false, true)
            }
            _ => unreachable!("only training steps are batched"),
        }
    }

    /// An evaluation step: its result goes into `results` (Table III into `timing`); whether
    /// it ran in this session.
    fn run_step(
        &self,
        step: &Step,
        k: usize,
        n: usize,
        progress: &dyn ReproduceProgress,
        results: &mut Results,
        timing: &mut Timing,
    ) -> Result<bool, EvalError> {
        let (cfg, dir) = (self.cfg, self.dir);
        progress.started(k, n, step, cfg.expected_s(step));
        Ok(match *step {
            Step::Policy { .. } | Step::Curve { .. } => unreachable!("training steps are batched"),
            Step::Table2 {
                trajectory,
                scenario,
            } => {
                let (col, fresh) =
                    dir.cached(&format!("table2-{trajectory}-{scenario}"), || {
                        table2_column(
                            &self.vehicle,
                            &cfg.expert,
                            &Trajectory::resolve(trajectory)?,
                            &Scenario::resolve(scenario)?,
                            &self.prototypes(trajectory)?,
                            cfg.table_episodes,
                        )
                    })?;
                results.table2.push(col);
                fresh
            }
            Step::Traces {
                trajectory,
                scenario,
            } => {
                let (t, fresh) = dir.cached(&format!("traces-{trajectory}-{scenario}"), || {
                    Ok(traces(
                        &self.vehicle,
                        &cfg.expert,
                        &Trajectory::resolve(trajectory)?,
                        &Scenario::resolve(scenario)?,
                        &self.prototypes(trajectory)?[..TABLE_CONTROLLERS.len()],
                    ))
                })?;
                results.traces.push(t);
                fresh
            }
            Step::Table3 => {
                if !timing.table3.is_empty() {
                    return Ok(false);
                }
                let (traj, scen) = TABLE_CASES[0];
                let (trajectory, scenario) = (Trajectory::resolve(traj)?, Scenario::resolve(scen)?);
                let setup = CollectSetup {
                    vehicle: &self.vehicle,
                    expert: &cfg.expert,
                    scenario: &scenario,
                    trajectory: &trajectory,
                };
                let protos = self.prototypes(traj)?;
                // one controller at a time on this thread, nothing else running
                timing.table3 = protos[..TABLE_CONTROLLERS.len()]
                    .iter()
                    .map(|(name, p)| time_actions(name, p, &setup, 0))
                    .collect();
                true
            }
        })
    }
}

/// Puts the run's wall times into `timing`.
fn record_wall(timing: &mut Timing, r: &mut RunRecord) {
    timing.runs.retain(|(n, _)| *n != r.run);
    timing
        .runs
        .push((r.run.clone(), std::mem::take(&mut r.wall_s)));
}

/// Mean and (population) standard deviation.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// One point of a Fig. 3–4 curve: a method after an iteration, over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// The method.
    pub method: String,
    /// The iteration.
    pub iteration: usize,
    /// Demonstrations so far.
    pub demos: usize,
    /// Seeds averaged.
    pub seeds: usize,
    /// APE in the training environment, mean and SD over seeds [m].
    pub train_ape_m: (f64, f64),
    /// Robustness there, mean and SD.
    pub train_robustness: (f64, f64),
    /// APE in the test environment [m].
    pub test_ape_m: (f64, f64),
    /// Robustness there.
    pub test_robustness: (f64, f64),
}

/// The curves of Fig. 3–4 from the runs' records.
pub fn curves(results: &Results) -> Vec<CurvePoint> {
    let mut out = Vec::new();
    for m in &results.config.curve_methods {
        let runs: Vec<&RunRecord> = results
            .runs
            .iter()
            .filter(|r| r.is_curve() && r.method == m.to_string())
            .collect();
        for it in 0..=results.config.curve_phase1.iterations {
            let rows: Vec<&IterationMetrics> = runs
                .iter()
                .filter_map(|r| r.metrics.iter().find(|x| x.phase == 1 && x.iteration == it))
                .collect();
            if rows.is_empty() {
                continue;
            }
            let get = |f: &dyn Fn(&IterationMetrics) -> f64| {
                mean_sd(&rows.iter().map(|r| f(r)).collect::<Vec<_>>())
            };
            out.push(CurvePoint {
                method: m.to_string(),
                iteration: it,
                demos: rows[0].demos,
                seeds: rows.len(),
                train_ape_m: get(&|r| r.eval_ape_m),
                train_robustness: get(&|r| r.eval_robustness),
                test_ape_m: get(&|r| r.test_ape_m.unwrap_or(f64::NAN)),
                test_robustness: get(&|r| r.test_robustness.unwrap_or(f64::NAN)),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quick_fits_its_budget_and_full_has_the_papers_sizes() {
        let q = ReproduceConfig::quick();
        let f = ReproduceConfig::full();
        // the cost model was calibrated on measured runs (docs/reproduce.md); --quick must stay
        // well inside its 10 minutes
        assert!(
            q.expected_total_s() < 8.0 * 60.0,
            "{}",
            q.expected_total_s()
        );
        assert!(f.expected_total_s() > 4.0 * q.expected_total_s());
        assert_eq!((f.table_episodes, f.curve_seeds), (30, 6));
        assert_eq!(f.curve_phase1.eval_episodes, 10);
        assert_eq!(f.policy_phase1, TrainConfig::defaults().phase1);
        assert_eq!(f.policy_phase2, TrainConfig::defaults().phase2);
        // every step has a distinct name: the timing entries are keyed by it
        let steps = f.steps();
        let mut names: Vec<String> = steps.iter().map(Step::describe).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), steps.len());
    }
}

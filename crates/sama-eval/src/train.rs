//! Training a run directory through Phase 1 and Phase 2, optionally judging every Phase-1
//! iteration in a second (test) environment as well (paper Fig. 4).

use sama_learn::phase1::{evaluate_student, run_phase1};
use sama_learn::phase2::run_phase2;
use sama_learn::{
    Checkpoint, CheckpointStore, CollectSetup, IterationMetrics, LearnError, PolicyWeights,
    Progress, RunDir, TrainConfig,
};
use sama_sim::{ConfigError, Scenario, Trajectory, Vehicle};

use crate::EvalError;

/// What a training run produced.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The final policy (with phi after Phase 2).
    pub weights: PolicyWeights,
    /// One line per Phase-1 iteration.
    pub phase1: Vec<IterationMetrics>,
    /// One line per Phase-2 iteration (empty when Phase 2 did not run).
    pub phase2: Vec<IterationMetrics>,
}

/// A store that evaluates each Phase-1 checkpoint's policy in the test environment before
/// saving it, so the test metrics are part of the checkpoint (and of a resumed run).
struct TestEvalStore<'a> {
    inner: &'a mut RunDir,
    setup: CollectSetup<'a>,
    seeds: &'a [u64],
    /// (iteration, APE, robustness) evaluated in this session.
    evaluated: Vec<(usize, f64, f64)>,
}

impl CheckpointStore for TestEvalStore<'_> {
    fn load(&mut self) -> Result<Option<Checkpoint>, LearnError> {
        self.inner.load()
    }

    fn save(&mut self, c: &Checkpoint) -> Result<(), LearnError> {
        let mut c = c.clone();
        if let Some(m) = c.metrics.last() {
            if m.test_ape_m.is_none() && !self.evaluated.iter().any(|e| e.0 == m.iteration) {
                let e = evaluate_student(&self.setup, self.setup.scenario, &c.weights, self.seeds)?;
                self.evaluated
                    .push((m.iteration, e.ape_mean_m, e.robustness));
            }
        }
        // the trainer's lines lack the test metrics of this session's iterations: every line
        // is rewritten with them
        fill(&mut c.metrics, &self.evaluated);
        self.inner.save(&c)
    }
}

/// Puts the (iteration, APE, robustness) of `evaluated` into the lines of `metrics`.
fn fill(metrics: &mut [IterationMetrics], evaluated: &[(usize, f64, f64)]) {
    for &(it, ape, rob) in evaluated {
        if let Some(m) = metrics.iter_mut().find(|m| m.iteration == it) {
            (m.test_ape_m, m.test_robustness) = (Some(ape), Some(rob));
        }
    }
}

/// The vehicle, training scenario and trajectory a training config names, resolved.
#[derive(Debug, Clone)]
pub struct TrainWorld {
    /// The vehicle.
    pub vehicle: Vehicle,
    /// The training environment.
    pub scenario: Scenario,
    /// The trajectory.
    pub trajectory: Trajectory,
}

impl TrainWorld {
    /// Resolves the names (or files) of `config`.
    pub fn new(config: &TrainConfig) -> Result<Self, EvalError> {
        Self::resolve(config, |_| "the training config".to_string())
    }

    /// [`TrainWorld::new`], a name that is neither built in nor a readable file reported as a
    /// bad field of `origin(field)`, where the field's value came from (a config file, a flag).
    pub fn resolve(
        config: &TrainConfig,
        origin: impl Fn(&str) -> String,
    ) -> Result<Self, EvalError> {
        // (a run's `config.toml` names a file relative to the directory it was trained in, as
        // runs made before session 29 do, or by its absolute path)
        let named = |field: &'static str| {
            let origin = &origin;
            move |e: ConfigError| e.named_by(&origin(field), field)
        };
        let vehicle = Vehicle::resolve(&config.vehicle).map_err(named("vehicle"))?;
        let scenario =
            Scenario::resolve_for(&config.scenario, &vehicle).map_err(named("scenario"))?;
        Ok(TrainWorld {
            vehicle,
            scenario,
            trajectory: Trajectory::resolve(&config.trajectory).map_err(named("trajectory"))?,
        })
    }

    /// What the demonstrations of `config` share.
    pub fn setup<'a>(&'a self, config: &'a TrainConfig) -> CollectSetup<'a> {
        CollectSetup {
            vehicle: &self.vehicle,
            expert: &config.expert,
            scenario: &self.scenario,
            trajectory: &self.trajectory,
        }
    }
}

/// Trains (or resumes) the run `run` with its `config`: Phase 1, then Phase 2 when `phase2`
/// and the policy has a latent. With `test = Some((scenario, seeds))` every Phase-1 iteration
/// is also evaluated on those realizations of `scenario` (`test_ape_m`, `test_robustness`).
/// The final weights are written to the run.
pub fn train(
    run: &mut RunDir,
    config: &TrainConfig,
    phase2: bool,
    test: Option<(&Scenario, &[u64])>,
    progress: &dyn Progress,
) -> Result<Trained, EvalError> {
    let world = TrainWorld::new(config)?;
    let setup = world.setup(config);
    let scenario = &world.scenario;
    let outcome = match test {
        Some((test_scenario, seeds)) => {
            let mut store = TestEvalStore {
                inner: run,
                setup: CollectSetup {
                    scenario: test_scenario,
                    ..setup
                },
                seeds,
                evaluated: Vec::new(),
            };
            let mut o = run_phase1(
                &setup,
                &config.phase1,
                config.seed,
                scenario,
                &mut store,
                progress,
            )?;
            fill(&mut o.metrics, &store.evaluated);
            o
        }
        None => run_phase1(&setup, &config.phase1, config.seed, scenario, run, progress)?,
    };
    let mut trained = Trained {
        weights: outcome.weights,
        phase1: outcome.metrics,
        phase2: Vec::new(),
    };
    if phase2 && trained.weights.mu.is_some() && config.phase2.iterations > 0 {
        // Phase 1's dataset, for the fine-tuning of pi on ẑ (`[phase2] finetune_iterations`)
        let phase1_data = if config.phase2.finetune_iterations > 0 {
            CheckpointStore::load(run)?.map(|c| c.data)
        } else {
            None
        };
        let o = run_phase2(
            &setup,
            &config.phase2,
            &trained.weights,
            phase1_data.as_ref(),
            config.seed,
            scenario,
            run,
            progress,
        )?;
        trained.weights = o.weights;
        trained.phase2 = o.metrics;
    }
    run.write_weights(&trained.weights)?;
    Ok(trained)
}

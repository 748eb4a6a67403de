//! Phase 1 (paper §IV-B, §V-A): pi and mu trained jointly from the RTMPC expert by DAgger, with
//! tube-guided data augmentation.
//!
//! Iteration 0 collects one demonstration with β = 1 (the expert flies); iterations
//! 1…`iterations` collect `demos_per_iteration` demonstrations each with β = 0 (the student
//! flies, the expert labels). After each iteration the aggregated dataset trains the networks
//! (Adam, MSE on the normalized rotor thrusts), the policy with the true z is evaluated on a few
//! fixed realizations of the training environment, and a checkpoint is written, so that a run
//! killed at any point resumes from the last finished iteration and ends with the same weights.
//!
//! | method | augmentation (tube samples per labelled step) |
//! |---|---|
//! | `dagger` | none |
//! | `sama-25`, `sama-50`, `sama-100` | 25, 50, 100 on every demonstration |
//! | `sama-100-ft` | 100 on the first demonstration, none after (DAgger fine-tuning) |
//! | `sa` | as `sama-100-ft`, and pi without z (no mu) |

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use rand::RngCore;
use sama_sim::process::seeded_rng;
use sama_sim::{Controller, Scenario, N_LATENT};
use serde::{Deserialize, Serialize};

use crate::collect::{collect_demos, evaluate, CollectSetup, Demo, EvalSummary};
use crate::data::Dataset;
use crate::features::{observation_scale_floor, RefFrame, N_ENV, N_OBS};
use crate::net::Trainer;
use crate::policy::PolicyController;
use crate::weights::{Architecture, Latent, Normalizer, PolicyWeights, WeightsError};

/// A Phase-1 training method (paper §V-A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// DAgger without augmentation.
    Dagger,
    /// Tube samples on every demonstration: 25, 50 or 100 per labelled step.
    Sama(usize),
    /// 100 tube samples on the first demonstration, DAgger after.
    SamaFt,
    /// As `SamaFt`, without the latent (no mu).
    Sa,
}

impl Method {
    /// Every method, in the paper's order.
    pub const ALL: [Method; 6] = [
        Method::Dagger,
        Method::Sama(25),
        Method::Sama(50),
        Method::Sama(100),
        Method::SamaFt,
        Method::Sa,
    ];

    /// Tube samples per labelled step in `iteration`.
    pub fn n_augment(&self, iteration: usize) -> usize {
        match self {
            Method::Dagger => 0,
            Method::Sama(n) => *n,
            Method::SamaFt | Method::Sa => {
                if iteration == 0 {
                    100
                } else {
                    0
                }
            }
        }
    }

    /// Whether pi takes z = mu(e).
    pub fn has_latent(&self) -> bool {
        *self != Method::Sa
    }

    /// [`Phase1Config::latent`] where the config leaves it out: `mass-force` for sama-100-ft
    /// (our default since session 37), `learned` for dagger and sama-N (the paper's) and for sa
    /// (which has none).
    pub fn default_latent(&self) -> Latent {
        if *self == Method::SamaFt {
            Latent::MassForce
        } else {
            Latent::Learned
        }
    }

    /// [`Phase1Config::plan_stages`] where the config leaves it out: [10, 20] (0.4 and 0.8 s
    /// ahead) for sama-100-ft (our default since session 37), none (the paper's method) for
    /// the others. SA is not given them: without z its labels at the plan's states contradict
    /// each other across e, and it trained worse with them (docs/learning.md, session 37).
    pub fn default_plan_stages(&self) -> &'static [usize] {
        if *self == Method::SamaFt {
            &[10, 20]
        } else {
            &[]
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Method::Dagger => write!(f, "dagger"),
            Method::Sama(n) => write!(f, "sama-{n}"),
            Method::SamaFt => write!(f, "sama-100-ft"),
            Method::Sa => write!(f, "sa"),
        }
    }
}

impl FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .iter()
            .find(|m| m.to_string() == s)
            .copied()
            .ok_or_else(|| {
                let names: Vec<String> = Method::ALL.iter().map(|m| m.to_string()).collect();
                format!("unknown method `{s}`: expected one of {}", names.join(", "))
            })
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Settings of Phase 1 (the `[phase1]` table of the training config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Phase1Config {
    /// The method.
    pub method: Method,
    /// DAgger iterations after the first demonstration (paper: 5).
    pub iterations: usize,
    /// Demonstrations per DAgger iteration (paper: 10).
    pub demos_per_iteration: usize,
    /// Epochs over the dataset after iteration 0.
    pub epochs_first: usize,
    /// Epochs over the aggregated dataset after each later iteration.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's learning rate (paper: 1e-3).
    pub learning_rate: f64,
    /// How the reference window enters the observation.
    #[serde(with = "crate::features::ref_frame_serde")]
    pub ref_frame: RefFrame,
    /// Realizations of the training environment the policy is evaluated on after each
    /// iteration.
    pub eval_episodes: usize,
    /// Hidden width of pi (paper: 256).
    pub pi_hidden: usize,
    /// Hidden width of mu (paper: 128).
    pub mu_hidden: usize,
    /// The observation normalization's smallest standard deviation per feature, as a fraction
    /// of the half-width of the state constraint set X (yaw: of π);
    /// [`observation_scale_floor`] gives the reason.
    pub obs_floor_fraction: f64,
    /// Counterfactual labels per labelled step (our addition; 0, the default, is the paper's):
    /// the expert's action at the visited state and reference for this many parameter vectors
    /// e′ drawn from the training ranges ([`crate::collect`]). Methods with a latent only (SA
    /// cannot tell e′ from e).
    pub relabels_per_label: usize,
    /// What z holds (our addition, session 33): `"learned"` is the paper's z = mu(e);
    /// `"mass-force"` puts e's normalized mass and external force in z's last four entries, and
    /// the `sama` controller computes ẑ's horizontal force from the history
    /// ([`sama_policy::Latent::MassForce`]). Methods with a latent only. None (left out of the
    /// file): the method's default ([`Method::default_latent`], [`Phase1Config::latent`]).
    #[serde(
        with = "crate::features::latent_serde",
        skip_serializing_if = "Option::is_none"
    )]
    pub latent: Option<Latent>,
    /// Plan-stage labels (our addition, session 36; empty is the paper's method): at every
    /// labelled step of every demonstration, the nominal states x̌_k* of the expert's fresh plan
    /// at these stages k (1…N, increasing; k·dt_plan ahead) are labelled too, each by a fresh
    /// expert at the reference window of t + k·dt_plan under the same e ([`crate::collect`]).
    /// None (left out of the file): the method's default ([`Method::default_plan_stages`],
    /// [`Phase1Config::plan_stages`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_stages: Option<Vec<usize>>,
    /// The rate the last iteration ends at (our addition, session 42; docs/learning.md): over
    /// the last iteration's Adam steps the learning rate falls on a half cosine from
    /// `learning_rate` to this ([`cosine_rate`]), so the final policy fits the aggregated
    /// dataset more closely. None (left out of the file) or `learning_rate` itself: the
    /// paper's constant rate, the default for every method.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_learning_rate: Option<f64>,
}

impl Default for Phase1Config {
    fn default() -> Self {
        Phase1Config {
            method: Method::SamaFt,
            iterations: 5,
            demos_per_iteration: 10,
            epochs_first: 100,
            epochs: 40,
            batch_size: 256,
            learning_rate: 1e-3,
            ref_frame: RefFrame::Heading,
            eval_episodes: 10,
            pi_hidden: 256,
            mu_hidden: 128,
            obs_floor_fraction: 0.1,
            relabels_per_label: 0,
            latent: None,
            plan_stages: None,
            final_learning_rate: None,
        }
    }
}

impl Phase1Config {
    /// What z holds: the config's, else the method's default.
    pub fn latent(&self) -> Latent {
        self.latent.unwrap_or_else(|| self.method.default_latent())
    }

    /// The plan stages: the config's, else the method's default.
    pub fn plan_stages(&self) -> &[usize] {
        self.plan_stages
            .as_deref()
            .unwrap_or_else(|| self.method.default_plan_stages())
    }

    /// The rate the last iteration ends at: the config's, else `learning_rate` (constant).
    pub fn final_learning_rate(&self) -> f64 {
        self.final_learning_rate.unwrap_or(self.learning_rate)
    }

    /// Every method default made explicit (what a run directory's `config.toml` records, so
    /// that it reads the same whatever the defaults of a later version).
    pub fn resolved(&self) -> Phase1Config {
        Phase1Config {
            latent: Some(self.latent()),
            plan_stages: Some(self.plan_stages().to_vec()),
            final_learning_rate: Some(self.final_learning_rate()),
            ..self.clone()
        }
    }

    /// Checks the rules of every field; `file` names the config in the error.
    pub fn validate(&self, file: &str) -> Result<(), sama_sim::ConfigError> {
        if self.iterations > 0 {
            // no DAgger iteration, no demonstration of one: any count is moot then
            check_positive(
                file,
                &[("phase1.demos_per_iteration", self.demos_per_iteration)],
            )?;
        }
        check_positive(
            file,
            &[
                ("phase1.epochs_first", self.epochs_first),
                ("phase1.batch_size", self.batch_size),
                ("phase1.eval_episodes", self.eval_episodes),
                ("phase1.pi_hidden", self.pi_hidden),
                ("phase1.mu_hidden", self.mu_hidden),
            ],
        )?;
        for (field, width) in [
            ("phase1.pi_hidden", self.pi_hidden),
            ("phase1.mu_hidden", self.mu_hidden),
        ] {
            if width > sama_policy::MAX_WIDTH {
                return Err(sama_sim::ConfigError::invalid(
                    file,
                    field,
                    format!(
                        "must be at most {} (the widest layer `sama-policy` computes), got {width}",
                        sama_policy::MAX_WIDTH
                    ),
                ));
            }
        }
        if self.latent() != Latent::Learned && !self.method.has_latent() {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase1.latent",
                format!(
                    "must be learned for method {} (it has no latent)",
                    self.method
                ),
            ));
        }
        if self.relabels_per_label > 0 && !self.method.has_latent() {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase1.relabels_per_label",
                format!(
                    "must be 0 for method {} (counterfactual labels vary e, which it does not read)",
                    self.method
                ),
            ));
        }
        let f = self.obs_floor_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase1.obs_floor_fraction",
                format!("must be in (0, 1], got {f}"),
            ));
        }
        check_learning_rate(file, "phase1.learning_rate", self.learning_rate)?;
        check_falling_rate(
            file,
            ("phase1.learning_rate", self.learning_rate),
            ("phase1.final_learning_rate", self.final_learning_rate()),
        )
    }

    /// The networks' widths for this config on a vehicle with `n_act` rotors.
    pub fn architecture(&self, n_act: usize) -> Architecture {
        Architecture {
            n_act,
            n_latent: if self.method.has_latent() {
                N_LATENT
            } else {
                0
            },
            pi_hidden: self.pi_hidden,
            mu_hidden: if self.method.has_latent() {
                self.mu_hidden
            } else {
                0
            },
        }
    }
}

/// Each `(field, value)` must be at least 1.
pub(crate) fn check_positive(
    file: &str,
    fields: &[(&str, usize)],
) -> Result<(), sama_sim::ConfigError> {
    match fields.iter().find(|(_, v)| *v == 0) {
        Some((field, _)) => Err(sama_sim::ConfigError::invalid(
            file,
            *field,
            "must be at least 1, got 0",
        )),
        None => Ok(()),
    }
}

/// A rate that falls from `start` to `end` (each a field and its value): `end` must be a
/// learning rate ([`check_learning_rate`]) of at most `start`.
pub(crate) fn check_falling_rate(
    file: &str,
    (start_field, start): (&str, f64),
    (end_field, end): (&str, f64),
) -> Result<(), sama_sim::ConfigError> {
    check_learning_rate(file, end_field, end)?;
    if end > start {
        return Err(sama_sim::ConfigError::invalid(
            file,
            end_field,
            format!(
                "the rate falls from {start_field} to this, so it must be at most that \
                 ({start}), got {end}"
            ),
        ));
    }
    Ok(())
}

/// A learning rate must be positive and finite.
pub(crate) fn check_learning_rate(
    file: &str,
    field: &str,
    lr: f64,
) -> Result<(), sama_sim::ConfigError> {
    if lr > 0.0 && lr.is_finite() {
        Ok(())
    } else {
        Err(sama_sim::ConfigError::invalid(
            file,
            field,
            format!("must be positive and finite, got {lr}"),
        ))
    }
}

/// One line of metrics.jsonl (DESIGN.md §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationMetrics {
    /// The method.
    pub method: String,
    /// 1 or 2.
    pub phase: u8,
    /// Iteration (0 = the first demonstration).
    pub iteration: usize,
    /// Demonstrations so far.
    pub demos: usize,
    /// Samples in the aggregated dataset.
    pub samples: usize,
    /// Training time so far (collection + training, evaluation excluded) [s].
    pub wall_s: f64,
    /// Mean training loss over the last epoch (MSE on normalized thrusts).
    pub loss: f64,
    /// The policy with the true z on the fixed evaluation realizations of `train`: APE [m].
    pub eval_ape_m: f64,
    /// … and robustness (fraction completed without constraint violations).
    pub eval_robustness: f64,
    /// Seconds spent collecting in this iteration.
    pub collect_s: f64,
    /// Seconds spent training in this iteration.
    pub train_s: f64,
    /// Labelled steps whose expert call fell back (no tube samples there).
    pub fallback_labels: usize,
    /// Phase 2: pooled R² of ẑ against z on the evaluation realizations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_r2: Option<f64>,
    /// APE on realizations of a second (test) environment, where a store adds it
    /// (`sama reproduce`, paper Fig. 4) [m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_ape_m: Option<f64>,
    /// … and robustness there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_robustness: Option<f64>,
    /// Phase 2's fine-tuning of pi on ẑ: the last epoch's mean batch loss (its iterations only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pi_loss: Option<f64>,
    /// Phase 2 with `[phase2] action_loss_weight` > 0: phi's action loss, unweighted, the mean
    /// over its minibatches that held labels (`loss` is phi's z loss alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_loss: Option<f64>,
}

/// The state after a finished iteration: everything a resumed run needs.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// The last finished iteration.
    pub iteration: usize,
    /// The policy after it.
    pub weights: PolicyWeights,
    /// Adam's state (burn's bytes).
    pub optimizer: Vec<u8>,
    /// The aggregated dataset.
    pub data: Dataset,
    /// Metrics of iterations 0…`iteration`.
    pub metrics: Vec<IterationMetrics>,
}

/// Where checkpoints go (the run directory; memory in tests).
pub trait CheckpointStore {
    /// The latest checkpoint, if any.
    fn load(&mut self) -> Result<Option<Checkpoint>, LearnError>;
    /// Saves `checkpoint` (atomically: a kill leaves the previous or this one).
    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), LearnError>;
}

/// Progress of a training run (the CLI draws bars; tests stay quiet).
pub trait Progress: Sync {
    /// A stage with `total` units starts.
    fn stage(&self, _name: &str, _total: u64) {}
    /// `n` units of the stage are done.
    fn advance(&self, _n: u64) {}
    /// The stage is over.
    fn finish(&self) {}
    /// An iteration finished (its metrics line).
    fn iteration(&self, _metrics: &IterationMetrics) {}
    /// Asked at safe points; true stops the run with [`LearnError::Interrupted`] (nothing of the
    /// unfinished iteration is saved, as after a kill).
    fn should_stop(&self) -> bool {
        false
    }
}

/// Progress that reports nothing.
pub struct Quiet;
impl Progress for Quiet {}

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A weights file is bad.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// A checkpoint or run file is bad or unreadable.
    #[error("{file}: {rule}")]
    File {
        /// The file.
        file: String,
        /// What is wrong.
        rule: String,
    },
    /// The policy cannot be flown.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// A config (a run's `config.toml`) breaks a rule; the message names the file and field.
    #[error(transparent)]
    Config(#[from] sama_sim::ConfigError),
    /// The run was stopped by [`Progress::should_stop`].
    #[error("training interrupted")]
    Interrupted,
}

/// What Phase 1 produced.
#[derive(Debug, Clone)]
pub struct Phase1Outcome {
    /// The final policy.
    pub weights: PolicyWeights,
    /// One line per iteration.
    pub metrics: Vec<IterationMetrics>,
    /// Samples in the final dataset.
    pub samples: usize,
}

/// Seed of demonstration `d` of `iteration` of the run with seed `seed` (distinct per demo).
pub fn demo_seed(seed: u64, iteration: usize, d: usize) -> u64 {
    let mut rng = seeded_rng(
        seed,
        0x6465_6d6f_0000 + ((iteration as u64) << 16) + d as u64,
    );
    rng.next_u64()
}

/// Seeds of the evaluation realizations (fixed: the same for every method and iteration).
pub fn eval_seeds(n: usize) -> Vec<u64> {
    (0..n as u64).map(|k| 1_000_000 + k).collect()
}

/// Seeds of the final evaluation of a run: realizations that no iteration was judged on.
pub fn final_eval_seeds(n: usize) -> Vec<u64> {
    (0..n as u64).map(|k| 1_001_000 + k).collect()
}

const INIT_STREAM: u64 = 0x696e_6974; // "init"
const SHUFFLE_STREAM: u64 = 0x7368_7566_0000_0000; // "shuf"

/// Shuffles `order` in place by Fisher–Yates with draws from stream `stream` of `seed` (our own
/// uniform draws: portable across rand versions).
pub(crate) fn shuffle(order: &mut [u32], seed: u64, stream: u64) {
    let mut rng = seeded_rng(seed, stream);
    for i in (1..order.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
}

/// Sample `i` of `data` as the networks train on it: its observation normalized into `o`
/// ([`N_OBS`]) and its label normalized into `a`.
pub(crate) fn normalized_sample(
    weights: &PolicyWeights,
    data: &Dataset,
    i: usize,
    o: &mut [f32],
    a: &mut [f32],
) {
    data.observation(i, weights.ref_frame, o);
    weights.obs_norm.apply_in_place(o);
    weights.act_norm.apply(data.action(i), a);
}

/// A checkpoint of `section` that has done `done` of what the config counts as `last` (both
/// iteration indices in Phase 1, both counts in Phase 2) can go on only if `done ≤ last`.
pub(crate) fn check_resume_iterations(
    done: usize,
    last: usize,
    section: &str,
) -> Result<(), LearnError> {
    if done > last {
        return Err(LearnError::File {
            file: format!("{section} checkpoint"),
            rule: format!(
                "{section}.iterations: the checkpoint has run past the config's last iteration \
                 ({done} against {last}); raise {section}.iterations or train afresh"
            ),
        });
    }
    Ok(())
}

/// Runs (or resumes) Phase 1. `eval_scenario` is where the per-iteration evaluation flies
/// (the training environment).
pub fn run_phase1(
    setup: &CollectSetup,
    cfg: &Phase1Config,
    seed: u64,
    eval_scenario: &Scenario,
    store: &mut dyn CheckpointStore,
    progress: &dyn Progress,
) -> Result<Phase1Outcome, LearnError> {
    let n_act = setup.vehicle.rotor_count();
    let method = cfg.method;
    let (mut weights, mut trainer, mut data, mut metrics, first) =
        match store.load()? {
            Some(cp) => {
                if cp.weights.method != method.to_string() {
                    let rule = format!(
                        "phase1.method: the checkpoint was trained with {}, the config asks for \
                     {method}",
                        cp.weights.method
                    );
                    return Err(LearnError::File {
                        file: "phase1 checkpoint".into(),
                        rule,
                    });
                }
                if cp.weights.latent != cfg.latent() {
                    let rule = format!(
                        "phase1.latent: the checkpoint was trained with {}, the config asks for {}",
                        cp.weights.latent.as_str(),
                        cfg.latent().as_str()
                    );
                    return Err(LearnError::File {
                        file: "phase1 checkpoint".into(),
                        rule,
                    });
                }
                check_resume_iterations(cp.iteration, cfg.iterations, "phase1")?;
                let trainer = Trainer::resume(&cp.weights, cfg.learning_rate, cp.optimizer)
                    .map_err(|rule| LearnError::File {
                        file: "checkpoint optimizer state".into(),
                        rule,
                    })?;
                (cp.weights, trainer, cp.data, cp.metrics, cp.iteration + 1)
            }
            None => {
                let mut rng = seeded_rng(seed, INIT_STREAM);
                let mut w = PolicyWeights::init(
                    &cfg.architecture(n_act),
                    cfg.ref_frame,
                    &method.to_string(),
                    &mut rng,
                );
                w.latent = cfg.latent();
                let t = Trainer::new(&w, cfg.learning_rate);
                (w, t, Dataset::new(n_act), Vec::new(), 0)
            }
        };
    let seeds = eval_seeds(cfg.eval_episodes);
    let n_relabel = cfg.relabels_per_label; // 0 without a latent (`validate`)
    for it in first..=cfg.iterations {
        let t0 = Instant::now();
        let demos: Vec<Demo> = if it == 0 {
            vec![Demo {
                seed: demo_seed(seed, 0, 0),
                expert_flies: true,
                n_augment: method.n_augment(0),
                n_relabel,
                plan_stages: cfg.plan_stages(),
            }]
        } else {
            (0..cfg.demos_per_iteration)
                .map(|d| Demo {
                    seed: demo_seed(seed, it, d),
                    expert_flies: false,
                    n_augment: method.n_augment(it),
                    n_relabel,
                    plan_stages: cfg.plan_stages(),
                })
                .collect()
        };
        progress.stage(
            &format!("iteration {it}: demonstrations"),
            demos.len() as u64,
        );
        let student = PolicyController::student(&weights)?;
        let results = collect_demos(setup, &demos, Some(&student), &|| progress.advance(1));
        progress.finish();
        let mut fallback_labels = 0;
        for r in &results {
            data.append(&r.data);
            fallback_labels += r.fallback_labels;
        }
        if it == 0 {
            // o: fitted on the first demonstration, with floors from X; e: the training
            // ranges mapped onto [−1, 1] (one demonstration sees few values of e); a: fitted
            let floor =
                observation_scale_floor(setup.vehicle.state_bounds(), cfg.obs_floor_fraction);
            weights.obs_norm = Normalizer::fit(&data.observations(cfg.ref_frame), N_OBS, &floor);
            weights.env_norm = Normalizer::from_ranges(&setup.vehicle.train_ranges().as_array());
            weights.act_norm = Normalizer::fit(data.actions(), n_act, &vec![0.0; n_act]);
        }
        let collect_s = t0.elapsed().as_secs_f64();
        if progress.should_stop() {
            return Err(LearnError::Interrupted);
        }
        let t1 = Instant::now();
        let epochs = if it == 0 {
            cfg.epochs_first
        } else {
            cfg.epochs
        };
        let loss = train_epochs(
            &mut trainer,
            &weights,
            &data,
            cfg,
            seed,
            it,
            epochs,
            progress,
        )?;
        trainer.write_into(&mut weights);
        let train_s = t1.elapsed().as_secs_f64();

        let eval = evaluate_student(setup, eval_scenario, &weights, &seeds)?;
        let before = metrics.last().map_or(0.0, |m: &IterationMetrics| m.wall_s);
        let m = IterationMetrics {
            method: method.to_string(),
            phase: 1,
            iteration: it,
            demos: metrics.last().map_or(0, |m: &IterationMetrics| m.demos) + demos.len(),
            samples: data.len(),
            wall_s: before + collect_s + train_s,
            loss,
            eval_ape_m: eval.ape_mean_m,
            eval_robustness: eval.robustness,
            collect_s,
            train_s,
            fallback_labels,
            latent_r2: None,
            test_ape_m: None,
            test_robustness: None,
            pi_loss: None,
            action_loss: None,
        };
        progress.iteration(&m);
        metrics.push(m);
        let optimizer = trainer.optimizer_bytes().map_err(|rule| LearnError::File {
            file: "checkpoint optimizer state".into(),
            rule,
        })?;
        store.save(&Checkpoint {
            iteration: it,
            weights: weights.clone(),
            optimizer,
            data: data.clone(),
            metrics: metrics.clone(),
        })?;
    }
    Ok(Phase1Outcome {
        samples: data.len(),
        weights,
        metrics,
    })
}

/// The policy `weights` with the true z flown on realizations `seeds` of `scenario` (the
/// per-iteration evaluation, and the final one of `sama train`).
pub fn evaluate_student(
    setup: &CollectSetup,
    scenario: &Scenario,
    weights: &PolicyWeights,
    seeds: &[u64],
) -> Result<EvalSummary, LearnError> {
    let policy = PolicyController::student(weights)?;
    let make = || -> Box<dyn Controller> { Box::new(policy.clone()) };
    Ok(evaluate(
        setup.vehicle,
        scenario,
        setup.trajectory,
        &make,
        seeds,
    ))
}

/// `epochs` passes over `data` in minibatches shuffled by (seed, iteration, epoch); the mean
/// loss of the last pass.
fn train_epochs(
    trainer: &mut Trainer,
    weights: &PolicyWeights,
    data: &Dataset,
    cfg: &Phase1Config,
    seed: u64,
    iteration: usize,
    epochs: usize,
    progress: &dyn Progress,
) -> Result<f64, LearnError> {
    let n_act = data.n_act;
    let with_env = weights.mu.is_some();
    let stage = format!("iteration {iteration}: training");
    let stream = SHUFFLE_STREAM + ((iteration as u64) << 20);
    // the last iteration's rate falls to `final_learning_rate` over its steps
    let (lr, end) = (cfg.learning_rate, cfg.final_learning_rate());
    let decay = iteration == cfg.iterations && end < lr;
    let steps = epochs * minibatch_rows(data.len(), cfg.batch_size).1;
    let mut k = 0;
    let loss = run_epochs(
        data.len(),
        cfg.batch_size,
        epochs,
        (seed, stream),
        &stage,
        progress,
        |chunk| {
            let rows = chunk.len();
            let mut obs = vec![0.0f32; rows * N_OBS];
            let mut env = vec![0.0f32; if with_env { rows * N_ENV } else { 0 }];
            let mut act = vec![0.0f32; rows * n_act];
            for (r, &i) in chunk.iter().enumerate() {
                let i = i as usize;
                normalized_sample(
                    weights,
                    data,
                    i,
                    &mut obs[r * N_OBS..(r + 1) * N_OBS],
                    &mut act[r * n_act..(r + 1) * n_act],
                );
                if with_env {
                    weights
                        .env_norm
                        .apply(data.environment(i), &mut env[r * N_ENV..(r + 1) * N_ENV]);
                }
            }
            if !with_env {
                env = vec![0.0; rows];
            }
            if decay {
                trainer.set_learning_rate(cosine_rate(lr, end, k, steps));
                k += 1;
            }
            trainer.step(obs, env, act, rows)
        },
    );
    trainer.set_learning_rate(lr);
    loss
}

/// The rate of step `k` of `steps` on a half cosine from `start` (step 0) towards `end` (the
/// step after the last): start (r + (1 − r) (1 + cos(π k / steps)) / 2), r = end / start.
pub(crate) fn cosine_rate(start: f64, end: f64, k: usize, steps: usize) -> f64 {
    let r = end / start;
    let c = 0.5 * (1.0 + (std::f64::consts::PI * k as f64 / steps.max(1) as f64).cos());
    start * (r + (1.0 - r) * c)
}

/// The rows of [`run_epochs`]' minibatches over `n` samples asked in `batch`s, and how many
/// minibatches make an epoch.
fn minibatch_rows(n: usize, batch: usize) -> (usize, usize) {
    let b = batch.min(n.max(1));
    (b, n.div_ceil(b))
}

/// `epochs` epochs of minibatches of `batch` over `n` samples: each epoch shuffles the indices
/// by (`seed`, `stream` + epoch) of `shuffle` and hands `step` one minibatch of them after
/// another, `step` returns its loss. Shown as stage `stage`, one tick per epoch, and stopped
/// between epochs when `progress` asks. Returns the last epoch's mean minibatch loss.
pub(crate) fn run_epochs(
    n: usize,
    batch: usize,
    epochs: usize,
    (seed, stream): (u64, u64),
    stage: &str,
    progress: &dyn Progress,
    mut step: impl FnMut(&[u32]) -> f64,
) -> Result<f64, LearnError> {
    let (b, _) = minibatch_rows(n, batch);
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut last = f64::NAN;
    progress.stage(stage, epochs as u64);
    for epoch in 0..epochs {
        shuffle(&mut order, seed, stream + epoch as u64);
        let (mut sum, mut batches) = (0.0, 0usize);
        for chunk in order.chunks(b) {
            sum += step(chunk);
            batches += 1;
        }
        last = sum / batches.max(1) as f64;
        progress.advance(1);
        if progress.should_stop() {
            progress.finish();
            return Err(LearnError::Interrupted);
        }
    }
    progress.finish();
    Ok(last)
}

/// A checkpoint store in memory (tests, and library users who keep nothing on disk).
#[derive(Debug, Clone, Default)]
pub struct MemoryStore {
    /// The latest checkpoint saved.
    pub latest: Option<Checkpoint>,
    /// The latest Phase-2 checkpoint saved.
    pub latest_phase2: Option<crate::phase2::Phase2Checkpoint>,
}

impl crate::phase2::Phase2Store for MemoryStore {
    fn load_phase2(&mut self) -> Result<Option<crate::phase2::Phase2Checkpoint>, LearnError> {
        Ok(self.latest_phase2.clone())
    }

    fn save_phase2(&mut self, c: &crate::phase2::Phase2Checkpoint) -> Result<(), LearnError> {
        self.latest_phase2 = Some(c.clone());
        Ok(())
    }
}

impl CheckpointStore for MemoryStore {
    fn load(&mut self) -> Result<Option<Checkpoint>, LearnError> {
        Ok(self.latest.clone())
    }

    fn save(&mut self, checkpoint: &Checkpoint) -> Result<(), LearnError> {
        self.latest = Some(checkpoint.clone());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::cosine_rate;

    /// The half cosine starts at the rate, falls every step, and ends one step short of `end`.
    #[test]
    fn the_cosine_rate_falls_from_start_to_end() {
        let (start, end, steps) = (1e-3, 1e-5, 400);
        assert_eq!(cosine_rate(start, end, 0, steps), start);
        let rates: Vec<f64> = (0..=steps)
            .map(|k| cosine_rate(start, end, k, steps))
            .collect();
        assert!(rates.windows(2).all(|w| w[1] < w[0]));
        assert!((rates[steps] - end).abs() < 1e-15, "{}", rates[steps]);
        assert!((rates[steps / 2] - (start + end) / 2.0).abs() < 1e-15);
        // equal ends: the constant rate
        assert!((0..steps).all(|k| cosine_rate(start, start, k, steps) == start));
    }
}

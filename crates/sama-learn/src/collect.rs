//! Demonstrations (paper §IV-B, §V-A Phase 1) and the evaluation of a policy.
//!
//! One demonstration is a 10 s episode in the training environment. At 20 Hz (every 25th
//! control step) the expert labels the visited state; with β = 1 the expert also flies, with
//! β = 0 the student flies (DAgger). With tube-guided augmentation each labelled step also adds
//! N_samples states x⁺ drawn uniformly from x̌₀* ⊕ Z, labelled u⁺ = ǔ₀* + K (x⁺ − x̌₀*) (eq. 2)
//! and mapped to rotor thrusts with the true allocation.
//!
//! With counterfactual labels (our addition, `[phase1] relabels_per_label`) each labelled step
//! also adds the expert's action at the same state and reference for other parameter vectors
//! e′ drawn from the training ranges: pi then sees every visited state with latents that the
//! closed loop does not pair with it (a large force at a tilt that the trajectory, not the
//! force, asked for; docs/learning.md).
//!
//! With plan-stage labels (our addition, `[phase1] plan_stages`) each labelled step also adds
//! the nominal states x̌_k* of the expert's fresh plan at the stages k given, each labelled by a
//! fresh expert at that state, with the reference window of t + k·dt_plan and the same e. The
//! plan holds e constant, so x̌_k* is where the vehicle would settle under e: states that the
//! closed loop in `train`, where some entry of e switches every 0.15 s, rarely reaches
//! (docs/learning.md, session 36).
//!
//! Demonstrations run in parallel (rayon); each has its own seeds, so the parallel result
//! equals the serial one.

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sama_control::{Expert, RtmpcConfig};
use sama_sim::process::{seeded_rng, uniform};
use sama_sim::{
    run_episode, Access, Controller, ControllerStats, EnvParams, Environment, EpisodeConfig,
    EpisodeEnd, EpisodeSummary, Observation, RotorThrusts, Scenario, State, Trajectory, Vehicle,
    N_PARAMS,
};

use crate::data::Dataset;
use crate::policy::PolicyController;

/// Expert labels per second (paper: 20 Hz, 200 per 10 s demonstration).
pub const LABEL_HZ: f64 = 20.0;

/// Control steps from one label to the next ([`LABEL_HZ`] at the 2 ms step: 25).
pub(crate) fn label_every() -> usize {
    (1.0 / (LABEL_HZ * sama_sim::DT_S)).round() as usize
}

/// What every demonstration of a run shares.
#[derive(Debug, Clone, Copy)]
pub struct CollectSetup<'a> {
    /// The vehicle.
    pub vehicle: &'a Vehicle,
    /// The expert's configuration.
    pub expert: &'a RtmpcConfig,
    /// The environment demonstrations are collected in (`train`).
    pub scenario: &'a Scenario,
    /// The trajectory.
    pub trajectory: &'a Trajectory,
}

/// One demonstration to collect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Demo<'a> {
    /// Seed of its environment realization and of its tube samples.
    pub seed: u64,
    /// β = 1 (the expert flies) or β = 0 (the student flies).
    pub expert_flies: bool,
    /// Tube samples per labelled step (0: no augmentation).
    pub n_augment: usize,
    /// Counterfactual labels per labelled step: the expert at the same state and reference
    /// with e′ drawn from the scenario's base ranges (0: none).
    pub n_relabel: usize,
    /// Stages k of the expert's fresh plan whose nominal states x̌_k* are labelled too, by a
    /// fresh expert at t + k·dt_plan under the same e (empty: none).
    pub plan_stages: &'a [usize],
}

/// What a demonstration gave.
#[derive(Debug, Clone)]
pub struct DemoResult {
    /// Its samples.
    pub data: Dataset,
    /// The episode flown.
    pub summary: EpisodeSummary,
    /// Labelled steps.
    pub labels: usize,
    /// Labelled steps whose expert call fell back (no fresh tube, so no augmentation there),
    /// and counterfactual and plan-stage labels left out because their expert call fell back.
    pub fallback_labels: usize,
}

/// The labelling controller: flies the expert or the student and records the expert's labels.
/// It is privileged because the expert is; the student sees e only if it is privileged itself.
struct Labeler<'a> {
    expert: Expert,
    student: Option<PolicyController>,
    label_every: usize,
    step: usize,
    n_augment: usize,
    rng: ChaCha8Rng,
    data: Dataset,
    labels: usize,
    fallback_labels: usize,
    vehicle: Vehicle,
    relabel: Option<Relabeler>,
    plan: Option<PlanLabeler<'a>>,
}

/// The expert asked at the nominal states of its own fresh plan.
struct PlanLabeler<'a> {
    stages: &'a [usize],
    /// A fresh expert per label, as for the counterfactual labels.
    expert: Expert,
    trajectory: &'a Trajectory,
    dt_plan_s: f64,
}

/// Pushes the label of a fresh `expert` at `obs` (reset first: the solve at that state,
/// reference and e alone) with its own context; false if that solve fell back (nothing pushed).
fn push_fresh_label(
    expert: &mut Expert,
    obs: &Observation,
    vehicle: &Vehicle,
    data: &mut Dataset,
) -> bool {
    expert.reset();
    let a = expert.act(obs);
    if expert.core().fresh_tube().is_none() {
        return false;
    }
    data.push_context(obs.reference, obs.privileged.expect("a label needs e"));
    data.push_sample(obs.state, &vehicle.clip(a));
    true
}

/// The expert asked at a labelled state under other parameter vectors.
struct Relabeler {
    per_label: usize,
    /// Its own expert, reset before each call: a label is the solve at (x, reference, e′)
    /// alone, as a fresh expert makes it.
    expert: Expert,
    /// [low, high] of each entry of e.
    ranges: [[f64; 2]; N_PARAMS],
    rng: ChaCha8Rng,
}

impl Relabeler {
    /// An e′ from the ranges, each entry uniform.
    fn draw(&mut self) -> EnvParams {
        let r = &self.ranges;
        EnvParams::from_array(std::array::from_fn(|i| {
            uniform(&mut self.rng, r[i][0], r[i][1])
        }))
    }
}

impl Controller for Labeler<'_> {
    fn name(&self) -> &str {
        "dagger-labeler"
    }

    fn access(&self) -> Access {
        Access::Privileged
    }

    fn reset(&mut self) {
        self.expert.reset();
        if let Some(s) = &mut self.student {
            s.reset();
        }
        self.step = 0;
    }

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let labelled = self.step % self.label_every == 0;
        self.step += 1;
        let expert_action = (self.student.is_none() || labelled).then(|| self.expert.act(obs));
        if labelled {
            let e = obs.privileged.expect("the labeler is privileged");
            let a = self
                .vehicle
                .clip(expert_action.expect("computed when labelled"));
            self.data.push_context(obs.reference, e);
            self.data.push_sample(obs.state, &a);
            self.labels += 1;
            if self.n_augment > 0 {
                let rng = &mut self.rng;
                let uniform_in = |z: &State| State::from_fn(|j, _| uniform(rng, -z[j], z[j]));
                match self.expert.tube_labels(e, self.n_augment, uniform_in) {
                    Some(samples) => {
                        for (x, a) in samples {
                            self.data.push_sample(&x, &self.vehicle.clip(a));
                        }
                    }
                    None => self.fallback_labels += 1,
                }
            }
            if let (Some(pl), Some(tube)) = (&mut self.plan, self.expert.core().fresh_tube()) {
                for &k in pl.stages {
                    let Some(x) = tube.plan_state(k) else {
                        continue;
                    };
                    let t = obs.t + k as f64 * pl.dt_plan_s;
                    let window = pl.trajectory.window(t);
                    let o = Observation {
                        t,
                        state: &x,
                        reference: &window,
                        privileged: Some(e),
                    };
                    if !push_fresh_label(&mut pl.expert, &o, &self.vehicle, &mut self.data) {
                        self.fallback_labels += 1;
                    }
                }
            }
            if let Some(r) = &mut self.relabel {
                for _ in 0..r.per_label {
                    let e2 = r.draw();
                    let o = Observation {
                        privileged: Some(&e2),
                        ..*obs
                    };
                    if !push_fresh_label(&mut r.expert, &o, &self.vehicle, &mut self.data) {
                        self.fallback_labels += 1;
                    }
                }
            }
        }
        match &mut self.student {
            None => expert_action.expect("the expert flies"),
            Some(s) => {
                let privileged = match s.access() {
                    Access::Privileged => obs.privileged,
                    Access::Observed => None,
                };
                let o = Observation { privileged, ..*obs };
                s.act(&o)
            }
        }
    }

    fn stats(&self) -> ControllerStats {
        self.expert.stats()
    }
}

/// Collects one demonstration; `student` flies when `demo.expert_flies` is false.
pub fn collect_demo(
    setup: &CollectSetup,
    demo: &Demo,
    student: Option<&PolicyController>,
) -> DemoResult {
    let vehicle = setup.vehicle;
    let mut env = Environment::new(setup.scenario, vehicle, demo.seed);
    let student = if demo.expert_flies {
        None
    } else {
        student.cloned()
    };
    let mut labeler = Labeler {
        expert: Expert::new(vehicle, setup.expert),
        student,
        label_every: label_every(),
        step: 0,
        n_augment: demo.n_augment,
        rng: seeded_rng(demo.seed, 0x7475_6265), // "tube"
        data: Dataset::new(vehicle.rotor_count()),
        labels: 0,
        fallback_labels: 0,
        vehicle: vehicle.clone(),
        relabel: (demo.n_relabel > 0).then(|| Relabeler {
            per_label: demo.n_relabel,
            expert: Expert::new(vehicle, setup.expert),
            ranges: setup.scenario.base_ranges(vehicle).as_array(),
            rng: seeded_rng(demo.seed, 0x7265_6c62), // "relb"
        }),
        plan: (!demo.plan_stages.is_empty()).then(|| PlanLabeler {
            stages: demo.plan_stages,
            expert: Expert::new(vehicle, setup.expert),
            trajectory: setup.trajectory,
            dt_plan_s: setup.expert.dt_plan_s,
        }),
    };
    let config = EpisodeConfig {
        record: false,
        ..Default::default()
    };
    let episode = run_episode(vehicle, &mut env, setup.trajectory, &mut labeler, &config);
    DemoResult {
        data: labeler.data,
        summary: episode.summary,
        labels: labeler.labels,
        fallback_labels: labeler.fallback_labels,
    }
}

/// Collects `demos` in parallel, results in the order given (equal to a serial run).
pub fn collect_demos(
    setup: &CollectSetup,
    demos: &[Demo],
    student: Option<&PolicyController>,
    on_done: &(dyn Fn() + Sync),
) -> Vec<DemoResult> {
    demos
        .par_iter()
        .map(|d| {
            let r = collect_demo(setup, d, student);
            on_done();
            r
        })
        .collect()
}

/// APE and robustness of a controller over seeded episodes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalSummary {
    /// Episodes flown.
    pub episodes: usize,
    /// Mean over episodes of the episode APE [m].
    pub ape_mean_m: f64,
    /// Standard deviation over episodes of the episode APE [m].
    pub ape_std_m: f64,
    /// Fraction of episodes that completed without leaving the state constraint set.
    pub robustness: f64,
    /// Episodes that completed (constraint violations or not).
    pub completed: usize,
}

impl EvalSummary {
    /// The summary of episode results.
    pub fn from_episodes(summaries: &[EpisodeSummary]) -> Self {
        let n = summaries.len().max(1) as f64;
        let mean = summaries.iter().map(|s| s.ape_m).sum::<f64>() / n;
        let var = summaries
            .iter()
            .map(|s| (s.ape_m - mean).powi(2))
            .sum::<f64>()
            / n;
        let robust = summaries.iter().filter(|s| s.is_robust()).count();
        EvalSummary {
            episodes: summaries.len(),
            ape_mean_m: mean,
            ape_std_m: var.sqrt(),
            robustness: robust as f64 / n,
            completed: summaries
                .iter()
                .filter(|s| s.end == EpisodeEnd::Completed)
                .count(),
        }
    }

    /// Episodes that diverged (did not complete). The APE of each is the mean over the steps
    /// it flew, so a mean over episodes that holds them understates their error.
    pub fn diverged(&self) -> usize {
        self.episodes.saturating_sub(self.completed)
    }

    /// `", K of N diverged (APE over the steps flown)"` when any episode diverged, else empty:
    /// what a line of APEs says beside the mean (`sama eval`, `sama train`'s final evaluation).
    pub fn diverged_note(&self) -> String {
        match self.diverged() {
            0 => String::new(),
            k => format!(
                ", {k} of {} diverged (APE over the steps flown)",
                self.episodes
            ),
        }
    }
}

/// Flies a fresh controller from `make` in realizations `seeds` of `scenario`, in parallel.
pub fn evaluate(
    vehicle: &Vehicle,
    scenario: &Scenario,
    trajectory: &Trajectory,
    make: &(dyn Fn() -> Box<dyn Controller> + Sync),
    seeds: &[u64],
) -> EvalSummary {
    EvalSummary::from_episodes(&evaluate_episodes(
        vehicle, scenario, trajectory, make, seeds,
    ))
}

/// [`evaluate`]'s episodes, one summary per seed in the order of `seeds`.
pub fn evaluate_episodes(
    vehicle: &Vehicle,
    scenario: &Scenario,
    trajectory: &Trajectory,
    make: &(dyn Fn() -> Box<dyn Controller> + Sync),
    seeds: &[u64],
) -> Vec<EpisodeSummary> {
    let config = EpisodeConfig {
        record: false,
        ..Default::default()
    };
    seeds
        .par_iter()
        .map(|s| {
            let mut env = Environment::new(scenario, vehicle, *s);
            let mut c = make();
            run_episode(vehicle, &mut env, trajectory, c.as_mut(), &config).summary
        })
        .collect()
}

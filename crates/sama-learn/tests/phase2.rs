//! Phase 2 at a small size: the recorder flies exactly what `sama` flies, parallel rollouts
//! equal serial ones, pi and mu stay frozen, and a run stopped mid-iteration and resumed (also
//! through the bytes of its rollout files) ends with the same phi as one that was not, with
//! either loss.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

mod common;

use common::{world, World};
use sama_learn::finetune::Labels;
use sama_learn::net::{PhiTrainer, PHI_SPAN};
use sama_learn::phase1::{
    run_phase1, IterationMetrics, MemoryStore, Method, Phase1Config, Progress, Quiet,
};
use sama_learn::phase2::{
    rollout, rollouts, run_phase2, FinetuneOptimizer, Phase2Config, Phase2Loss, Record, Rollouts,
    Sensitivity,
};
use sama_learn::weights::PolicyWeights;
use sama_learn::SamaController;
use sama_sim::{run_episode, Environment, EpisodeConfig};

/// A small Phase-1 policy and its dataset.
fn base_and_data(w: &World) -> (PolicyWeights, sama_learn::data::Dataset) {
    let cfg = Phase1Config {
        method: Method::SamaFt,
        iterations: 0,
        epochs_first: 3,
        eval_episodes: 1,
        pi_hidden: 32,
        mu_hidden: 16,
        ..Phase1Config::default()
    };
    let mut store = MemoryStore::default();
    let weights = run_phase1(&w.setup(), &cfg, 3, &w.scenario, &mut store, &Quiet)
        .unwrap()
        .weights;
    (weights, store.latest.unwrap().data)
}

fn base(w: &World) -> PolicyWeights {
    base_and_data(w).0
}

/// The paper's Phase 2 (pi frozen) at a small size.
fn small() -> Phase2Config {
    Phase2Config {
        iterations: 3,
        finetune_iterations: 0,
        rollouts_per_iteration: 2,
        updates_per_iteration: 4,
        chunks_per_batch: 2,
        windows_per_chunk: 16,
        eval_episodes: 1,
        ..Phase2Config::default()
    }
}

#[test]
fn rollouts_fly_sama_and_parallel_equals_serial() {
    let w = world();
    let setup = w.setup();
    let mut weights = base(&w);
    weights.phi = Some(sama_learn::weights::PhiWeights::init(
        18,
        8,
        None,
        &mut sama_sim::process::seeded_rng(1, 2),
    ));
    let bytes: Arc<[u8]> = weights.to_safetensors().into();
    let seeds = [11u64, 12, 13];
    let par = rollouts(
        &setup,
        &w.scenario,
        &bytes,
        &seeds,
        Record::default(),
        &|| {},
    )
    .unwrap();
    for (s, p) in seeds.iter().zip(&par) {
        let one = rollout(&setup, &w.scenario, &bytes, *s, Record::default()).unwrap();
        assert_eq!(one.data, p.data);
        assert_eq!(one.z_hat, p.z_hat);
        assert_eq!(one.summary, p.summary);
        assert_eq!(one.data.steps(), one.summary.steps);
        // the deployable controller alone (it never sees e) flies the same episode
        let mut sama = SamaController::new(bytes.clone(), "w")
            .unwrap()
            .with_thrust_limits(w.vehicle.thrust_limits());
        let mut env = Environment::new(&w.scenario, &w.vehicle, *s);
        let cfg = EpisodeConfig {
            record: false,
            ..Default::default()
        };
        let alone = run_episode(&w.vehicle, &mut env, &w.trajectory, &mut sama, &cfg);
        assert_eq!(alone.summary, one.summary);
        // and the rollout file round trip keeps every bit
        assert_eq!(
            Rollouts::from_bytes(&one.data.to_bytes()).unwrap(),
            one.data
        );
    }
    assert!(Rollouts::from_bytes(b"SAMARO01 truncated").is_err());
}

/// Stops the run once training of iteration `stop_iteration` has taken a step.
struct StopMidway {
    stop_iteration: usize,
    steps_seen: AtomicUsize,
    iterations: AtomicUsize,
}

impl Progress for StopMidway {
    fn stage(&self, _name: &str, _total: u64) {
        self.steps_seen.store(0, Ordering::SeqCst);
    }
    fn advance(&self, _n: u64) {
        self.steps_seen.fetch_add(1, Ordering::SeqCst);
    }
    fn iteration(&self, _m: &IterationMetrics) {
        self.iterations.fetch_add(1, Ordering::SeqCst);
    }
    fn should_stop(&self) -> bool {
        self.iterations.load(Ordering::SeqCst) == self.stop_iteration
            && self.steps_seen.load(Ordering::SeqCst) > 2
    }
}

/// Counts the stages a run starts.
#[derive(Default)]
struct Stages(AtomicUsize);

impl Progress for Stages {
    fn stage(&self, _name: &str, _total: u64) {
        self.0.fetch_add(1, Ordering::SeqCst);
    }
}

fn stop_in(iteration: usize) -> StopMidway {
    StopMidway {
        stop_iteration: iteration,
        steps_seen: AtomicUsize::new(0),
        iterations: AtomicUsize::new(0),
    }
}

/// Phase 2 of `cfg` (seed 5) on `base` with `store` (the paper's: no Phase-1 data).
fn phase2(
    setup: &sama_learn::CollectSetup,
    cfg: &Phase2Config,
    base: &PolicyWeights,
    scenario: &sama_sim::Scenario,
    store: &mut MemoryStore,
    progress: &dyn Progress,
) -> Result<sama_learn::phase2::Phase2Outcome, sama_learn::LearnError> {
    run_phase2(setup, cfg, base, None, 5, scenario, store, progress)
}

/// Phase 2 of `cfg` (seed 5) on `base` with Phase 1's dataset `data` (for the fine-tuning).
fn phase2_with_data(
    setup: &sama_learn::CollectSetup,
    cfg: &Phase2Config,
    (base, data): (&PolicyWeights, &sama_learn::data::Dataset),
    scenario: &sama_sim::Scenario,
    store: &mut MemoryStore,
    progress: &dyn Progress,
) -> Result<sama_learn::phase2::Phase2Outcome, sama_learn::LearnError> {
    run_phase2(setup, cfg, base, Some(data), 5, scenario, store, progress)
}

/// Phase 2 of `cfg` (seed 5) on `base`, uninterrupted.
fn uninterrupted(
    w: &World,
    cfg: &Phase2Config,
    base: &PolicyWeights,
) -> sama_learn::phase2::Phase2Outcome {
    let mut store = MemoryStore::default();
    phase2(&w.setup(), cfg, base, &w.scenario, &mut store, &Quiet).unwrap()
}

#[test]
fn phase2_resumes_to_the_same_phi_and_keeps_pi_and_mu() {
    let w = world();
    let setup = w.setup();
    let base = base(&w);
    let cfg = small();
    let straight = uninterrupted(&w, &cfg, &base);
    assert_eq!(straight.metrics.len(), 3);
    assert_eq!(straight.weights.pi, base.pi);
    assert_eq!(straight.weights.mu, base.mu);
    assert!(straight.weights.phi.is_some());
    assert!(straight
        .metrics
        .iter()
        .all(|m| m.phase == 2 && m.loss.is_finite()));
    assert_eq!(straight.metrics[2].demos, 6);

    // no iteration, no phi
    let none = Phase2Config {
        iterations: 0,
        ..small()
    };
    let skipped = uninterrupted(&w, &none, &base);
    assert!(skipped.weights.phi.is_none() && skipped.metrics.is_empty());

    let mut store = MemoryStore::default();
    let stop = stop_in(1);
    let err = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &stop).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    let cp = store.latest_phase2.as_mut().unwrap();
    assert_eq!(cp.iteration, 0, "only iteration 0 was saved");
    // as a run directory stores it: the rollouts through their bytes
    cp.data = Rollouts::from_bytes(&cp.data.to_bytes()).unwrap();
    // a config whose phi reads other rows than the checkpoint's is refused, and names the field
    let other = Phase2Config {
        phi_input: match cfg.phi_input {
            sama_policy::PhiInput::Pairs => sama_policy::PhiInput::PairsForce,
            sama_policy::PhiInput::PairsForce
            | sama_policy::PhiInput::PairsForceAlpha
            | sama_policy::PhiInput::PairsSplitForceAlpha => sama_policy::PhiInput::Pairs,
        },
        ..small()
    };
    let err = phase2(&setup, &other, &base, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("phi_input"), "{err}");
    let resumed = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed phi differs"
    );
    for (a, b) in resumed.metrics.iter().zip(&straight.metrics) {
        assert_eq!(
            (a.loss, a.samples, a.eval_ape_m),
            (b.loss, b.samples, b.eval_ape_m)
        );
    }
    // the checkpoint now holds 3 iterations: a config of 2 would silently return 3
    let fewer = Phase2Config {
        iterations: 2,
        ..small()
    };
    let err = phase2(&setup, &fewer, &base, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("phase2.iterations"), "{err}");
}

#[test]
fn pi_sensitivity_loss_has_a_metric_and_is_not_the_mse() {
    let w = world();
    let setup = w.setup();
    let base = base(&w);
    let cfg = small();
    assert_eq!(cfg.loss, Phase2Loss::PiSensitivity, "the default");
    let mse_cfg = Phase2Config {
        loss: Phase2Loss::Mse,
        ..small()
    };
    let straight = uninterrupted(&w, &cfg, &base);
    let mse = uninterrupted(&w, &mse_cfg, &base);
    assert!(
        straight.weights.phi != mse.weights.phi,
        "the loss changed nothing"
    );

    let mut store = MemoryStore::default();
    let stop = stop_in(1);
    let err = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &stop).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    // M = ½ (I + M̂), M̂ = E[Jᵀ J] scaled to trace 8: symmetric, positive definite with a
    // diagonal ≥ ½, trace 8, not the identity
    let m = store
        .latest_phase2
        .as_ref()
        .unwrap()
        .metric
        .clone()
        .unwrap();
    assert_eq!(m.len(), 64);
    let trace: f32 = (0..8).map(|j| m[9 * j]).sum();
    assert!((trace - 8.0).abs() < 1e-4, "trace {trace}");
    for j in 0..8 {
        assert!(m[9 * j] >= 0.5 - 1e-6, "M[{j}, {j}] = {}", m[9 * j]);
        for k in 0..8 {
            assert!((m[8 * j + k] - m[8 * k + j]).abs() < 1e-5);
        }
        // every principal 2 × 2 minor is ≥ 0 (a Gram matrix's are)
        for k in 0..8 {
            let minor = m[9 * j] * m[9 * k] - m[8 * j + k] * m[8 * k + j];
            assert!(minor >= -1e-4, "minor ({j}, {k}) = {minor}");
        }
    }
    assert!((0..64).any(|i| i % 9 != 0 && m[i].abs() > 1e-3));
    // the MSE's config on this checkpoint is refused and names the field
    let err = phase2(&setup, &mse_cfg, &base, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("loss"), "{err}");
    let resumed = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed phi differs"
    );
    // a policy that does not depend on z where it flew gives the MSE back
    assert_eq!(
        Sensitivity::metric(std::iter::empty()),
        (0..64)
            .map(|i| if i % 9 == 0 { 1.0 } else { 0.0 })
            .collect::<Vec<f32>>()
    );
}

#[test]
fn the_skip_path_is_trained_resumes_to_the_same_weights_and_is_refused_elsewhere() {
    let w = world();
    let setup = w.setup();
    let base = base(&w);
    let cfg = Phase2Config {
        phi_skip: true,
        ..small()
    };
    let straight = uninterrupted(&w, &cfg, &base);
    let phi = straight.weights.phi.as_ref().expect("phi");
    // zero at init, moved by training; flown (the file reads back with it)
    let skip = phi.skip.as_ref().expect("skip");
    assert_eq!(skip.at, 12 + 6);
    assert!(skip.map.weight.iter().any(|v| *v != 0.0), "{skip:?}");
    let policy = sama_policy::Policy::from_bytes(straight.weights.to_safetensors()).unwrap();
    assert!(policy.has_phi_skip());
    let without = Phase2Config {
        phi_skip: false,
        ..small()
    };
    let plain = uninterrupted(&w, &without, &base);
    assert!(plain.weights.phi.as_ref().expect("phi").skip.is_none());
    assert_ne!(plain.metrics[1].loss, straight.metrics[1].loss);

    let mut store = MemoryStore::default();
    let err = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &stop_in(1)).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    // the checkpoint's phi has the path: a config without it is refused, and named
    let err = phase2(&setup, &without, &base, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("phi_skip"), "{err}");
    let resumed = phase2(&setup, &cfg, &base, &w.scenario, &mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed phi differs"
    );

    // the path reads the residual force: rows without it are a config error
    let pairs = Phase2Config {
        phi_input: sama_policy::PhiInput::Pairs,
        ..cfg.clone()
    };
    let err = pairs.validate("c.toml").unwrap_err().to_string();
    assert!(
        err.contains("c.toml") && err.contains("phase2.phi_skip") && err.contains("phi_input"),
        "{err}"
    );
}

#[test]
fn metric_loss_is_the_mse_weighted_by_m() {
    let w = sama_learn::weights::PhiWeights::init(
        18,
        8,
        None,
        &mut sama_sim::process::seeded_rng(4, 4),
    );
    let (n, b, d) = (2, 4, 18);
    let rows: Vec<f32> = (0..n * (b + PHI_SPAN - 1) * d)
        .map(|i| ((i * 37 % 101) as f32 / 101.0) - 0.5)
        .collect();
    let z: Vec<f32> = (0..n * b * 8).map(|i| (i % 7) as f32 * 0.3 - 1.0).collect();
    let loss = |m: Option<Vec<f32>>| {
        let mut t = PhiTrainer::new(&w, 1e-3, None).unwrap();
        if let Some(m) = m {
            t.set_metric(&m, 8);
        }
        t.step(rows.clone(), n, d, z.clone(), None).z
    };
    let eye = |s: f32| (0..64).map(|i| if i % 9 == 0 { s } else { 0.0 }).collect();
    let mse = loss(None);
    assert!((loss(Some(eye(1.0))) - mse).abs() < 1e-6 * mse);
    assert!((loss(Some(eye(3.0))) - 3.0 * mse).abs() < 1e-5 * mse);
    // M that weighs only the first latent by 8: the mean of (ẑ₁ − z₁)² over the windows
    let device = sama_learn::net::training_device();
    let net = sama_learn::net::PhiNet::from_weights(&w, &device);
    let x = burn::tensor::Tensor::<3>::from_data(
        burn::tensor::TensorData::new(rows.clone(), [n, b + PHI_SPAN - 1, d]),
        &device,
    );
    let z_hat: Vec<f32> = net
        .forward_chunks(x)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let want = (0..n * b)
        .map(|i| ((z_hat[8 * i] - z[8 * i]) as f64).powi(2))
        .sum::<f64>()
        / (n * b) as f64;
    let mut first = vec![0.0; 64];
    first[0] = 8.0;
    let got = loss(Some(first));
    assert!((got - want).abs() < 1e-5 * want, "{got} against {want}");
}

/// `finetune_iterations` > 0: the last iterations fine-tune pi on ẑ with the expert's labels
/// (mu untouched, phi as without it in the iterations before), need Phase 1's dataset, and a
/// run stopped after a fine-tuning iteration resumes to the same weights.
#[test]
fn finetuning_pi_on_z_hat_changes_pi_only_and_resumes_to_the_same_weights() {
    let w = world();
    let setup = w.setup();
    let (base, data) = base_and_data(&w);
    let cfg = Phase2Config {
        finetune_iterations: 2,
        finetune_epochs: 2,
        ..small()
    };
    let run = |store: &mut MemoryStore, progress: &dyn Progress| {
        phase2_with_data(&setup, &cfg, (&base, &data), &w.scenario, store, progress)
    };
    let straight = run(&mut MemoryStore::default(), &Quiet).unwrap();
    assert_ne!(straight.weights.pi, base.pi, "pi was not fine-tuned");
    assert_eq!(straight.weights.mu, base.mu);
    let pi_loss: Vec<Option<f64>> = straight.metrics.iter().map(|m| m.pi_loss).collect();
    assert!(
        pi_loss[0].is_none(),
        "iteration 0 flies the true z: {pi_loss:?}"
    );
    assert!(
        pi_loss[1..].iter().all(|l| l.is_some_and(f64::is_finite)),
        "{pi_loss:?}"
    );
    // phi's first iteration is that of the paper's Phase 2
    let plain = uninterrupted(
        &w,
        &Phase2Config {
            iterations: 1,
            ..small()
        },
        &base,
    );
    assert_eq!(straight.metrics[0].loss, plain.metrics[0].loss);

    let err = phase2(
        &setup,
        &cfg,
        &base,
        &w.scenario,
        &mut MemoryStore::default(),
        &Quiet,
    )
    .unwrap_err();
    assert!(err.to_string().contains("finetune_iterations"), "{err}");

    let mut store = MemoryStore::default();
    let err = run(&mut store, &stop_in(2)).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    let cp = store.latest_phase2.as_mut().unwrap();
    assert_eq!(cp.iteration, 1);
    // the states of iteration 1's rollouts (this small policy leaves the track early), one
    // ẑ each
    assert!(!cp.labels.data.is_empty());
    assert_eq!(cp.labels.z_hat.len(), 8 * cp.labels.data.len());
    // as a run directory stores them: the labels through their bytes
    cp.labels = Labels::from_bytes(&cp.labels.to_bytes(), 8).unwrap();
    assert!(Labels::from_bytes(&cp.labels.to_bytes()[..100], 8).is_err());
    let resumed = run(&mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed weights differ"
    );
}

/// `finetune_optimizer = "carried"`: one Adam across the fine-tuning iterations, in the
/// checkpoint after the first of them; it changes pi against a fresh Adam per iteration, a run
/// stopped after a fine-tuning iteration resumes to the same weights, and a checkpoint of the
/// other setting is refused.
#[test]
fn a_carried_finetuning_adam_is_checkpointed_and_resumes_to_the_same_weights() {
    let w = world();
    let setup = w.setup();
    let (base, data) = base_and_data(&w);
    let per_iteration = Phase2Config {
        finetune_iterations: 2,
        finetune_epochs: 2,
        ..small()
    };
    let carried = Phase2Config {
        finetune_optimizer: FinetuneOptimizer::Carried,
        ..per_iteration.clone()
    };
    let run = |cfg: &Phase2Config, store: &mut MemoryStore, progress: &dyn Progress| {
        phase2_with_data(&setup, cfg, (&base, &data), &w.scenario, store, progress)
    };
    let straight = run(&carried, &mut MemoryStore::default(), &Quiet).unwrap();
    let fresh = run(&per_iteration, &mut MemoryStore::default(), &Quiet).unwrap();
    // iteration 1 starts Adam afresh either way; iteration 2 goes on with its moments
    assert_eq!(straight.metrics[1].pi_loss, fresh.metrics[1].pi_loss);
    assert_ne!(
        straight.weights.pi, fresh.weights.pi,
        "Adam was not carried"
    );

    let mut store = MemoryStore::default();
    let err = run(&carried, &mut store, &stop_in(2)).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    let cp = store.latest_phase2.as_ref().unwrap();
    assert_eq!(cp.iteration, 1);
    assert!(cp.pi_optimizer.is_some());
    let mut other = store.clone();
    let err = run(&per_iteration, &mut other, &Quiet).unwrap_err();
    assert!(err.to_string().contains("finetune_optimizer"), "{err}");
    let resumed = run(&carried, &mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed weights differ"
    );
}

/// `action_loss_weight`: phi's loss also through the frozen pi on the fine-tuning's labels.
/// Iteration 0 (no labels yet) is the run's without it, the first fine-tuning iteration's
/// loss and the final phi are not, and a run stopped in a fine-tuning iteration resumes to
/// the same weights; the weight needs the fine-tuning.
#[test]
fn the_action_loss_changes_phi_in_the_finetuning_iterations_and_resumes_to_the_same_weights() {
    let w = world();
    let setup = w.setup();
    let (base, data) = base_and_data(&w);
    let without = Phase2Config {
        finetune_iterations: 2,
        finetune_epochs: 2,
        windows_per_chunk: 64,
        ..small()
    };
    let cfg = Phase2Config {
        action_loss_weight: 10.0,
        ..without.clone()
    };
    let run = |cfg: &Phase2Config, store: &mut MemoryStore, progress: &dyn Progress| {
        phase2_with_data(&setup, cfg, (&base, &data), &w.scenario, store, progress)
    };
    let plain = run(&without, &mut MemoryStore::default(), &Quiet).unwrap();
    let straight = run(&cfg, &mut MemoryStore::default(), &Quiet).unwrap();
    assert_eq!(straight.metrics[0].loss, plain.metrics[0].loss);
    assert_ne!(straight.metrics[1].loss, plain.metrics[1].loss);
    assert_ne!(straight.weights.phi, plain.weights.phi);

    // the loss is phi's z loss; the action loss beside it, in the fine-tuning iterations only
    assert!(plain.metrics.iter().all(|m| m.action_loss.is_none()));
    assert!(straight.metrics[0].action_loss.is_none());
    assert!(
        straight.metrics[1..]
            .iter()
            .all(|m| m.action_loss.is_some_and(|l| l.is_finite() && l > 0.0)),
        "{:?}",
        straight.metrics
    );

    let mut store = MemoryStore::default();
    let err = run(&cfg, &mut store, &stop_in(2)).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    // a resume whose config would map the stored labels to other windows is refused at load,
    // before any rollout
    for (changed, field) in [
        (
            Phase2Config {
                finetune_iterations: 1,
                ..cfg.clone()
            },
            "finetune_iterations",
        ),
        (
            Phase2Config {
                iterations: 4,
                ..cfg.clone()
            },
            "iterations",
        ),
        (
            Phase2Config {
                rollouts_per_iteration: 3,
                ..cfg.clone()
            },
            "rollouts_per_iteration",
        ),
    ] {
        let stages = Stages::default();
        let err = run(&changed, &mut store.clone(), &stages)
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{field}: {err}");
        assert_eq!(stages.0.load(Ordering::SeqCst), 0, "{field}: {err}");
    }
    let resumed = run(&cfg, &mut store, &Quiet).unwrap();
    assert!(
        resumed.weights.to_safetensors() == straight.weights.to_safetensors(),
        "resumed weights differ"
    );
    let losses = |m: &[IterationMetrics]| -> Vec<(f64, Option<f64>)> {
        m.iter().map(|m| (m.loss, m.action_loss)).collect()
    };
    assert_eq!(losses(&resumed.metrics), losses(&straight.metrics));

    let no_labels = Phase2Config {
        finetune_iterations: 0,
        ..cfg.clone()
    };
    let err = no_labels.validate("c.toml").unwrap_err().to_string();
    assert!(
        err.contains("phase2.action_loss_weight") && err.contains("finetune_iterations"),
        "{err}"
    );
    let one_iteration = Phase2Config {
        iterations: 1,
        ..cfg.clone()
    };
    let err = one_iteration.validate("c.toml").unwrap_err().to_string();
    assert!(err.contains("phase2.iterations above 1"), "{err}");
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let c = Phase2Config {
            action_loss_weight: bad,
            ..cfg.clone()
        };
        let err = c.validate("c.toml").unwrap_err().to_string();
        assert!(
            err.contains("c.toml") && err.contains("finite and at least 0"),
            "{err}"
        );
    }
}

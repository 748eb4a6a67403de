//! Phase 2 at a small size: the recorder flies exactly what `sama` flies, parallel rollouts
//! equal serial ones, pi and mu stay frozen, and a run stopped mid-iteration and resumed (also
//! through the bytes of its rollout files) ends with the same phi as one that was not.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

mod common;

use common::{world, World};
use sama_learn::phase1::{
    run_phase1, IterationMetrics, MemoryStore, Method, Phase1Config, Progress, Quiet,
};
use sama_learn::phase2::{rollout, rollouts, run_phase2, Phase2Config, Rollouts};
use sama_learn::weights::PolicyWeights;
use sama_learn::SamaController;
use sama_sim::{run_episode, Environment, EpisodeConfig};

fn base(w: &World) -> PolicyWeights {
    let cfg = Phase1Config {
        method: Method::SamaFt,
        iterations: 0,
        epochs_first: 3,
        eval_episodes: 1,
        pi_hidden: 32,
        mu_hidden: 16,
        ..Phase1Config::default()
    };
    run_phase1(
        &w.setup(),
        &cfg,
        3,
        &w.scenario,
        &mut MemoryStore::default(),
        &Quiet,
    )
    .unwrap()
    .weights
}

fn small() -> Phase2Config {
    Phase2Config {
        iterations: 3,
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
        &mut sama_sim::process::seeded_rng(1, 2),
    ));
    let bytes: Arc<[u8]> = weights.to_safetensors().into();
    let seeds = [11u64, 12, 13];
    let par = rollouts(&setup, &w.scenario, &bytes, &seeds, false, &|| {}).unwrap();
    for (s, p) in seeds.iter().zip(&par) {
        let one = rollout(&setup, &w.scenario, &bytes, *s, false).unwrap();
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

#[test]
fn phase2_resumes_to_the_same_phi_and_keeps_pi_and_mu() {
    let w = world();
    let setup = w.setup();
    let base = base(&w);
    let cfg = small();
    let straight = run_phase2(
        &setup,
        &cfg,
        &base,
        5,
        &w.scenario,
        &mut MemoryStore::default(),
        &Quiet,
    )
    .unwrap();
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
    let skipped = run_phase2(
        &setup,
        &none,
        &base,
        5,
        &w.scenario,
        &mut MemoryStore::default(),
        &Quiet,
    )
    .unwrap();
    assert!(skipped.weights.phi.is_none() && skipped.metrics.is_empty());

    let mut store = MemoryStore::default();
    let stop = StopMidway {
        stop_iteration: 1,
        steps_seen: AtomicUsize::new(0),
        iterations: AtomicUsize::new(0),
    };
    let err = run_phase2(&setup, &cfg, &base, 5, &w.scenario, &mut store, &stop).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    let cp = store.latest_phase2.as_mut().unwrap();
    assert_eq!(cp.iteration, 0, "only iteration 0 was saved");
    // as a run directory stores it: the rollouts through their bytes
    cp.data = Rollouts::from_bytes(&cp.data.to_bytes()).unwrap();
    // a config whose phi reads other rows than the checkpoint's is refused, and names the field
    let other = Phase2Config {
        phi_input: match cfg.phi_input {
            sama_policy::PhiInput::Pairs => sama_policy::PhiInput::PairsForce,
            sama_policy::PhiInput::PairsForce => sama_policy::PhiInput::Pairs,
        },
        ..small()
    };
    let err = run_phase2(&setup, &other, &base, 5, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("phi_input"), "{err}");
    let resumed = run_phase2(&setup, &cfg, &base, 5, &w.scenario, &mut store, &Quiet).unwrap();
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
    let err = run_phase2(&setup, &fewer, &base, 5, &w.scenario, &mut store, &Quiet).unwrap_err();
    assert!(err.to_string().contains("phase2.iterations"), "{err}");
}

//! Phase 1 at a small size: parallel collection equals serial, a run stopped mid-iteration
//! and resumed ends with the same weights as one that was not (a resume whose method or latent
//! is not the checkpoint's is refused), the tube labels follow the
//! expert's ancillary law, the counterfactual labels are a fresh expert's under e′, and the
//! plan-stage labels are a fresh expert's at the plan's nominal states.

use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

use common::world;
use sama_control::Expert;
use sama_learn::collect::{collect_demo, collect_demos, Demo};
use sama_learn::phase1::{
    run_phase1, IterationMetrics, MemoryStore, Method, Phase1Config, Progress, Quiet,
};
use sama_learn::weights::{Latent, PolicyWeights};
use sama_sim::{Controller, Observation, RigidBodyState};

fn small(method: Method) -> Phase1Config {
    Phase1Config {
        method,
        iterations: 2,
        demos_per_iteration: 2,
        epochs_first: 2,
        epochs: 1,
        batch_size: 256,
        eval_episodes: 2,
        pi_hidden: 32,
        mu_hidden: 16,
        ..Phase1Config::default()
    }
}

#[test]
fn parallel_collection_equals_serial() {
    let w = world();
    let setup = w.setup();
    let demos: Vec<Demo> = (0..3)
        .map(|k| Demo {
            seed: 10 + k,
            expert_flies: true,
            n_augment: 5,
            n_relabel: 0,
            plan_stages: &[],
        })
        .collect();
    let parallel = collect_demos(&setup, &demos, None, &|| {});
    for (d, p) in demos.iter().zip(&parallel) {
        let s = collect_demo(&setup, d, None);
        assert_eq!(s.data, p.data);
        assert_eq!(s.summary, p.summary);
        assert_eq!(
            s.labels, 200,
            "a 10 s demonstration has 200 labels at 20 Hz"
        );
        assert_eq!(s.data.len(), s.labels * 6 - 5 * s.fallback_labels);
    }
}

/// `n_relabel` > 0: each labelled step adds that many samples at its state and reference with
/// e′ drawn from the training ranges (not the e that acted) and a fresh expert's action under
/// e′; the flight and the other samples are those without them.
#[test]
fn counterfactual_labels_are_a_fresh_experts_action_under_another_e() {
    let w = world();
    let setup = w.setup();
    let demo = Demo {
        seed: 3,
        expert_flies: true,
        n_augment: 0,
        n_relabel: 2,
        plan_stages: &[],
    };
    let plain = collect_demo(
        &setup,
        &Demo {
            n_relabel: 0,
            ..demo
        },
        None,
    );
    let r = collect_demo(&setup, &demo, None);
    assert_eq!(r.summary, plain.summary, "the relabels changed the flight");
    assert_eq!(r.labels, 200);
    assert_eq!(
        r.fallback_labels, 0,
        "no fallback expected on the nominal flight"
    );
    assert_eq!(r.data.len(), 3 * r.labels);
    assert_eq!(r.data.contexts(), 3 * r.labels);
    let ranges = w.vehicle.train_ranges().as_array();
    let obs = |i: usize| {
        let mut o = vec![0.0f32; sama_learn::features::N_OBS];
        r.data
            .observation(i, sama_learn::features::RefFrame::Heading, &mut o);
        o
    };
    for k in [0, 57, 199] {
        let i = 3 * k;
        assert_eq!(r.data.action(i), plain.data.action(k));
        assert_eq!(r.data.environment(i), plain.data.environment(k));
        for j in [i + 1, i + 2] {
            assert_eq!(obs(j), obs(i), "label {k}: another state or reference");
            let (e, e2) = (r.data.environment(i), r.data.environment(j));
            assert_ne!(e, e2);
            for (v, [lo, hi]) in e2.iter().zip(ranges) {
                assert!(
                    *v >= lo as f32 && *v <= hi as f32,
                    "{v} outside [{lo}, {hi}]"
                );
            }
            assert_ne!(r.data.action(j), r.data.action(i));
        }
    }
    // the first label: the vehicle at rest at the trajectory's start, t = 0
    let x = RigidBodyState::at_rest(w.trajectory.sample(0.0).position_world).to_state();
    let window = w.trajectory.window(0.0);
    for j in [1, 2] {
        let e2 = sama_sim::EnvParams::from_array(std::array::from_fn(|i| {
            r.data.environment(j)[i] as f64
        }));
        let mut expert = Expert::new(&w.vehicle, &w.expert);
        let a = w.vehicle.clip(expert.act(&Observation {
            t: 0.0,
            state: &x,
            reference: &window,
            privileged: Some(&e2),
        }));
        for (u, v) in r.data.action(j).iter().zip(a.as_slice()) {
            // e′ read back through f32
            assert!((*u as f64 - v).abs() < 1e-3, "{u} against {v}");
        }
    }
}

/// `plan_stages`: each labelled step adds, per stage k, the nominal state x̌_k* of the
/// expert's fresh plan with the reference window of t + k·dt_plan and the same e, labelled by a
/// fresh expert there; the flight and the other samples are those without them.
#[test]
fn plan_stage_labels_are_a_fresh_experts_action_at_the_plan_s_states() {
    let w = world();
    let setup = w.setup();
    let stages = [10, 20];
    let demo = Demo {
        seed: 3,
        expert_flies: true,
        n_augment: 0,
        n_relabel: 0,
        plan_stages: &stages,
    };
    let plain = collect_demo(
        &setup,
        &Demo {
            plan_stages: &[],
            ..demo
        },
        None,
    );
    let r = collect_demo(&setup, &demo, None);
    assert_eq!(
        r.summary, plain.summary,
        "the plan stages changed the flight"
    );
    assert_eq!(r.labels, 200);
    assert_eq!(r.fallback_labels, 0, "no fallback expected in `train`");
    assert_eq!(r.data.len(), 3 * r.labels);
    assert_eq!(r.data.contexts(), 3 * r.labels);
    for k in [0, 57, 199] {
        let i = 3 * k;
        assert_eq!(r.data.action(i), plain.data.action(k));
        for j in [i, i + 1, i + 2] {
            assert_eq!(r.data.environment(j), plain.data.environment(k));
        }
    }
    // the first label, recomputed: the expert at rest at t = 0 under the realization's e, the
    // states of its plan at the two stages, and a fresh expert at each with the later window
    let frame = sama_learn::features::RefFrame::Heading;
    let p0 = w.trajectory.sample(0.0).position_world;
    let x = RigidBodyState::at_rest(p0).to_state();
    let e = sama_sim::Environment::new(&w.scenario, &w.vehicle, demo.seed).params_at(&p0);
    let mut expert = Expert::new(&w.vehicle, &w.expert);
    expert.act(&Observation {
        t: 0.0,
        state: &x,
        reference: &w.trajectory.window(0.0),
        privileged: Some(&e),
    });
    let tube = expert.core().fresh_tube().expect("a fresh solve");
    assert_eq!(
        tube.plan_state(0),
        Some(tube.sample(&sama_sim::State::zeros()).0)
    );
    assert_eq!(tube.plan_state(w.expert.horizon + 1), None);
    let mut expected = sama_learn::data::Dataset::new(w.vehicle.rotor_count());
    for k in stages {
        let xk = tube.plan_state(k).expect("inside the horizon");
        assert_ne!(xk, x, "stage {k}: the plan's state is the vehicle's");
        let t = k as f64 * w.expert.dt_plan_s;
        let window = w.trajectory.window(t);
        assert_ne!(
            window,
            w.trajectory.window(0.0),
            "stage {k}: the same reference"
        );
        let a = Expert::new(&w.vehicle, &w.expert).act(&Observation {
            t,
            state: &xk,
            reference: &window,
            privileged: Some(&e),
        });
        expected.push_context(&window, &e);
        expected.push_sample(&xk, &w.vehicle.clip(a));
    }
    let obs = |d: &sama_learn::data::Dataset, i: usize| {
        let mut o = vec![0.0f32; sama_learn::features::N_OBS];
        d.observation(i, frame, &mut o);
        o
    };
    for j in 0..2 {
        assert_eq!(
            obs(&r.data, 1 + j),
            obs(&expected, j),
            "stage {}",
            stages[j]
        );
        assert_eq!(
            r.data.action(1 + j),
            expected.action(j),
            "stage {}",
            stages[j]
        );
        assert_ne!(r.data.action(1 + j), r.data.action(0));
    }
}

#[test]
fn tube_labels_follow_the_ancillary_law() {
    // at δ = x − x̌₀* the tube label is the expert's own action at x
    let w = world();
    let mut expert = Expert::new(&w.vehicle, &w.expert);
    let e = w.vehicle.nominal_params();
    for t in [0.5, 2.0, 4.5] {
        let r = w.trajectory.sample(t);
        let mut s = RigidBodyState::at_rest(
            r.position_world + nalgebra::Vector3::new(0.004, -0.003, 0.002),
        );
        s.velocity_world = r.velocity_world;
        let x = s.to_state();
        let window = w.trajectory.window(t);
        let obs = Observation {
            t,
            state: &x,
            reference: &window,
            privileged: Some(&e),
        };
        let a = expert.act(&obs);
        let tube = expert.core().fresh_tube().expect("a fresh solve");
        let (x0, _) = tube.sample(&sama_sim::State::zeros());
        // δ in the heading frame of the plan: yaw is 0 here, so the frames agree
        let delta = x - x0;
        let labels = expert.tube_labels(&e, 1, |_| delta).unwrap();
        let (xp, ap) = &labels[0];
        assert!((xp - x).norm() < 1e-12);
        for (u, v) in ap.as_slice().iter().zip(a.as_slice()) {
            assert!((u - v).abs() < 1e-9, "t {t}: tube label {u} vs expert {v}");
        }
        assert!((0..12).all(|j| delta[j].abs() <= tube.half_widths()[j] + 1e-12 || j == 8));
    }
}

/// Stops the run when training of `stop_iteration` is half done.
struct StopMidway {
    stop_iteration: usize,
    epochs_seen: AtomicUsize,
    iterations: AtomicUsize,
}

impl Progress for StopMidway {
    fn advance(&self, _n: u64) {
        self.epochs_seen.fetch_add(1, Ordering::SeqCst);
    }
    fn iteration(&self, _m: &IterationMetrics) {
        self.iterations.fetch_add(1, Ordering::SeqCst);
    }
    fn should_stop(&self) -> bool {
        self.iterations.load(Ordering::SeqCst) == self.stop_iteration
            && self.epochs_seen.load(Ordering::SeqCst) > 0
    }
}

fn weights_bits(w: &PolicyWeights) -> Vec<u8> {
    w.to_safetensors()
}

#[test]
fn resume_after_a_stop_mid_iteration_gives_the_same_weights() {
    let w = world();
    let setup = w.setup();
    let cfg = small(Method::SamaFt);
    let mut store = MemoryStore::default();
    let straight = run_phase1(&setup, &cfg, 7, &w.scenario, &mut store, &Quiet).unwrap();
    assert_eq!(straight.metrics.len(), 3);
    assert_eq!(straight.metrics[2].demos, 5);

    let mut store = MemoryStore::default();
    let stop = StopMidway {
        stop_iteration: 1,
        epochs_seen: AtomicUsize::new(0),
        iterations: AtomicUsize::new(0),
    };
    let err = run_phase1(&setup, &cfg, 7, &w.scenario, &mut store, &stop).unwrap_err();
    assert!(matches!(err, sama_learn::LearnError::Interrupted));
    assert_eq!(
        store.latest.as_ref().unwrap().iteration,
        0,
        "only iteration 0 was saved"
    );
    // a config that is not the checkpoint's is refused, naming the field, and leaves it alone
    let other_latent = Phase1Config {
        latent: Some(Latent::Learned),
        ..cfg.clone()
    };
    let other_method = Phase1Config {
        method: Method::Sama(25),
        ..cfg.clone()
    };
    for (other, field) in [
        (other_latent, "phase1.latent"),
        (other_method, "phase1.method"),
    ] {
        let err = run_phase1(&setup, &other, 7, &w.scenario, &mut store, &Quiet).unwrap_err();
        assert!(err.to_string().contains(field), "{field}: {err}");
        assert_eq!(store.latest.as_ref().unwrap().iteration, 0, "{field}");
    }
    let resumed = run_phase1(&setup, &cfg, 7, &w.scenario, &mut store, &Quiet).unwrap();
    for (a, b) in resumed.metrics.iter().zip(&straight.metrics) {
        eprintln!(
            "{} {} {} | {} {} {}",
            a.loss, a.samples, a.eval_ape_m, b.loss, b.samples, b.eval_ape_m
        );
    }
    assert!(
        weights_bits(&resumed.weights) == weights_bits(&straight.weights),
        "resumed weights differ"
    );
    assert_eq!(resumed.metrics.len(), straight.metrics.len());
    for (a, b) in resumed.metrics.iter().zip(&straight.metrics) {
        assert_eq!(
            (a.loss, a.samples, a.eval_ape_m),
            (b.loss, b.samples, b.eval_ape_m)
        );
    }

    // and SA: no mu, same machinery
    let sa = run_phase1(
        &setup,
        &small(Method::Sa),
        7,
        &w.scenario,
        &mut MemoryStore::default(),
        &Quiet,
    )
    .unwrap();
    assert!(sa.weights.mu.is_none());
    let flown = sama_learn::PolicyController::sa(sa.weights.to_safetensors().into(), "sa").unwrap();
    assert_eq!(flown.name(), "sa");
}

/// `final_learning_rate` acts on the last iteration alone: the iterations before it train to
/// the same bits as at the paper's constant rate, the last one to others.
#[test]
fn the_final_learning_rate_changes_only_the_last_iteration() {
    let w = world();
    let setup = w.setup();
    let constant = small(Method::SamaFt);
    assert_eq!(constant.final_learning_rate(), constant.learning_rate);
    let decayed = Phase1Config {
        final_learning_rate: Some(constant.learning_rate / 100.0),
        ..constant.clone()
    };
    let run = |cfg: &Phase1Config| {
        run_phase1(
            &setup,
            cfg,
            7,
            &w.scenario,
            &mut MemoryStore::default(),
            &Quiet,
        )
        .unwrap()
    };
    let (a, b) = (run(&decayed), run(&constant));
    let last = decayed.iterations;
    for (x, y) in a.metrics[..last].iter().zip(&b.metrics[..last]) {
        assert_eq!((x.loss, x.eval_ape_m), (y.loss, y.eval_ape_m));
    }
    assert_ne!(a.metrics[last].loss, b.metrics[last].loss);
    assert!(weights_bits(&a.weights) != weights_bits(&b.weights));
    // a rate above learning_rate is refused, naming the field
    let err = Phase1Config {
        final_learning_rate: Some(2.0 * decayed.learning_rate),
        ..decayed
    }
    .validate("c.toml")
    .unwrap_err()
    .to_string();
    assert!(err.contains("phase1.final_learning_rate"), "{err}");
}

/// The demonstrations per DAgger iteration must be at least one where there is an iteration,
/// and are moot where there is none (`sama train --iterations 0 --demos 0`).
#[test]
fn demos_per_iteration_is_checked_only_where_an_iteration_uses_it() {
    let none = Phase1Config {
        iterations: 0,
        demos_per_iteration: 0,
        ..Phase1Config::default()
    };
    none.validate("c.toml").unwrap();
    let err = Phase1Config {
        iterations: 1,
        ..none
    }
    .validate("c.toml")
    .unwrap_err()
    .to_string();
    assert!(err.contains("phase1.demos_per_iteration"), "{err}");
}

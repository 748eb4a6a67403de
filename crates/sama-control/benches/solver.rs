//! Criterion benchmarks of the expert's pieces: one QP solve (per-axis active set cold and
//! warm, coupled IPM, Clarabel) on a QP taken from a closed-loop heart episode under wind, a
//! re-design, and one UKF step.
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use sama_control::oracle::solve_clarabel;
use sama_control::split::SplitQp;
use sama_control::tube::{TubeCache, TubeDraws};
use sama_control::{
    DisturbanceUkf, Expert, IpmSettings, OcpQp, RiccatiIpm, RtmpcConfig, RtmpcDesign, UkfNoise, NU,
    NX,
};
use sama_sim::{run_episode, Environment, EpisodeConfig, Scenario, Trajectory, Vehicle};

/// The expert's QP after 3 s of the heart under the 6 N wind (test environment, seed 0).
fn closed_loop_qp() -> OcpQp<NX, NU> {
    let vehicle = Vehicle::hexacopter();
    let mut expert = Expert::new(&vehicle, &RtmpcConfig::default());
    let scenario = Scenario::builtin("wind").expect("built-in");
    let mut env = Environment::new(&scenario, &vehicle, 0);
    let config = EpisodeConfig {
        duration_s: Some(3.0),
        record: false,
        ..EpisodeConfig::default()
    };
    run_episode(
        &vehicle,
        &mut env,
        &Trajectory::heart(),
        &mut expert,
        &config,
    );
    expert.core().last_qp().clone()
}

fn qp(c: &mut Criterion) {
    let qp = closed_loop_qp();
    let mut split = SplitQp::new(IpmSettings::default());
    c.bench_function("qp_split_cold", |b| {
        b.iter(|| {
            split.reset();
            split.solve(black_box(&qp))
        })
    });
    // warm: started from the active set of the same QP's previous solve (the expert re-solves
    // every 2 ms, and the active set rarely changes in between)
    c.bench_function("qp_split_warm", |b| b.iter(|| split.solve(black_box(&qp))));
    let mut coupled = RiccatiIpm::<NX, NU>::default();
    c.bench_function("qp_coupled_cold", |b| {
        b.iter(|| {
            coupled.reset();
            coupled.solve(black_box(&qp))
        })
    });
    c.bench_function("qp_clarabel", |b| b.iter(|| solve_clarabel(black_box(&qp))));
}

fn ukf(c: &mut Criterion) {
    let vehicle = Vehicle::hexacopter();
    let e = vehicle.nominal_params();
    let mut ukf = DisturbanceUkf::new(&vehicle, UkfNoise::default());
    let mut x = sama_sim::State::zeros();
    x[2] = 1.0;
    let f = vehicle.hover_thrusts(&e);
    ukf.step(&x, None);
    c.bench_function("ukf_step", |b| b.iter(|| ukf.step(black_box(&x), Some(&f))));
}

fn design(c: &mut Criterion) {
    let vehicle = Vehicle::hexacopter();
    let cfg = RtmpcConfig::default();
    let draws = TubeDraws::new(&cfg.tube_settings());
    let e = vehicle.nominal_params();
    c.bench_function("redesign", |b| {
        // a whole re-design: an empty tube cache each time
        b.iter(|| {
            RtmpcDesign::with_draws(
                &vehicle,
                black_box(&e),
                &cfg,
                &draws,
                &mut TubeCache::default(),
            )
        })
    });
}

criterion_group!(benches, qp, design, ukf);
criterion_main!(benches);

//! Criterion benchmarks of the simulator: one RK4 step of eq. 8, and one whole 500 Hz step of
//! the episode (environment, reference window, allocation, integration).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use sama_sim::{
    rk4_step, Environment, RigidBodyState, Scenario, Trajectory, Vehicle, Wrench, DT_S,
};

fn rk4(c: &mut Criterion) {
    let vehicle = Vehicle::hexacopter();
    let e = vehicle.nominal_params();
    let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, 1.0));
    s.rate_body = Vector3::new(0.3, -0.2, 0.1);
    s.velocity_world = Vector3::new(1.0, 0.5, 0.0);
    let (thrust_n, torque_body) = vehicle.wrench(&vehicle.hover_thrusts(&e), e.arm);
    let u = Wrench {
        thrust_n,
        torque_body: torque_body + Vector3::new(0.01, 0.0, 0.0),
    };
    c.bench_function("rk4_step", |b| {
        b.iter(|| rk4_step(black_box(&s), black_box(&u), black_box(&e), DT_S))
    });
}

fn step_inputs(c: &mut Criterion) {
    let vehicle = Vehicle::hexacopter();
    let env = Environment::new(&Scenario::builtin("wind").expect("built-in"), &vehicle, 0);
    let traj = Trajectory::heart();
    let p = Vector3::new(-0.2, 0.3, 1.0);
    c.bench_function("reference_window", |b| {
        b.iter(|| traj.window(black_box(4.2)))
    });
    c.bench_function("environment_params_at", |b| {
        b.iter(|| env.params_at(black_box(&p)))
    });
}

criterion_group!(benches, rk4, step_inputs);
criterion_main!(benches);

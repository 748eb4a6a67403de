//! The RTMPC expert: our solvers against Clarabel on closed-loop QPs (the per-axis active set
//! and the coupled Riccati IPM), the tightened sets over the test range, an infeasible start,
//! closed-loop tracking, and the plan's nominal states.
#![allow(non_snake_case)]

use sama_control::oracle::solve_clarabel;
use sama_control::split::{decouples, sub_qp, SplitQp, AXIS_X, AXIS_Y, AXIS_YAW, AXIS_Z};
use sama_control::{
    Expert, InputBox, IpmSettings, OcpQp, QpStatus, RiccatiIpm, RtmpcConfig, RtmpcDesign, NU, NX,
};
use sama_sim::process::{seeded_rng, uniform};
use sama_sim::{
    run_episode, Access, Controller, EnvParams, Environment, EpisodeConfig, Observation,
    RigidBodyState, RotorThrusts, Scenario, State, Trajectory, Vehicle,
};

/// Nominal parameters with the paper's 6 N wind where p_x ≤ 0 (no random process).
const NOMINAL_WIND: &str = r#"
name = "nominal-wind"
[base]
ranges = "train"
switch_probability = 0.0
initial = "nominal"
[[regions]]
normal = [1.0, 0.0, 0.0]
offset_m = 0.0
set = { fext_x = 0.0, fext_y = 6.0, fext_z = 0.0 }
"#;

/// One heart of the expert of `cfg` in realization 0 of `scenario`, not recorded.
fn expert_on_the_heart(
    vehicle: &Vehicle,
    scenario: &Scenario,
    cfg: &RtmpcConfig,
) -> sama_sim::EpisodeSummary {
    let mut expert = Expert::new(vehicle, cfg);
    let mut env = Environment::new(scenario, vehicle, 0);
    let config = EpisodeConfig {
        record: false,
        ..EpisodeConfig::default()
    };
    run_episode(
        vehicle,
        &mut env,
        &Trajectory::heart(),
        &mut expert,
        &config,
    )
    .summary
}

/// Wraps the expert and keeps every `every`-th QP it solved.
struct Recorder {
    expert: Expert,
    every: usize,
    step: usize,
    qps: Vec<OcpQp<NX, NU>>,
}

impl Controller for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn access(&self) -> Access {
        Access::Privileged
    }
    fn reset(&mut self) {
        self.expert.reset();
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let f = self.expert.act(obs);
        if self.step % self.every == 0 {
            self.qps.push(self.expert.core().last_qp().clone());
        }
        self.step += 1;
        f
    }
}

fn closed_loop_qps(
    trajectory: &str,
    scenario: &Scenario,
    steps: usize,
    every: usize,
) -> Vec<OcpQp<NX, NU>> {
    let vehicle = Vehicle::hexacopter();
    let mut rec = Recorder {
        expert: Expert::new(&vehicle, &RtmpcConfig::default()),
        every,
        step: 0,
        qps: Vec::new(),
    };
    let mut env = Environment::new(scenario, &vehicle, 1);
    let config = EpisodeConfig {
        duration_s: Some(steps as f64 * 0.002),
        record: false,
        ..EpisodeConfig::default()
    };
    run_episode(
        &vehicle,
        &mut env,
        &Trajectory::resolve(trajectory).unwrap(),
        &mut rec,
        &config,
    );
    rec.qps
}

/// |u0 − u0_ref| scaled by each input's range, worst entry.
fn scaled_u0_error(
    qp: &OcpQp<NX, NU>,
    u0: &nalgebra::SVector<f64, NU>,
    reference: &nalgebra::SVector<f64, NU>,
) -> f64 {
    (0..NU)
        .map(|j| (u0[j] - reference[j]).abs() / (qp.u_hi[j] - qp.u_lo[j]).max(1e-9))
        .fold(0.0, f64::max)
}

/// u0 from Clarabel solving the four axis QPs separately. The split is exact, and Clarabel's
/// relative tolerances then apply to each axis's own objective: on the whole QP the yaw axis
/// contributes ~1e-9 of the objective and Clarabel leaves its torque off by up to ~3e-5 N m
/// (with a higher objective than ours).
fn per_axis_clarabel_u0(qp: &OcpQp<NX, NU>) -> Option<nalgebra::SVector<f64, NU>> {
    let mut u0 = nalgebra::SVector::<f64, NU>::zeros();
    let mut a4 = OcpQp::<4, 1>::zeros(0);
    for axis in [AXIS_X, AXIS_Y] {
        sub_qp(qp, &axis.0, axis.1, &mut a4);
        let o = solve_clarabel(&a4);
        if o.status != QpStatus::Solved {
            return None;
        }
        u0[axis.1] = o.u[0][0];
    }
    let mut a2 = OcpQp::<2, 1>::zeros(0);
    for axis in [AXIS_Z, AXIS_YAW] {
        sub_qp(qp, &axis.0, axis.1, &mut a2);
        let o = solve_clarabel(&a2);
        if o.status != QpStatus::Solved {
            return None;
        }
        u0[axis.1] = o.u[0][0];
    }
    Some(u0)
}

#[test]
fn split_and_coupled_solvers_match_clarabel_on_closed_loop_qps() {
    let wind = Scenario::from_toml(NOMINAL_WIND, "nominal-wind").unwrap();
    let train = Scenario::builtin("train").unwrap();
    let mut qps = closed_loop_qps("heart", &wind, 2500, 4);
    qps.extend(closed_loop_qps("eight", &train, 2500, 4));
    assert!(qps.len() >= 1000, "{} QPs", qps.len());

    let mut split = SplitQp::new(IpmSettings::default());
    let mut coupled = RiccatiIpm::<NX, NU>::default();
    let (mut compared, mut worst_split, mut worst_coupled, mut worst_split_vs_coupled) =
        (0, 0.0_f64, 0.0_f64, 0.0_f64);
    let mut coupled_stalls = 0usize;
    for qp in &qps {
        assert!(decouples(qp, 1e-12), "the hover QP must split");
        let Some(oracle_u0) = per_axis_clarabel_u0(qp) else {
            continue;
        };
        assert_eq!(split.solve(qp), QpStatus::Solved);
        // Known defect (docs/expert.md): on a few of these QPs the coupled 12-state IPM falls
        // into a cycle of μ near 1e-5 with the residuals at 1e-13 and ends MaxIterations; the
        // expert never takes that path for the hover model (it always splits) and Clarabel
        // rescues it where it does. Counted here and held below 1 %.
        if coupled.solve(qp) != QpStatus::Solved {
            coupled_stalls += 1;
            continue;
        }
        let es = scaled_u0_error(qp, &split.inputs()[0], &oracle_u0);
        worst_split = worst_split.max(es);
        worst_coupled = worst_coupled.max(scaled_u0_error(qp, &coupled.inputs()[0], &oracle_u0));
        worst_split_vs_coupled = worst_split_vs_coupled.max(scaled_u0_error(
            qp,
            &split.inputs()[0],
            &coupled.inputs()[0],
        ));
        compared += 1;
    }
    eprintln!(
        "{compared} decoupled QPs: scaled |u0 - clarabel| split (active set) {worst_split:.2e}, coupled {worst_coupled:.2e}; split vs coupled {worst_split_vs_coupled:.2e}; coupled IPM not Solved on {coupled_stalls}"
    );
    assert!(compared >= 1000, "only {compared} QPs compared");
    assert!(
        coupled_stalls * 100 < qps.len(),
        "the coupled IPM failed on {coupled_stalls} of {} QPs",
        qps.len()
    );
    assert!(worst_split <= 1e-4 && worst_coupled <= 1e-4 && worst_split_vs_coupled <= 1e-4);
}

#[test]
fn coupled_qps_are_detected_and_match_clarabel() {
    let train = Scenario::builtin("train").unwrap();
    let qps = closed_loop_qps("heart", &train, 1000, 5);
    let mut coupled = RiccatiIpm::<NX, NU>::default();
    let (mut worst, mut worst_yaw, mut worst_objective) = (0.0_f64, 0.0_f64, f64::NEG_INFINITY);
    let mut compared = 0;
    for (k, qp) in qps.iter().enumerate() {
        // couple the axes: a model linearized away from hover (yaw 0.3 rad rotates the
        // attitude-to-acceleration map) and a cross weight
        let mut qp = qp.clone();
        let (s, c) = (0.3_f64.sin(), 0.3_f64.cos());
        let (ax, ay) = (qp.A[(3, 7)], qp.A[(4, 6)]);
        qp.A[(3, 7)] = ax * c;
        qp.A[(3, 6)] = -ay * s;
        qp.A[(4, 6)] = ay * c;
        qp.A[(4, 7)] = ax * s;
        if k % 2 == 0 {
            qp.Q[(0, 1)] = 10.0;
            qp.Q[(1, 0)] = 10.0;
        }
        assert!(!decouples(&qp, 1e-12));
        let oracle = solve_clarabel(&qp);
        if oracle.status != QpStatus::Solved {
            continue;
        }
        assert_eq!(coupled.solve(&qp), QpStatus::Solved);
        let mut ours = coupled.inputs()[0];
        let mut theirs = oracle.u[0];
        worst_yaw = worst_yaw.max((ours[3] - theirs[3]).abs() / (qp.u_hi[3] - qp.u_lo[3]));
        // the yaw torque is compared through the objective (see per_axis_clarabel_u0)
        ours[3] = 0.0;
        theirs[3] = 0.0;
        worst = worst.max(scaled_u0_error(&qp, &ours, &theirs));
        let (f_ours, f_clarabel) = (
            qp.objective(coupled.states(), coupled.inputs()),
            qp.objective(&oracle.x, &oracle.u),
        );
        worst_objective = worst_objective.max((f_ours - f_clarabel) / f_clarabel.abs().max(1e-12));
        compared += 1;
    }
    eprintln!(
        "{compared} coupled QPs: scaled |u0 - clarabel| on δf, τx, τy {worst:.2e}, τz {worst_yaw:.2e}; objective (ours - clarabel)/clarabel at most {worst_objective:.2e}"
    );
    assert!(compared >= 150);
    assert!(worst <= 1e-4);
    assert!(worst_objective <= 1e-9);
}

#[test]
fn tightened_sets_are_nonempty_over_the_test_range() {
    let vehicle = Vehicle::hexacopter();
    let cfg = RtmpcConfig::default();
    let test = vehicle.test_ranges().as_array();
    let (x_lo, x_hi) = vehicle.state_bounds().as_box();
    let mut worst_state_margin = f64::INFINITY;
    // every corner of the entries that change the design (mass, J, drag)
    for corner in 0..64u32 {
        let mut e = vehicle.nominal_params();
        for (bit, idx) in [0usize, 1, 2, 3, 4, 5].iter().enumerate() {
            e.set(*idx, test[*idx][((corner >> bit) & 1) as usize]);
        }
        let d = RtmpcDesign::new(&vehicle, &e, &cfg).expect("design");
        for j in 0..NX {
            if x_lo[j].is_finite() {
                worst_state_margin =
                    worst_state_margin.min((d.x_hi[j] - d.x_lo[j]) / (x_hi[j] - x_lo[j]));
            }
        }
    }
    eprintln!(
        "X ⊖ Z keeps at least {:.1} % of X on every entry",
        100.0 * worst_state_margin
    );
    assert!(worst_state_margin > 0.8);
    // the input box around the equilibrium over random test-range vectors, for the
    // hexacopter and the quadrotor (whose collective has 0.64 N below hover at nominal e, less
    // than its KZ: before the one-sided cap, U ⊖ KZ left hover out)
    for vehicle in [vehicle, Vehicle::builtin("quadrotor").unwrap()] {
        let test = vehicle.test_ranges().as_array();
        let d = RtmpcDesign::new(&vehicle, &vehicle.nominal_params(), &cfg).unwrap();
        let mut rng = seeded_rng(3, 0);
        let random = (0..2000).map(|_| {
            let mut a = [0.0; 13];
            for (k, r) in test.iter().enumerate() {
                a[k] = uniform(&mut rng, r[0], r[1]);
            }
            a
        });
        for a in std::iter::once(vehicle.nominal_params().to_array()).chain(random) {
            let e = EnvParams::from_array(a);
            let b = InputBox::new(&vehicle, &e, &d.kz, &cfg);
            for j in 0..NU {
                assert!(
                    b.lo_tight[j] <= b.u_eq[j] && b.u_eq[j] <= b.hi_tight[j],
                    "{}: {e:?} {b:?}",
                    vehicle.name()
                );
                assert!(b.hi_tight[j] - b.lo_tight[j] > 0.0);
            }
        }
    }
}

#[test]
fn infeasible_start_is_reported_and_the_fallback_acts() {
    let vehicle = Vehicle::hexacopter();
    let mut expert = Expert::new(&vehicle, &RtmpcConfig::default());
    let e = vehicle.nominal_params();
    // 10 m/s toward the wall at x = 4 m: outside X ⊕ Z, so x̌_0 has an empty box
    let mut x = sama_sim::State::zeros();
    x[0] = 3.9;
    x[2] = 1.0;
    x[3] = 10.0;
    let window = Trajectory::heart().window(0.0);
    let obs = Observation {
        t: 0.0,
        state: &x,
        reference: &window,
        privileged: Some(&e),
    };
    expert.core_mut().design(&e).expect("design"); // time the solve, not the design
    let start = std::time::Instant::now();
    let f = expert.act(&obs);
    eprintln!(
        "infeasible start handled in {:.1} µs",
        start.elapsed().as_secs_f64() * 1e6
    );
    // the QP of eq. 3–5 is infeasible; the recovery (x̌_0 free in X ⊖ Z at the last
    // widening) acted, and the step counts as a failure
    assert_eq!(expert.core().last_status(), Some(QpStatus::Infeasible));
    assert_eq!(expert.stats().solver_failures, 1);
    assert_eq!(expert.core().stats().recoveries, 1);
    assert_eq!(expert.core().stats().fallback_steps, 0);
    assert!(f.is_finite());
    // Clarabel agrees that the QP with the tube's initial constraint is infeasible (the last
    // QP is the widened one; at yaw 0 the heading frame is the world frame)
    let design = expert.core_mut().design(&e).expect("cached");
    let mut qp = expert.core().last_qp().clone();
    for j in 0..NX {
        qp.x0_lo[j] = (x[j] - design.tube[j]).max(qp.x_lo[j]);
        qp.x0_hi[j] = (x[j] + design.tube[j]).min(qp.x_hi[j]);
    }
    assert!(qp.has_empty_box());
    assert_eq!(solve_clarabel(&qp).status, QpStatus::Infeasible);
    assert_eq!(
        solve_clarabel(expert.core().last_qp()).status,
        QpStatus::Solved
    );
}

#[test]
fn expert_tracks_the_heart_under_wind_with_true_parameters() {
    let vehicle = Vehicle::hexacopter();
    let wind = Scenario::from_toml(NOMINAL_WIND, "nominal-wind").unwrap();
    let s = expert_on_the_heart(&vehicle, &wind, &RtmpcConfig::default());
    eprintln!(
        "expert heart + nominal wind: APE {:.4} m, {} failures",
        s.ape_m, s.solver_failures
    );
    // measured 0.0403 m (LQR: 0.14 m on the same scenario)
    assert!(s.ape_m < 0.05);
    assert_eq!(s.violations, 0);
    assert_eq!(s.solver_failures, 0);
}

#[test]
fn ukf_estimates_a_constant_wind_within_half_a_second() {
    use sama_control::{RtmpcDo, UkfNoise};
    let vehicle = Vehicle::hexacopter();
    let calm_then_wind = r#"
name = "constant-wind"
[base]
ranges = "train"
switch_probability = 0.0
initial = "nominal"
[[regions]]
normal = [0.0, 0.0, -1.0]
offset_m = 100.0
set = { fext_x = 0.0, fext_y = 6.0, fext_z = 0.0 }
"#;
    let scenario = Scenario::from_toml(calm_then_wind, "constant-wind").unwrap();
    let mut c = RtmpcDo::new(&vehicle, &RtmpcConfig::default(), UkfNoise::default());
    let mut env = Environment::new(&scenario, &vehicle, 0);
    let config = EpisodeConfig {
        duration_s: Some(0.5),
        record: false,
        ..EpisodeConfig::default()
    };
    let ep = run_episode(&vehicle, &mut env, &Trajectory::heart(), &mut c, &config);
    let f = c.observer().force();
    eprintln!(
        "after 0.5 s: f_ext estimate {:.3?} N (true 6 N along y)",
        f.as_slice()
    );
    assert!(matches!(ep.summary.end, sama_sim::EpisodeEnd::Completed));
    assert!((f.y - 6.0).abs() < 0.6, "{f:?}");
    assert!(f.x.abs() < 0.6 && f.z.abs() < 0.6, "{f:?}");
}

#[test]
fn shipped_expert_config_equals_the_defaults_and_bad_fields_are_named() {
    let shipped = |name: &str| {
        let path = format!("{}/../../configs/{name}", env!("CARGO_MANIFEST_DIR"));
        RtmpcConfig::from_toml(&std::fs::read_to_string(path).unwrap(), name).unwrap()
    };
    assert_eq!(shipped("expert.toml"), RtmpcConfig::default());
    let paper = RtmpcConfig {
        tilt_residual: false,
        ..RtmpcConfig::default()
    };
    assert_eq!(shipped("expert-paper-planner.toml"), paper);
    let err = RtmpcConfig::from_toml("horizon = 0", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("bad.toml") && err.contains("horizon"), "{err}");
    let err = RtmpcConfig::from_toml("r_diag = [1.0, 0.0, 1.0, 1.0]", "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("r_diag"), "{err}");
}

/// The planning step is a setting: stage i plans for t + i·dt_plan, read from the 0.04 s
/// reference window between its points. A 1 s horizon at another step tracks the nominal heart
/// as the paper's 0.04 s × 25 does (before the window was resampled, 0.02 s gave 0.32 m).
#[test]
fn another_planning_step_tracks_the_heart_as_the_default_does() {
    let vehicle = Vehicle::hexacopter();
    let nominal = Scenario::builtin("nominal").unwrap();
    let ape = |cfg: RtmpcConfig| {
        let s = expert_on_the_heart(&vehicle, &nominal, &cfg);
        assert_eq!((s.violations, s.solver_failures), (0, 0), "{cfg:?}");
        s.ape_m
    };
    let default = ape(RtmpcConfig::default());
    for (dt_plan_s, horizon) in [(0.02, 50), (0.05, 20)] {
        let cfg = RtmpcConfig {
            dt_plan_s,
            horizon,
            ..RtmpcConfig::default()
        };
        cfg.validate("test").unwrap();
        let other = ape(cfg);
        eprintln!("nominal heart: APE {default:.4} m at 0.04 s, {other:.4} m at {dt_plan_s} s");
        assert!(
            other < 1.5 * default + 0.002,
            "{dt_plan_s} s: {other} m against {default} m"
        );
    }
}

/// `tilt_residual = false` plans on the hover linearization alone (the paper's eq. 10): the
/// model then misses the plant's (g + δf/m) tan θ at the heart's tilts, and the nominal heart
/// is tracked at about twice the default's error (session 43: 0.0139 against 0.0060 m).
#[test]
fn the_tilt_residual_halves_the_nominal_heart_s_error() {
    let vehicle = Vehicle::hexacopter();
    let nominal = Scenario::builtin("nominal").unwrap();
    let with = expert_on_the_heart(&vehicle, &nominal, &RtmpcConfig::default());
    let paper = RtmpcConfig {
        tilt_residual: false,
        ..RtmpcConfig::default()
    };
    let without = expert_on_the_heart(&vehicle, &nominal, &paper);
    eprintln!(
        "nominal heart: APE {:.4} m with the tilt residual, {:.4} m without",
        with.ape_m, without.ape_m
    );
    assert_eq!((with.violations, without.violations), (0, 0));
    assert!(
        without.ape_m > 1.5 * with.ape_m,
        "without {} m, with {} m",
        without.ape_m,
        with.ape_m
    );
}

/// The plan's nominal states, which plan-stage labels sample (docs/learning.md, session 36):
/// x̌₀* is the tube's centre, x̌₁* = A x̌₀* + B ǔ₀* + c of the QP solved, the plan ends at
/// x̌_N*, and it has gone toward the reference by then.
#[test]
fn plan_states_follow_the_qp_s_model() {
    let vehicle = Vehicle::hexacopter();
    let cfg = RtmpcConfig::default();
    let heart = Trajectory::heart();
    let t = 3.0;
    // at rest with heading 0 (the heading frame is the world's), 0.2 m off the reference
    let p_ref = heart.sample(t).position_world;
    let x = RigidBodyState::at_rest(p_ref + nalgebra::Vector3::new(0.2, 0.0, 0.0)).to_state();
    let e = vehicle.nominal_params();
    let mut expert = Expert::new(&vehicle, &cfg);
    expert.act(&Observation {
        t,
        state: &x,
        reference: &heart.window(t),
        privileged: Some(&e),
    });
    let tube = expert.core().fresh_tube().expect("a fresh solve");
    let qp = expert.core().last_qp();
    let (x0, u0) = tube.sample(&State::zeros());
    assert_eq!(tube.plan_state(0), Some(x0));
    let x1 = qp.A * x0 + qp.B * u0 + qp.c;
    let d = (tube.plan_state(1).expect("stage 1") - x1).norm();
    assert!(d < 1e-6, "x̌₁* off the QP's model by {d}");
    assert_eq!(tube.plan_state(cfg.horizon + 1), None);
    let x_n = tube.plan_state(cfg.horizon).expect("stage N");
    let t_n = t + cfg.horizon as f64 * cfg.dt_plan_s;
    let off = |s: &State, tt: f64| (s.fixed_rows::<3>(0) - heart.sample(tt).position_world).norm();
    assert!(
        off(&x_n, t_n) < 0.5 * off(&x0, t),
        "the plan did not go toward the reference: {} m at N, {} m at 0",
        off(&x_n, t_n),
        off(&x0, t)
    );
}

//! The 500 Hz episode runner: ground truth reaches only privileged controllers, end statuses,
//! metrics, and determinism.

use sama_sim::{
    Access, Controller, DivergeReason, Environment, EpisodeConfig, EpisodeEnd, Observation,
    RotorThrusts, Scenario, Trajectory, Vehicle,
};

/// Hover thrusts for the nominal e; records whether it was shown the ground truth.
struct Probe {
    vehicle: Vehicle,
    access: Access,
    saw_truth: usize,
    calls: usize,
    output: Option<f64>,
}

impl Probe {
    fn new(access: Access) -> Self {
        Probe {
            vehicle: Vehicle::hexacopter(),
            access,
            saw_truth: 0,
            calls: 0,
            output: None,
        }
    }
}

impl Controller for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn access(&self) -> Access {
        self.access
    }
    fn reset(&mut self) {
        self.calls = 0;
        self.saw_truth = 0;
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        self.calls += 1;
        self.saw_truth += usize::from(obs.privileged.is_some());
        if let Some(v) = self.output {
            return RotorThrusts::from_slice(&[v; 6]).unwrap();
        }
        let e = obs
            .privileged
            .copied()
            .unwrap_or_else(|| self.vehicle.nominal_params());
        self.vehicle.hover_thrusts(&e)
    }
}

fn run(c: &mut Probe, scenario: &str, config: &EpisodeConfig) -> sama_sim::Episode {
    let v = Vehicle::hexacopter();
    let mut env = Environment::new(&Scenario::builtin(scenario).unwrap(), &v, 1);
    sama_sim::run_episode(&v, &mut env, &Trajectory::heart(), c, config)
}

#[test]
fn only_privileged_controllers_see_the_true_parameters() {
    let mut observed = Probe::new(Access::Observed);
    let ep = run(&mut observed, "nominal", &EpisodeConfig::default());
    assert_eq!(ep.summary.end, EpisodeEnd::Completed);
    assert_eq!(observed.calls, 5000);
    assert_eq!(observed.saw_truth, 0);
    let mut privileged = Probe::new(Access::Privileged);
    run(&mut privileged, "nominal", &EpisodeConfig::default());
    assert_eq!(privileged.saw_truth, 5000);
}

#[test]
fn hovering_at_the_start_of_the_heart_has_the_curve_as_error() {
    // Hover thrusts at nominal e keep the vehicle at the start: the error is the distance to
    // the reference, the log has one row per step, and nothing is violated.
    let mut c = Probe::new(Access::Observed);
    let ep = run(&mut c, "nominal", &EpisodeConfig::default());
    assert_eq!(ep.log.len(), 5000);
    assert_eq!(ep.summary.steps, 5000);
    assert_eq!(ep.summary.violations, 0);
    let mean: f64 = ep
        .log
        .iter()
        .map(|r| (r.state.position_world - r.reference.position_world).norm())
        .sum::<f64>()
        / 5000.0;
    assert!((ep.summary.ape_m - mean).abs() < 1e-12);
    assert!(ep.summary.ape_m > 0.5);
    assert_eq!(ep.log[1].t, 0.002);
}

#[test]
fn nan_thrust_ends_the_episode_as_diverged() {
    let mut c = Probe::new(Access::Observed);
    c.output = Some(f64::NAN);
    let ep = run(&mut c, "nominal", &EpisodeConfig::default());
    assert_eq!(
        ep.summary.end,
        EpisodeEnd::Diverged {
            step: 0,
            reason: DivergeReason::NonFiniteAction
        }
    );
    assert_eq!(ep.summary.steps, 0);
}

#[test]
fn falling_away_ends_the_episode_at_the_safety_bound() {
    let mut c = Probe::new(Access::Observed);
    c.output = Some(0.0);
    let config = EpisodeConfig {
        record: true,
        ..EpisodeConfig::default()
    };
    let ep = run(&mut c, "nominal", &config);
    match ep.summary.end {
        EpisodeEnd::Diverged {
            step,
            reason: DivergeReason::PositionErrorExceeded,
        } => {
            // Free fall covers 5 m in about 1 s.
            assert!((480..560).contains(&step), "step {step}");
        }
        other => panic!("expected a divergence, got {other:?}"),
    }
    assert!(ep.summary.violations > 0, "z < 0 leaves the flight space");
    // The error that ended it is the largest; the APE is over the steps flown before it.
    assert!(
        ep.summary.max_error_m > config.max_position_error_m,
        "{}",
        ep.summary.max_error_m
    );
    let flown: Vec<f64> = ep
        .log
        .iter()
        .map(|r| (r.state.position_world - r.reference.position_world).norm())
        .collect();
    assert_eq!(flown.len(), ep.summary.steps);
    let mean = flown.iter().sum::<f64>() / flown.len() as f64;
    assert!((ep.summary.ape_m - mean).abs() < 1e-12);
}

#[test]
fn same_seed_same_log() {
    let config = EpisodeConfig::default();
    let a = run(&mut Probe::new(Access::Privileged), "train", &config);
    let b = run(&mut Probe::new(Access::Privileged), "train", &config);
    assert_eq!(a.log, b.log);
}

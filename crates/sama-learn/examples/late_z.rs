//! How late may the latent be? A privileged controller of the heart flown with the true e
//! delayed by 0, 50, 100, 200 and 300 ms (an oracle that is late by that much), mean APE over
//! realizations 0…29 of a scenario: pi of a run with z = mu(e) of the late e (`sama-true-z`),
//! and the RTMPC expert with the late e (docs/adaptation.md, session 20).
//!
//! `cargo run --release -p sama-learn --example late_z -- RUN_DIR [SCENARIO]` (default `wind`)

use std::collections::VecDeque;

use sama_control::{Expert, RtmpcConfig};
use sama_learn::{PolicyController, RunDir};
use sama_sim::{
    run_episode, Access, Controller, EnvParams, Environment, EpisodeConfig, Observation,
    RotorThrusts, Scenario, Trajectory, Vehicle,
};

/// `inner` told the e of `delay` steps before (the first e stands for the steps before the
/// start).
struct LateE {
    inner: Box<dyn Controller>,
    delay: usize,
    buf: VecDeque<EnvParams>,
}

impl Controller for LateE {
    fn name(&self) -> &str {
        "late-e"
    }
    fn access(&self) -> Access {
        Access::Privileged
    }
    fn reset(&mut self) {
        self.buf.clear();
        self.inner.reset();
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let e = *obs.privileged.expect("privileged: the episode gives e");
        if self.buf.is_empty() {
            self.buf.extend(std::iter::repeat_n(e, self.delay));
        }
        self.buf.push_back(e);
        let late = self.buf.pop_front().expect("one pushed");
        self.inner.act(&Observation {
            privileged: Some(&late),
            ..*obs
        })
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let Some(dir) = args.get(1) else {
        return Err("usage: late_z RUN_DIR [SCENARIO]".into());
    };
    let scenario = args.get(2).map_or("wind", String::as_str);
    let (run, _) = RunDir::open(std::path::Path::new(dir))?;
    let bytes: std::sync::Arc<[u8]> = run.read_weights_bytes()?.into();
    let vehicle = Vehicle::hexacopter();
    let trajectory = Trajectory::heart();
    let sc = Scenario::resolve(scenario)?;
    let config = EpisodeConfig {
        record: false,
        ..Default::default()
    };
    for who in ["sama-true-z", "expert"] {
        for delay in [0usize, 25, 50, 100, 150] {
            let mut ape = 0.0;
            for seed in 0..30u64 {
                let mut env = Environment::new(&sc, &vehicle, seed);
                let inner: Box<dyn Controller> = match who {
                    "expert" => Box::new(Expert::new(&vehicle, &RtmpcConfig::default())),
                    _ => Box::new(PolicyController::true_z(bytes.clone(), dir)?),
                };
                let mut c = LateE {
                    inner,
                    delay,
                    buf: VecDeque::new(),
                };
                ape += run_episode(&vehicle, &mut env, &trajectory, &mut c, &config)
                    .summary
                    .ape_m
                    / 30.0;
            }
            println!(
                "{dir} {scenario}: {who} with e late by {:>3} ms: APE {ape:.4} m",
                delay * 2
            );
        }
    }
    Ok(())
}

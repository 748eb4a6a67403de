//! How late may the latent be? Pi of a run flown with the true z = mu(e) delayed by 0, 50,
//! 100, 200 and 300 ms (an oracle that is late by that much) on the heart in a scenario, mean
//! APE over its realizations 0…29 (docs/adaptation.md, session 20).
//!
//! `cargo run --release -p sama-learn --example late_z -- RUN_DIR [SCENARIO]` (default `wind`)
use sama_learn::features::{environment, observation, N_ENV, N_OBS};
use sama_learn::RunDir;
use sama_sim::{
    run_episode, Access, Controller, Environment, EpisodeConfig, Observation, RotorThrusts,
    Scenario, Trajectory, Vehicle, N_LATENT,
};
use std::collections::VecDeque;

/// Pi with z = mu(e) of `delay` steps before; privileged (it reads e).
struct Late {
    p: sama_policy::Policy<Vec<u8>>,
    delay: usize,
    buf: VecDeque<[f32; N_LATENT]>,
    lo: f64,
    hi: f64,
}
impl Controller for Late {
    fn name(&self) -> &str {
        "late"
    }
    fn access(&self) -> Access {
        Access::Privileged
    }
    fn reset(&mut self) {
        self.buf.clear();
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let mut env = [0.0f32; N_ENV];
        environment(
            obs.privileged.expect("privileged: the episode gives e"),
            &mut env,
        );
        let mut z = [0.0f32; N_LATENT];
        self.p.encode(&env, &mut z);
        // the first z stands for the `delay` steps before the start
        if self.buf.is_empty() {
            for _ in 0..self.delay {
                self.buf.push_back(z);
            }
        }
        self.buf.push_back(z);
        let zl = self.buf.pop_front().unwrap();
        let mut o = vec![0.0f32; N_OBS];
        observation(obs.state, obs.reference, self.p.ref_frame(), &mut o);
        let mut out = vec![0.0f32; self.p.n_act()];
        self.p.act(&o, &zl, &mut out);
        let mut a = RotorThrusts::zeros(out.len());
        for (t, v) in a.as_mut_slice().iter_mut().zip(&out) {
            *t = (*v as f64).clamp(self.lo, self.hi);
        }
        a
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let Some(dir) = args.get(1) else {
        return Err("usage: late_z RUN_DIR [SCENARIO]".into());
    };
    let scenario = args.get(2).map_or("wind", String::as_str);
    let (run, _) = RunDir::open(std::path::Path::new(dir))?;
    let bytes = run.read_weights_bytes()?.to_vec();
    let vehicle = Vehicle::hexacopter();
    let traj = Trajectory::heart();
    let sc = Scenario::resolve(scenario)?;
    for delay in [0usize, 25, 50, 100, 150] {
        let mut apes = Vec::new();
        for seed in 0..30u64 {
            let mut env = Environment::new(&sc, &vehicle, seed);
            let (lo, hi) = vehicle.thrust_limits();
            let p = sama_policy::Policy::from_bytes(bytes.clone()).map_err(|e| e.to_string())?;
            if p.n_latent() == 0 {
                return Err(format!("{dir}: the policy has no latent").into());
            }
            let mut c = Late {
                p,
                delay,
                buf: VecDeque::new(),
                lo,
                hi,
            };
            let ep = run_episode(
                &vehicle,
                &mut env,
                &traj,
                &mut c,
                &EpisodeConfig {
                    record: false,
                    ..Default::default()
                },
            );
            apes.push(ep.summary.ape_m);
        }
        let m = apes.iter().sum::<f64>() / 30.0;
        println!(
            "{dir} {scenario}: z late by {:>3} ms: APE {m:.4} m",
            delay * 2
        );
    }
    Ok(())
}

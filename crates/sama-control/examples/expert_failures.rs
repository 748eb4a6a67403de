//! Logs every step of the expert on the heart where its QP is not solved at once (a solver
//! failure of the episode summary): time, status, state, e and its change since the step
//! before, the state entries outside X ⊖ Z ⊕ Z (an empty initial box), and the rotor thrusts
//! commanded. How the failures in docs/expert.md were traced.
//!
//! `cargo run --release -p sama-control --example expert_failures -- SCENARIO SEED...`
//! (a built-in scenario; `EXPERT_CONFIG=file.toml` for other expert settings)

use sama_control::{Expert, RtmpcConfig};
use sama_sim::{
    run_episode, Access, Controller, ControllerStats, EnvParams, Environment, EpisodeConfig,
    Observation, RotorThrusts, Scenario, Trajectory, Vehicle,
};

struct Logged {
    inner: Expert,
    last_e: Option<EnvParams>,
}

impl Controller for Logged {
    fn name(&self) -> &str {
        "logged"
    }
    fn access(&self) -> Access {
        Access::Privileged
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.last_e = None;
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let before = self.inner.core().stats().solver_failures;
        let u = self.inner.act(obs);
        let e = *obs.privileged.unwrap();
        if self.inner.core().stats().solver_failures > before {
            let x = obs.state;
            let d = self.inner.core_mut().design(&e).unwrap();
            let mut out = String::new();
            for j in 0..12 {
                if x[j] > d.x_hi[j] + d.tube[j] || x[j] < d.x_lo[j] - d.tube[j] {
                    out += &format!(" x{j}={:.3}[{:.3},{:.3}]", x[j], d.x_lo[j], d.x_hi[j]);
                }
            }
            let jump = self.last_e.map_or(String::new(), |p| {
                format!(
                    "dm={:+.2} dfext=({:+.2},{:+.2},{:+.2}) dtext=({:+.2},{:+.2},{:+.2})",
                    e.mass - p.mass,
                    e.fext_x - p.fext_x,
                    e.fext_y - p.fext_y,
                    e.fext_z - p.fext_z,
                    e.text_x - p.text_x,
                    e.text_y - p.text_y,
                    e.text_z - p.text_z
                )
            });
            println!(
                "t={:.3} {:?} p=({:.2},{:.2},{:.2}) v=({:.2},{:.2},{:.2}) att=({:.3},{:.3},{:.3}) w=({:.2},{:.2},{:.2}) m={:.2} arm={:.3} fext=({:.2},{:.2},{:.2}) text=({:.2},{:.2},{:.2}) {jump} out:{out} u={:?}",
                obs.t,
                self.inner.core().last_status(),
                x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11],
                e.mass, e.arm, e.fext_x, e.fext_y, e.fext_z, e.text_x, e.text_y, e.text_z,
                u.as_slice().iter().map(|f| (f * 100.0).round() / 100.0).collect::<Vec<_>>()
            );
        }
        self.last_e = Some(e);
        u
    }
    fn stats(&self) -> ControllerStats {
        self.inner.stats()
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let vehicle = Vehicle::hexacopter();
    let scenario = Scenario::builtin(&args[0]).expect("built-in");
    let traj = Trajectory::heart();
    let cfg = match std::env::var("EXPERT_CONFIG") {
        Ok(f) => RtmpcConfig::from_toml(&std::fs::read_to_string(&f).unwrap(), &f).unwrap(),
        Err(_) => RtmpcConfig::default(),
    };
    for s in &args[1..] {
        let seed: u64 = s.parse().unwrap();
        let mut c = Logged {
            inner: Expert::new(&vehicle, &cfg),
            last_e: None,
        };
        let mut env = Environment::new(&scenario, &vehicle, seed);
        let ep = run_episode(&vehicle, &mut env, &traj, &mut c, &EpisodeConfig::default());
        println!(
            "seed {seed}: ape {:.4} failures {} {:?}",
            ep.summary.ape_m,
            ep.summary.solver_failures,
            c.inner.core().stats()
        );
    }
}

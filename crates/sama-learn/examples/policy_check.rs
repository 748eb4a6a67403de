//! Writes inputs and outputs of a run's policy as JSON, for checking a port of the policy
//! (e.g. `tools/load_policy.py RUN_DIR CHECK.json` in PyTorch).
//!
//! `cargo run --release -p sama-learn --example policy_check -- RUN_DIR CHECK.json`
//!
//! The inputs are the observations o = [x, x_ref] (in the run's reference frame) and e at ten
//! points of a heart flown by the expert in the nominal environment.

use sama_control::{Expert, RtmpcConfig};
use sama_learn::features::{environment, observation, N_ENV, N_OBS};
use sama_learn::RunDir;
use sama_sim::{run_episode, Environment, EpisodeConfig, Scenario, Trajectory, Vehicle};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(run), Some(out)) = (args.get(1), args.get(2)) else {
        return Err("usage: policy_check RUN_DIR CHECK.json".into());
    };
    let (run, _) = RunDir::open(std::path::Path::new(run))?;
    let bytes = run.read_weights_bytes()?;
    let w = sama_policy::Policy::from_bytes(&bytes[..]).map_err(|e| e.to_string())?;
    let frame = w.ref_frame();
    let vehicle = Vehicle::hexacopter();
    let trajectory = Trajectory::heart();
    let mut env = Environment::new(&Scenario::builtin("nominal")?, &vehicle, 0);
    let mut expert = Expert::new(&vehicle, &RtmpcConfig::default());
    let episode = run_episode(
        &vehicle,
        &mut env,
        &trajectory,
        &mut expert,
        &EpisodeConfig::default(),
    );
    let (mut obs, mut envs, mut acts) = (Vec::new(), Vec::new(), Vec::new());
    for rec in episode.log.iter().step_by(500) {
        let mut o = vec![0.0f32; N_OBS];
        observation(&rec.x, &trajectory.window(rec.t), frame, &mut o);
        let mut e = vec![0.0f32; N_ENV];
        environment(&rec.params, &mut e);
        let mut z = vec![0.0f32; w.n_latent()];
        w.encode(&e, &mut z);
        let mut a = vec![0.0f32; w.n_act()];
        w.act(&o, &z, &mut a);
        obs.push(o);
        envs.push(e);
        acts.push(a);
    }
    let doc = serde_json::json!({"obs": obs, "env": envs, "act": acts});
    std::fs::write(out, serde_json::to_string(&doc)?)?;
    eprintln!("{} samples written to {out}", acts.len());
    Ok(())
}

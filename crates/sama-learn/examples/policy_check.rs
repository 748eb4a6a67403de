//! Writes inputs and outputs of a run's policy as JSON, for checking a port of the policy
//! (e.g. `tools/load_policy.py RUN_DIR CHECK.json` in PyTorch).
//!
//! `cargo run --release -p sama-learn --example policy_check -- RUN_DIR CHECK.json`
//!
//! The inputs are the states x, the reference windows (world frame, 25 × 12 row-major), the
//! observations o = [x, x_ref] built from them (in the run's reference frame) and e at ten
//! points of a heart flown by the expert in the nominal environment; if the policy has phi,
//! also three histories of that flight (400 states and rotor thrusts, newest first) and the ẑ
//! that `sama-policy` computes incrementally for them.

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
    let (mut xs, mut windows) = (Vec::new(), Vec::new());
    for rec in episode.log.iter().step_by(500) {
        let mut o = vec![0.0f32; N_OBS];
        let window = trajectory.window(rec.t);
        observation(&rec.x, &window, frame, &mut o);
        xs.push(rec.x.iter().map(|v| *v as f32).collect::<Vec<_>>());
        windows.push(window.flatten().map(|v| v as f32).to_vec());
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
    let mut doc = serde_json::json!({
        "x": xs, "window": windows, "obs": obs, "env": envs, "act": acts
    });
    if w.has_phi() {
        let log = &episode.log;
        let x32 = |k: usize| -> Vec<f32> { log[k].x.iter().map(|v| *v as f32).collect() };
        let a32 = |k: usize| -> Vec<f32> {
            log[k]
                .thrusts
                .as_slice()
                .iter()
                .map(|v| *v as f32)
                .collect()
        };
        let (mut xs, mut as_, mut zs) = (Vec::new(), Vec::new(), Vec::new());
        let mut hist = Box::new(sama_policy::History::new());
        w.phi_reset(&mut hist, &x32(0));
        let mut z_hat = vec![0.0f32; w.n_latent()];
        for t in 0..log.len() {
            if [450, 2500, 4999].contains(&t) {
                w.phi_estimate(&hist, &mut z_hat);
                xs.push((0..400).map(|i| x32(t - 1 - i)).collect::<Vec<_>>());
                as_.push((0..400).map(|i| a32(t - 1 - i)).collect::<Vec<_>>());
                zs.push(z_hat.clone());
            }
            w.phi_push(&mut hist, &x32(t), &a32(t));
        }
        doc["x_hist"] = serde_json::json!(xs);
        doc["a_hist"] = serde_json::json!(as_);
        doc["z_hat"] = serde_json::json!(zs);
    }
    std::fs::write(out, serde_json::to_string(&doc)?)?;
    eprintln!("{} samples written to {out}", acts.len());
    Ok(())
}

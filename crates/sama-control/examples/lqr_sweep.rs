//! Sweeps diagonal LQR weights on the heart and the eight (nominal scenario) and prints the APE
//! of each: how the defaults of `LqrWeights` were chosen (docs/control.md).
//!
//! `cargo run --release -p sama-control --example lqr_sweep`

use sama_control::{Lqr, LqrWeights};
use sama_sim::{run_episode, Environment, EpisodeConfig, Scenario, Trajectory, Vehicle, DT_S};

fn main() {
    let vehicle = Vehicle::hexacopter();
    let scenario = Scenario::builtin("nominal").expect("built-in");
    let config = EpisodeConfig {
        record: false,
        ..EpisodeConfig::default()
    };
    println!("q_p   q_v   q_att q_w   r_f   r_tau  | APE heart [m]  APE eight [m]   (violations)");
    for qp in [100.0, 1000.0] {
        for qv in [10.0, 100.0] {
            for qa in [1.0, 10.0] {
                for rt in [1.0, 100.0] {
                    let w = LqrWeights {
                        q_diag: [qp, qp, qp, qv, qv, qv, qa, qa, qa, 0.1, 0.1, 0.1],
                        r_diag: [1.0, rt, rt, rt],
                    };
                    let mut apes = Vec::new();
                    for traj in [Trajectory::heart(), Trajectory::eight()] {
                        let mut c = Lqr::new(&vehicle, &w, DT_S).expect("DARE solves");
                        let mut env = Environment::new(&scenario, &vehicle, 0);
                        let ep = run_episode(&vehicle, &mut env, &traj, &mut c, &config);
                        apes.push((ep.summary.ape_m, ep.summary.violations));
                    }
                    println!(
                        "{qp:<5} {qv:<5} {qa:<5} 0.1   1     {rt:<6} | {:.4} ({:>4})  {:.4} ({:>4})",
                        apes[0].0, apes[0].1, apes[1].0, apes[1].1
                    );
                }
            }
        }
    }
}

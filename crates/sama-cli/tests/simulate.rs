//! `sama simulate`: JSON summary, CSV log, replay of the logged thrusts, determinism, and the
//! LQR closed loop on the built-in trajectories and scenarios.

mod common;

use common::{fnv1a, json, sama, scratch};
use sama_sim::episode::state_from_columns;
use sama_sim::{rk4_step, EnvParams, RotorThrusts, Vehicle, Wrench, DT_S};

#[test]
fn lqr_tracks_the_heart_with_the_json_fields_of_the_design() {
    let out = sama(&[
        "simulate",
        "--controller",
        "lqr",
        "--trajectory",
        "heart",
        "--scenario",
        "nominal",
        "--json",
    ]);
    let j = json(&out);
    for field in [
        "controller",
        "trajectory",
        "scenario",
        "seed",
        "ape_m",
        "max_error_m",
        "violations",
        "solver_failures",
        "steps",
        "wall_s",
    ] {
        assert!(j.get(field).is_some(), "missing {field}: {j}");
    }
    assert_eq!(j["status"], "completed");
    assert_eq!(j["steps"], 5000);
    let ape = j["ape_m"].as_f64().unwrap();
    assert!(ape > 0.0 && ape < 0.1, "APE {ape}");
    assert_eq!(j["violations"], 0);
}

#[test]
fn eight_does_not_diverge_and_wind_shows_a_steady_offset() {
    let nominal = json(&sama(&[
        "simulate",
        "--trajectory",
        "eight",
        "--scenario",
        "nominal",
        "--json",
    ]));
    assert_eq!(nominal["status"], "completed");
    let calm = json(&sama(&[
        "simulate",
        "--trajectory",
        "heart",
        "--scenario",
        "nominal",
        "--json",
    ]));
    let windy = json(&sama(&[
        "simulate",
        "--trajectory",
        "heart",
        "--scenario",
        "wind",
        "--json",
    ]));
    assert_eq!(windy["status"], "completed");
    let (a, b) = (
        calm["ape_m"].as_f64().unwrap(),
        windy["ape_m"].as_f64().unwrap(),
    );
    assert!(b > 2.0 * a, "wind APE {b} vs calm {a}");
}

/// `--expert-config configs/expert-paper-planner.toml` reaches the expert (the nominal heart
/// is tracked worse without the tilt residual), and the command says which planner flew.
#[test]
fn the_paper_s_planner_is_a_config_and_is_named() {
    let fly = |extra: &[&str]| {
        let mut args = vec!["simulate", "--controller", "expert", "--json"];
        args.extend_from_slice(extra);
        let out = sama(&args);
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        (json(&out)["ape_m"].as_f64().unwrap(), stderr)
    };
    let (with, quiet) = fly(&[]);
    let (without, note) = fly(&["--expert-config", "configs/expert-paper-planner.toml"]);
    assert!(without > 1.5 * with, "without {without} m, with {with} m");
    assert!(!quiet.contains("tilt residual"), "{quiet}");
    assert!(
        note.contains("without the tilt residual") && note.contains("expert-paper-planner.toml"),
        "{note}"
    );
}

fn read_log(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| {
            rec.unwrap()
                .iter()
                .map(|s| s.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn replaying_the_logged_thrusts_reproduces_the_next_logged_states() {
    let dir = scratch("replay");
    let csv = dir.join("wind.csv");
    let out = sama(&[
        "simulate",
        "--trajectory",
        "heart",
        "--scenario",
        "wind",
        "--seed",
        "3",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (header, rows) = read_log(&csv);
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("column {name}"))
    };
    let expected_start = [
        "t", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz", "qw",
        "qx", "qy", "qz", "ref_px", "ref_py", "ref_pz", "ref_vx", "ref_vy", "ref_vz", "f1", "f2",
        "f3", "f4", "f5", "f6",
    ];
    assert_eq!(&header[..expected_start.len()], &expected_start);
    assert_eq!(&header[29..42], &EnvParams::NAMES);
    assert_eq!(rows.len(), 5000);
    let vehicle = Vehicle::hexacopter();
    let state = |r: &Vec<f64>| {
        let g = |n: &str| r[col(n)];
        state_from_columns(
            [g("px"), g("py"), g("pz")],
            [g("vx"), g("vy"), g("vz")],
            [g("qw"), g("qx"), g("qy"), g("qz")],
            [g("wx"), g("wy"), g("wz")],
        )
    };
    let f1 = col("f1");
    let e0 = col("mass");
    let mut worst = 0.0f64;
    for k in 0..rows.len() - 1 {
        let r = &rows[k];
        let f = RotorThrusts::from_slice(&r[f1..f1 + 6]).unwrap();
        let e = EnvParams::from_array(std::array::from_fn(|i| r[e0 + i]));
        let (thrust_n, torque_body) = vehicle.wrench(&f, e.arm);
        let next = rk4_step(
            &state(r),
            &Wrench {
                thrust_n,
                torque_body,
            },
            &e,
            DT_S,
        );
        let logged = state(&rows[k + 1]);
        let d = (next.position_world - logged.position_world).norm()
            + (next.velocity_world - logged.velocity_world).norm()
            + (next.attitude - logged.attitude).norm()
            + (next.rate_body - logged.rate_body).norm();
        worst = worst.max(d);
    }
    // The CSV holds shortest round-trip decimals, so the replay is exact.
    assert_eq!(worst, 0.0, "largest replay difference {worst:e}");
    // The wind acts in the logged e exactly where p_x <= 0.
    for r in &rows {
        if r[col("px")] <= 0.0 {
            assert_eq!(r[col("fext_y")], 6.0);
        }
    }
}

/// FNV-1a of the CSV of `sama simulate --trajectory heart --scenario train --seed 7`. A change
/// here means the simulator, the parameter process, the trajectory or the LQR changed
/// behaviour: check that it was meant, then update the digest.
const GOLDEN_TRAIN_SEED7: u64 = 0x028328732d8ee0f1;

#[test]
fn same_seed_gives_a_byte_identical_csv_with_a_golden_digest() {
    let dir = scratch("determinism");
    let run = |name: &str, seed: &str| {
        let path = dir.join(name);
        let out = sama(&[
            "simulate",
            "--trajectory",
            "heart",
            "--scenario",
            "train",
            "--seed",
            seed,
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(out.status.success());
        std::fs::read(path).unwrap()
    };
    let a = run("a.csv", "7");
    let b = run("b.csv", "7");
    let c = run("c.csv", "8");
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(fnv1a(&a), GOLDEN_TRAIN_SEED7, "digest {:#018x}", fnv1a(&a));
}

#[test]
fn a_user_csv_trajectory_and_a_quadrotor_fly() {
    let dir = scratch("user_traj");
    let path = dir.join("line.csv");
    std::fs::write(
        &path,
        "t,px,py,pz\n0,0,0,1\n1,0,0,1\n4,1,1,1.5\n6,1,1,1.5\n",
    )
    .unwrap();
    let j = json(&sama(&[
        "simulate",
        "--trajectory",
        path.to_str().unwrap(),
        "--vehicle",
        "configs/vehicles/quadrotor.toml",
        "--json",
    ]));
    assert_eq!(j["status"], "completed");
    assert_eq!(j["steps"], 3000);
    assert_eq!(j["vehicle"], "quadrotor");
    assert!(j["ape_m"].as_f64().unwrap() < 0.1, "{j}");
}

/// `sama eval` names the realizations that were not robust, and they are the ones that
/// `sama simulate --seed k` flies as not robust, with the same status, APE and violation steps;
/// its APE line counts the episodes that diverged.
#[test]
fn eval_names_the_episodes_that_were_not_robust() {
    let dir = scratch("eval-not-robust");
    // a downward force far beyond the rotors' 48 N wherever p_x <= 0: every episode diverges
    let crush = dir.join("crush.toml");
    std::fs::write(
        &crush,
        "name = \"crush\"\n[base]\nranges = \"train\"\nswitch_probability = 0.0\n\
         initial = \"nominal\"\n[[regions]]\nnormal = [1.0, 0.0, 0.0]\noffset_m = 0.0\n\
         set = { fext_z = -200.0 }\n",
    )
    .unwrap();
    for (scenario, episodes) in [("test", 4), (crush.to_str().unwrap(), 2)] {
        let n = episodes.to_string();
        let args = [
            "eval",
            "--controllers",
            "lqr",
            "--scenario",
            scenario,
            "--episodes",
            &n,
            "--json",
        ];
        let out = sama(&args);
        let ev = json(&out);
        let table = String::from_utf8_lossy(&out.stderr).to_string();
        let listed = ev["results"][0]["not_robust"].as_array().unwrap().clone();
        let mut expected = Vec::new();
        let mut apes = Vec::new();
        for seed in 0..episodes {
            let s = json(&sama(&[
                "simulate",
                "--controller",
                "lqr",
                "--scenario",
                scenario,
                "--seed",
                &seed.to_string(),
                "--json",
            ]));
            apes.push(s["ape_m"].as_f64().unwrap());
            if s["status"] != "completed" || s["violations"] != 0 {
                expected.push(serde_json::json!({"seed": seed, "status": s["status"],
                    "ape_m": s["ape_m"], "violations": s["violations"]}));
            }
        }
        // every episode's APE in seed order, and their median (the mean of the middle two)
        assert_eq!(ev["results"][0]["episode_ape_m"], serde_json::json!(apes));
        apes.sort_by(f64::total_cmp);
        let mid = episodes / 2;
        let median = 0.5 * (apes[mid - 1] + apes[mid]);
        assert_eq!(ev["results"][0]["ape_median_m"].as_f64(), Some(median));
        assert!(table.contains(&format!("(median {median:.4})")), "{table}");
        assert!(!expected.is_empty(), "{scenario}: every episode robust");
        assert_eq!(listed, expected, "{scenario}");
        let robust = ev["results"][0]["robustness"].as_f64().unwrap();
        let share = 1.0 - expected.len() as f64 / episodes as f64;
        assert!((robust - share).abs() < 1e-12, "{robust} against {share}");
        assert!(table.contains("not robust: seed "), "{table}");
        // the APE line says how many episodes diverged, whose APE covers only the steps flown
        let diverged = episodes as u64 - ev["results"][0]["completed"].as_u64().unwrap();
        let note = format!("{diverged} of {episodes} diverged (APE over the steps flown)");
        assert_eq!(table.contains(&note), diverged > 0, "{table}");
        assert_eq!(table.contains(" diverged (APE"), diverged > 0, "{table}");
        if scenario == "test" {
            assert!(table.contains("steps outside X"), "{table}");
        } else {
            assert!(table.contains("diverged at "), "{table}");
            assert!(listed
                .iter()
                .all(|e| e["status"].as_str().unwrap().starts_with("diverged:")));
        }
    }
}

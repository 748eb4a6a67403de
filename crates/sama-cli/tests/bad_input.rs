//! Bad user input: one line on stderr naming the file, the field and the rule; exit code 2;
//! no panic.

mod common;

use common::{sama, scratch};

fn expect_error(args: &[&str], needles: &[&str]) {
    let out = sama(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "args {args:?}: stderr {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected, got {err:?}"
    );
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{err:?} should contain {n:?}");
    }
    assert!(out.stdout.is_empty());
}

#[test]
fn missing_trajectory_csv() {
    expect_error(
        &["simulate", "--trajectory", "no/such/file.csv", "--json"],
        &["no/such/file.csv", "cannot read"],
    );
}

#[test]
fn malformed_trajectory_csv() {
    let dir = scratch("bad_csv");
    let path = dir.join("broken.csv");
    std::fs::write(&path, "t,px,py,pz\n0,0,0,1\n0.5,0,oops,1\n").unwrap();
    expect_error(
        &["simulate", "--trajectory", path.to_str().unwrap()],
        &["broken.csv:3", "`py`", "expected a number"],
    );
}

fn vehicle_with(dir: &str, replace: (&str, &str)) -> String {
    let text =
        std::fs::read_to_string(common::repo_root().join("configs/vehicles/hexacopter.toml"))
            .unwrap();
    assert!(text.contains(replace.0));
    let path = scratch(dir).join("vehicle.toml");
    std::fs::write(&path, text.replacen(replace.0, replace.1, 1)).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn negative_mass_in_a_vehicle_file() {
    let path = vehicle_with("neg_mass", ("mass = [1.0, 1.6]", "mass = [-1.3, 1.6]"));
    expect_error(
        &["simulate", "--vehicle", &path],
        &["vehicle.toml", "params.train.mass", "must be > 0, got -1.3"],
    );
}

#[test]
fn unknown_field_in_a_vehicle_file() {
    let path = vehicle_with(
        "unknown_field",
        ("thrust_min_n = 0.0", "thrust_min_n = 0.0\nmotor_count = 6"),
    );
    expect_error(
        &["simulate", "--vehicle", &path],
        &["vehicle.toml:", "unknown field `motor_count`"],
    );
}

#[test]
fn unknown_scenario_name() {
    expect_error(
        &["simulate", "--scenario", "hurricane"],
        &["unknown scenario `hurricane`", "wind", "model-error"],
    );
}

#[test]
fn unknown_controller_name() {
    expect_error(
        &["simulate", "--controller", "pid"],
        &["unknown controller `pid`", "--controller", "lqr"],
    );
}

#[test]
fn unknown_trajectory_name() {
    expect_error(
        &["simulate", "--trajectory", "circle"],
        &["unknown trajectory `circle`", "heart, eight"],
    );
}

#[test]
fn missing_scenario_file() {
    expect_error(
        &["simulate", "--scenario", "mine.toml"],
        &["mine.toml", "cannot read"],
    );
}

#[test]
fn reproduce_into_a_directory_of_other_sizes() {
    let dir = scratch("reproduce_other");
    std::fs::write(dir.join("reproduce.json"), "{\"quick\": 3}").unwrap();
    expect_error(
        &["reproduce", "--quick", "--out", dir.to_str().unwrap()],
        &["reproduce.json", "not a reproduction config"],
    );
}

#[test]
fn reproduce_plan_lists_every_step_and_runs_nothing() {
    let dir = scratch("reproduce_plan");
    let out = sama(&[
        "reproduce",
        "--quick",
        "--plan",
        "--out",
        dir.join("r").to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("Table III") && err.contains("Fig. 3-4: dagger, seed 1"),
        "{err}"
    );
    assert!(
        !dir.join("r").exists(),
        "--plan must not create the directory"
    );
}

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
fn implausible_magnitudes_in_a_vehicle_file() {
    // 1e-300 kg passed the sign rule and ended in a DARE that did not converge, naming no file
    let path = vehicle_with("tiny_mass", ("mass = [1.0, 1.6]", "mass = [1e-300, 1.6]"));
    expect_error(
        &["simulate", "--controller", "lqr", "--vehicle", &path],
        &[
            "vehicle.toml",
            "params.train.mass",
            "must be in [1e-3, 1e4] kg, got 1e-300",
        ],
    );
    let path = vehicle_with("long_arm", ("arm = [0.10, 0.23]", "arm = [0.10, 230.0]"));
    expect_error(
        &["simulate", "--vehicle", &path],
        &["params.test.arm", "must be in [1e-3, 1e2] m, got 2.3e2"],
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
        &[
            "vehicle.toml:",
            "field `motor_count`",
            "unknown field `motor_count`",
        ],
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
    expect_error(
        &["eval", "--controllers", "expert,pid", "--episodes", "1"],
        &["--controllers: unknown controller `pid`", "lqr"],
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

#[test]
fn an_array_longer_than_its_field_is_refused() {
    // serde's arrays under toml would read [1.0, 1.3] and drop the rest
    let path = vehicle_with(
        "long_range",
        ("mass = [1.0, 1.6]", "mass = [1.0, 1.3, 1.6]"),
    );
    expect_error(
        &["simulate", "--vehicle", &path],
        &[
            "vehicle.toml:",
            "field `params.train.mass`",
            "invalid length 3",
            "an array of 2 numbers",
        ],
    );
}

#[test]
fn unknown_or_repeated_csv_columns() {
    let dir = scratch("csv_columns");
    let path = dir.join("extra.csv");
    std::fs::write(&path, "t,px,py,pz,vX\n0,0,0,1,0\n1,1,0,1,0\n").unwrap();
    expect_error(
        &["simulate", "--trajectory", path.to_str().unwrap()],
        &["extra.csv", "header", "unknown column `vX`"],
    );
    let path = dir.join("twice.csv");
    std::fs::write(&path, "t,px,py,pz,px\n0,0,0,1,0\n1,1,0,1,0\n").unwrap();
    expect_error(
        &["simulate", "--trajectory", path.to_str().unwrap()],
        &["twice.csv", "column `px` appears twice"],
    );
    let path = dir.join("long.csv");
    std::fs::write(&path, "t,px,py,pz\n0,0,0,1\n1e300,1,0,1\n").unwrap();
    expect_error(
        &["simulate", "--trajectory", path.to_str().unwrap()],
        &["long.csv", "field `t`", "to 3600 s", "got 1e300"],
    );
}

#[test]
fn an_output_that_is_not_a_regular_file_is_refused_before_flying() {
    let dir = scratch("out_dir");
    expect_error(
        &["simulate", "--out", dir.to_str().unwrap()],
        &["exists and is not a regular file"],
    );
    expect_error(
        &["simulate", "--out", "no/such/dir/log.csv"],
        &["no/such/dir/log.csv", "does not exist"],
    );
}

#[test]
fn episode_counts_and_controller_lists_out_of_range() {
    for n in ["0", "18446744073709551615"] {
        let out = sama(&["eval", "--controllers", "lqr", "--episodes", n]);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains("--episodes") && err.contains("1..=100000"),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    expect_error(
        &["eval", "--controllers", " , ,"],
        &["--controllers", "names no controller"],
    );
    expect_error(
        &["bench", "--controllers", ""],
        &["--controllers", "names no controller"],
    );
}

#[test]
fn expert_weights_and_tube_sizes_out_of_range() {
    let dir = scratch("expert_range");
    let path = dir.join("expert.toml");
    for (text, needles) in [
        (
            "q_diag = [1e300, 1000.0, 1000.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1]\n",
            ["field `q_diag`", "[0, 1e6]"],
        ),
        (
            "tube_rollouts = 100000000\n",
            ["field `tube_steps`", "at most 1000000"],
        ),
    ] {
        std::fs::write(&path, text).unwrap();
        let file = path.to_str().unwrap();
        let args = [
            "simulate",
            "--controller",
            "expert",
            "--expert-config",
            file,
        ];
        expect_error(&args, &[&["expert.toml"][..], &needles].concat());
    }
}

#[test]
fn a_training_config_names_its_sections() {
    let dir = scratch("train_config");
    let path = dir.join("train.toml");
    let out = dir.join("r");
    for (text, needles) in [
        (
            "[expert]\nhorizon = 0\n",
            ["train.toml: field `expert.horizon`", "must be in 2..="],
        ),
        (
            "[phase1]\npi_hidden = 513\n",
            ["train.toml: field `phase1.pi_hidden`", "at most 512"],
        ),
        (
            "[phase2]\nlearning_rate = 1e-4\nlearning_rate_final = 1e-3\n",
            ["train.toml: field `phase2.learning_rate_final`", "at most"],
        ),
        (
            "[phase1]\nobs_floor_fraction = 0.0\n",
            ["train.toml: field `phase1.obs_floor_fraction`", "in (0, 1]"],
        ),
        // a run's config.toml, with its format and version, is a valid --config (tests/train.rs);
        // another format is not
        (
            "format = 2\nsama_version = \"0.1.0\"\n",
            ["train.toml: field `format`", "reads format 1"],
        ),
    ] {
        std::fs::write(&path, text).unwrap();
        let args = [
            "train",
            "--config",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        expect_error(&args, &needles);
    }
}

#[test]
fn a_vehicle_that_cannot_hover_an_arm_angle_and_a_planning_step_out_of_range() {
    let path = vehicle_with("no_hover", ("thrust_max_n = 8.0", "thrust_max_n = 1.0"));
    expect_error(
        &["simulate", "--vehicle", &path],
        &[
            "vehicle.toml",
            "field `thrust_max_n`",
            "N per rotor, outside the rotor limits [0, 1] N",
        ],
    );
    let path = vehicle_with("angle", ("angle_deg = 60.0", "angle_deg = 1e300"));
    expect_error(
        &["simulate", "--vehicle", &path],
        &["vehicle.toml", "field `rotors[1].angle_deg`", "[-360, 360]"],
    );
    let dir = scratch("dt_plan");
    let path = dir.join("expert.toml");
    std::fs::write(&path, "dt_plan_s = 0.001\n").unwrap();
    let file = path.to_str().unwrap();
    expect_error(
        &[
            "simulate",
            "--controller",
            "expert",
            "--expert-config",
            file,
        ],
        &["expert.toml", "field `dt_plan_s`", "got 0.001"],
    );
}

/// A name that is neither built in nor a file, in a training config: the error names the
/// config file and the field, and no run directory is left behind (a retry with the same
/// --out would be refused as "a run exists here already").
#[test]
fn a_bad_name_in_a_training_config_names_the_file_and_leaves_no_run() {
    let root = scratch("bad_train_name");
    for (field, value, needle) in [
        ("trajectory", "hart", "unknown trajectory `hart`"),
        ("scenario", "trian", "unknown scenario `trian`"),
        ("vehicle", "octo", "unknown vehicle `octo`"),
    ] {
        let config = root.join(format!("{field}.toml"));
        std::fs::write(&config, format!("{field} = \"{value}\"\n")).unwrap();
        let out = root.join(format!("run-{field}"));
        let file = config.to_str().unwrap();
        expect_error(
            &["train", "--config", file, "--out", out.to_str().unwrap()],
            &[file, &format!("field `{field}`"), needle],
        );
        assert!(!out.exists(), "{field}: {} was created", out.display());
    }
    let out = root.join("run-flag");
    expect_error(
        &[
            "train",
            "--trajectory",
            "hart",
            "--out",
            out.to_str().unwrap(),
        ],
        &["--trajectory", "unknown trajectory `hart`"],
    );
    assert!(!out.exists());
}

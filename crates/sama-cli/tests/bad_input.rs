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
fn an_empty_name_in_a_vehicle_or_scenario_file() {
    let path = vehicle_with("empty_name", ("name = \"hexacopter\"", "name = \" \""));
    expect_error(
        &["simulate", "--vehicle", &path],
        &["vehicle.toml", "`name`", "must not be empty"],
    );
    let path = scratch("empty_scenario_name").join("calm.toml");
    std::fs::write(
        &path,
        "name = \"\"\n[base]\nranges = \"nominal\"\nswitch_probability = 0.0\ninitial = \"nominal\"\n",
    )
    .unwrap();
    expect_error(
        &["simulate", "--scenario", path.to_str().unwrap()],
        &["calm.toml", "`name`", "must not be empty"],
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
            "must be in [0.001, 10000] kg, got 1e-300",
        ],
    );
    let path = vehicle_with("long_arm", ("arm = [0.10, 0.23]", "arm = [0.10, 230.0]"));
    expect_error(
        &["simulate", "--vehicle", &path],
        &["params.test.arm", "must be in [0.001, 100] m, got 230"],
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
    // an ordinary number as an ordinary number
    std::fs::write(&path, "t,px,py,pz\n0,0,0,1\n4000,1,0,1\n").unwrap();
    expect_error(
        &["simulate", "--trajectory", path.to_str().unwrap()],
        &["long.csv", "got 4000 s"],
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
fn a_negative_seed_is_an_invalid_value_not_an_unknown_flag() {
    for cmd in ["simulate", "bench", "train"] {
        let out = sama(&[cmd, "--seed", "-1"]);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{cmd}: {err}");
        assert!(
            err.contains("invalid value '-1' for '--seed"),
            "{cmd}: {err}"
        );
    }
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
        // the reproduction reads the same file before it starts anything
        let out = dir.join("reproduction");
        let args = [
            "reproduce",
            "--quick",
            "--expert-config",
            file,
            "--out",
            out.to_str().unwrap(),
        ];
        expect_error(&args, &[&["expert.toml"][..], &needles].concat());
        assert!(
            !out.exists(),
            "a refused reproduction wrote {}",
            out.display()
        );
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
            "[phase2]\neval_episodes = 0\n",
            ["train.toml: field `phase2.eval_episodes`", "at least 1"],
        ),
        (
            "[phase1]\nmethod = \"sa\"\nrelabels_per_label = 2\n",
            [
                "train.toml: field `phase1.relabels_per_label`",
                "must be 0 for method sa",
            ],
        ),
        (
            "[phase2]\nlearning_rate = 1e-4\nlearning_rate_final = 1e-3\n",
            ["train.toml: field `phase2.learning_rate_final`", "at most"],
        ),
        (
            "[phase1]\nobs_floor_fraction = 0.0\n",
            ["train.toml: field `phase1.obs_floor_fraction`", "in (0, 1]"],
        ),
        (
            "[phase1]\nlatent = \"mass\"\n",
            [
                "train.toml",
                "unknown latent `mass`: expected learned or mass-force",
            ],
        ),
        (
            "[phase1]\nmethod = \"sa\"\nlatent = \"mass-force\"\n",
            [
                "train.toml: field `phase1.latent`",
                "must be learned for method sa",
            ],
        ),
        (
            "[phase1]\nlatent = \"mass-force\"\n[phase2]\naction_loss_weight = 0.1\n",
            [
                "train.toml: field `phase2.action_loss_weight`",
                "must be 0 with phase1.latent = \"mass-force\"",
            ],
        ),
        (
            "[phase1]\nplan_stages = [10, 26]\n",
            [
                "train.toml: field `phase1.plan_stages`",
                "increasing stages of the expert's plan in 1..=25",
            ],
        ),
        (
            "[phase1]\nplan_stages = [20, 10]\n",
            ["train.toml: field `phase1.plan_stages`", "got [20, 10]"],
        ),
        (
            "[phase1]\nplan_stages = [0]\n",
            ["train.toml: field `phase1.plan_stages`", "in 1..=25"],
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
            "N on a rotor, outside the rotor limits [0, 1] N",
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

#[test]
fn a_scaled_entry_must_still_be_a_vehicle() {
    // `set = { mass = 1.3e10 }` is refused on its own; the same mass as a factor only with
    // the vehicle that it multiplies
    let dir = scratch("scale_huge");
    let path = dir.join("heavy.toml");
    let text = "name = \"heavy\"\ndescription = \"x\"\n[base]\nranges = \"nominal\"\nswitch_probability = 0.0\ninitial = \"nominal\"\n[[regions]]\ndescription = \"everywhere\"\nnormal = [1.0, 0.0, 0.0]\noffset_m = 100.0\nscale_nominal = { mass = 1e10 }\n";
    std::fs::write(&path, text).unwrap();
    expect_error(
        &["simulate", "--scenario", path.to_str().unwrap()],
        &[
            "heavy.toml",
            "regions[0].scale_nominal.mass",
            "vehicle `hexacopter`",
            "must be in [0.001, 10000] kg, got 1.3e10",
        ],
    );
}

#[test]
fn inspect_refuses_a_parameter_vector_the_vehicle_cannot_hover() {
    let dir = scratch("inspect_heavy");
    let path = dir.join("heavy.toml");
    let e = "mass = 50.0\njx = 8e-3\njy = 8e-3\njz = 1.2e-2\ncdv = 0.1\ncdw = 1e-4\narm = 0.2\nfext_x = 0.0\nfext_y = 0.0\nfext_z = 0.0\ntext_x = 0.0\ntext_y = 0.0\ntext_z = 0.0\n";
    std::fs::write(&path, e).unwrap();
    expect_error(
        &["inspect", "--params", path.to_str().unwrap()],
        &[
            "heavy.toml",
            "field `mass`",
            "81.750 N",
            "rotor limits [0, 8] N",
        ],
    );
    // the same vector at a mass it can hover with is inspected
    std::fs::write(&path, e.replace("mass = 50.0", "mass = 1.3")).unwrap();
    let out = sama(&["inspect", "--params", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_log_may_not_overwrite_an_input_of_the_same_command() {
    let dir = scratch("out_is_input");
    let path = dir.join("line.csv");
    let text = "t,px,py,pz\n0,0,0,1\n1,0.5,0,1\n2,1,0,1\n";
    std::fs::write(&path, text).unwrap();
    let p = path.to_str().unwrap();
    expect_error(
        &["simulate", "--trajectory", p, "--out", p],
        &["--out", "line.csv", "--trajectory"],
    );
    assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
}

#[test]
fn missing_fields_and_rotor_entries_are_named_where_they_are() {
    let dir = scratch("missing_field");
    let path = dir.join("s.toml");
    std::fs::write(&path, "name = \"x\"\n").unwrap();
    expect_error(
        &["simulate", "--scenario", path.to_str().unwrap()],
        &["s.toml:1: missing field `base`"],
    );
    let path = vehicle_with(
        "rotor_field",
        (
            "{ angle_deg = 60.0, spin = -1 }",
            "{ angle_deg = 60.0, spin = -1, x = 2 }",
        ),
    );
    expect_error(
        &["inspect", "--vehicle", &path],
        &["field `rotors[1].x`", "unknown field `x`"],
    );
}

#[test]
fn eval_names_the_flag_an_sa_policy_comes_from() {
    expect_error(
        &["eval", "--controllers", "sa", "--episodes", "1"],
        &["controller `sa`", "--sa-run DIR"],
    );
}

#[cfg(target_os = "linux")]
#[test]
fn a_stdout_that_cannot_be_written_is_an_error_not_a_panic() {
    // Linux's always-full device (opened, never created)
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full on Linux");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sama"))
        .args(["simulate", "--json"])
        .current_dir(common::repo_root())
        .stdout(full)
        .output()
        .expect("sama runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("error: stdout: cannot write"), "{err}");
}

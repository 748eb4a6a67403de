//! `sama train` at a small size (Phase 1 and Phase 2): the run directory, flying the result
//! (`sama`, `sama-true-z`), kills in Phase 1 and in Phase 2 and `--resume` ending with the same
//! weights, and bad input (unknown method, corrupted weights, a run of
//! another format) as one-line errors.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{json, repo_root, sama, scratch};

const SMALL: &str = r#"
seed = 3
vehicle = "configs/vehicles/hexacopter.toml"
[phase1]
method = "sama-25"
iterations = 2
demos_per_iteration = 2
epochs_first = 2
epochs = 1
eval_episodes = 1
pi_hidden = 32
mu_hidden = 16
[phase2]
iterations = 2
rollouts_per_iteration = 2
updates_per_iteration = 3
chunks_per_batch = 2
windows_per_chunk = 16
eval_episodes = 1
"#;

/// Runs `sama args` and kills it (SIGKILL) as soon as `file` appears.
fn kill_once(args: &[&str], file: &Path) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sama"))
        .args(args)
        .current_dir(repo_root())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !file.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no {} appeared",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

/// The `controller` of each row of the JSON array `key` (`sama eval`: results, `sama bench`:
/// controllers).
fn controllers(v: &serde_json::Value, key: &str) -> Vec<String> {
    v[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["controller"].as_str().unwrap().to_string())
        .collect()
}

/// Checks the controllers that `sama eval` and `sama bench` fly for `run` without
/// --controllers.
fn assert_default_controllers(run: &Path, eval: &[&str], bench: &[&str]) {
    let run = run.to_str().unwrap();
    let ev = json(&sama(&["eval", "--run", run, "--episodes", "1", "--json"]));
    assert_eq!(controllers(&ev, "results"), eval, "sama eval --run {run}");
    let timed = json(&sama(&["bench", "--run", run, "--json"]));
    assert_eq!(
        controllers(&timed, "controllers"),
        bench,
        "sama bench --run {run}"
    );
}

fn train(dir: &Path, config: &Path) -> serde_json::Value {
    json(&sama(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--final-eval",
        "1",
        "--json",
    ]))
}

#[test]
fn train_writes_a_run_that_flies_and_resumes_after_a_kill() {
    let root = scratch("train_run");
    let config = root.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();

    let straight = root.join("straight");
    let summary = train(&straight, &config);
    assert_eq!(summary["method"], "sama-25");
    assert_eq!(summary["demos"], 5);
    for f in [
        "config.toml",
        "weights.safetensors",
        "metrics.jsonl",
        "summary.json",
    ] {
        assert!(straight.join(f).exists(), "{f}");
    }
    let metrics = std::fs::read_to_string(straight.join("metrics.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = metrics
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5, "3 lines of Phase 1, 2 of Phase 2");
    assert_eq!(lines[4]["phase"], 2);
    assert!(lines[4]["latent_r2"].as_f64().is_some());
    assert_eq!(summary["phase"], 2);
    assert_eq!(summary["controller"], "sama");
    for key in [
        "method",
        "phase",
        "iteration",
        "demos",
        "samples",
        "wall_s",
        "loss",
        "eval_ape_m",
        "eval_robustness",
    ] {
        assert!(lines[2].get(key).is_some(), "metrics line lacks {key}");
    }
    let flown = json(&sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        straight.to_str().unwrap(),
        "--trajectory",
        "heart",
        "--scenario",
        "train",
        "--json",
    ]));
    assert_eq!(flown["controller"], "sama-true-z");
    assert!(flown["ape_m"].as_f64().unwrap().is_finite());
    let csv = root.join("sama.csv");
    let flown = json(&sama(&[
        "simulate",
        "--controller",
        "sama",
        "--run",
        straight.to_str().unwrap(),
        "--trajectory",
        "heart",
        "--scenario",
        "wind",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(flown["controller"], "sama");
    assert!(flown["latent_r2"].as_f64().is_some());
    // where z does not vary there is no R²: `null`, as in `sama eval`, not a missing key
    let calm = json(&sama(&[
        "simulate",
        "--controller",
        "sama",
        "--run",
        straight.to_str().unwrap(),
        "--scenario",
        "nominal",
        "--json",
    ]));
    assert!(
        calm["latent_r2"].is_null() && calm.get("latent_r2").is_some(),
        "{calm}"
    );
    // `sama eval`: the same seeds for every controller, the JSON of DESIGN §4; and the first
    // episode of `sama` in eval is the episode `simulate --seed 0` flew
    let ev = json(&sama(&[
        "eval",
        "--run",
        straight.to_str().unwrap(),
        "--controllers",
        "sama,sama-true-z,lqr",
        "--trajectory",
        "heart",
        "--scenario",
        "wind",
        "--episodes",
        "1",
        "--json",
    ]));
    assert_eq!(ev["episodes"], 1);
    let results = ev["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    for (r, name) in results.iter().zip(["sama", "sama-true-z", "lqr"]) {
        assert_eq!(r["controller"], name);
        for key in ["ape_mean_m", "ape_std_m", "robustness"] {
            assert!(r[key].as_f64().unwrap().is_finite(), "{name} {key}");
        }
    }
    assert_eq!(results[0]["ape_mean_m"], flown["ape_m"]);
    assert_eq!(results[0]["latent_r2"], flown["latent_r2"]);
    // without --controllers, `eval` and `bench` fly what a run's weights hold
    assert_default_controllers(
        &straight,
        &["sama", "sama-true-z", "expert", "rtmpc-do"],
        &["lqr", "expert", "rtmpc-do", "sama"],
    );
    // without --trajectory a run flies what it was trained on (here a copy that says eight),
    // and a --trajectory that differs is flown with a note
    let eight = root.join("eight-run");
    std::fs::create_dir_all(&eight).unwrap();
    std::fs::copy(
        straight.join("weights.safetensors"),
        eight.join("weights.safetensors"),
    )
    .unwrap();
    let cfg = std::fs::read_to_string(straight.join("config.toml")).unwrap();
    assert!(cfg.contains("trajectory = \"heart\""), "{cfg}");
    std::fs::write(
        eight.join("config.toml"),
        cfg.replace("trajectory = \"heart\"", "trajectory = \"eight\""),
    )
    .unwrap();
    let e = eight.to_str().unwrap();
    let flown = json(&sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        e,
        "--json",
    ]));
    assert_eq!(flown["trajectory"], "eight");
    let out = sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        e,
        "--trajectory",
        "heart",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("trained with trajectory `eight`; flying `heart`"),
        "{err}"
    );
    // the log has z (from the logged e, through mu) and ẑ (from phi) at every step
    let mut rd = csv::Reader::from_path(&csv).unwrap();
    let header = rd.headers().unwrap().clone();
    let (z1, zh1) = (
        header.iter().position(|h| h == "z1").expect("z1 column"),
        header
            .iter()
            .position(|h| h == "zhat1")
            .expect("zhat1 column"),
    );
    for row in rd.records().take(50) {
        let row = row.unwrap();
        let (z, zh): (f64, f64) = (row[z1].parse().unwrap(), row[zh1].parse().unwrap());
        assert!(z.is_finite() && zh.is_finite());
    }

    // kill a second run once iteration 0 is checkpointed, then resume it
    let killed = root.join("killed");
    let k = killed.to_str().unwrap();
    let c = config.to_str().unwrap();
    kill_once(
        &["train", "--config", c, "--out", k, "--final-eval", "1"],
        &killed.join("checkpoint/phase1.json"),
    );
    assert!(
        !killed.join("summary.json").exists(),
        "killed before the end"
    );
    // resume, and kill again in Phase 2
    kill_once(
        &["train", "--resume", k, "--final-eval", "1"],
        &killed.join("checkpoint/phase2.json"),
    );
    assert!(
        !killed.join("summary.json").exists(),
        "killed before the end"
    );
    // the run's own config.toml is a valid --config, and gives the same run again
    let again = root.join("again");
    train(&again, &straight.join("config.toml"));
    assert!(
        std::fs::read(again.join("weights.safetensors")).unwrap()
            == std::fs::read(straight.join("weights.safetensors")).unwrap(),
        "a run trained from another run's config.toml differs from it"
    );

    let resumed = json(&sama(&[
        "train",
        "--resume",
        killed.to_str().unwrap(),
        "--final-eval",
        "1",
        "--json",
    ]));
    assert_eq!(resumed["demos"], 5);
    let a = std::fs::read(straight.join("weights.safetensors")).unwrap();
    let b = std::fs::read(killed.join("weights.safetensors")).unwrap();
    assert!(
        a == b,
        "the resumed run's weights differ from the uninterrupted run's"
    );

    // a `--phase 1` command killed in Phase 1 resumes to the end of Phase 1 with its
    // --final-eval; resumed once more, the finished Phase-1 run goes on into Phase 2 and ends
    // where the straight run did
    let p1 = root.join("phase1-killed");
    let p1s = p1.to_str().unwrap();
    kill_once(
        &[
            "train",
            "--config",
            c,
            "--out",
            p1s,
            "--phase",
            "1",
            "--final-eval",
            "1",
        ],
        &p1.join("checkpoint/phase1.json"),
    );
    let out = sama(&["train", "--resume", p1s, "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("started with --phase 1: stopping after Phase 1"),
        "{err}"
    );
    let stopped = json(&out);
    assert_eq!(stopped["phase"], 1);
    assert_eq!(stopped["final_eval"]["episodes"], 1);
    assert!(!p1.join("checkpoint/phase2.json").exists());
    let on = json(&sama(&["train", "--resume", p1s, "--json"]));
    assert_eq!(on["phase"], 2);
    assert_eq!(on["final_eval"]["episodes"], 1);
    assert!(
        std::fs::read(p1.join("weights.safetensors")).unwrap() == a,
        "Phase 1 alone, then Phase 2, differs from the straight run"
    );

    // bad input: one line, exit 2, naming the file and the rule
    let bad = |args: &[&str], needles: &[&str]| {
        let out = sama(args);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err:?}");
        assert!(!err.contains("panicked"), "{err}");
        for n in needles {
            assert!(err.contains(n), "{err:?} should contain {n:?}");
        }
    };
    bad(
        &[
            "train",
            "--method",
            "sama-7",
            "--out",
            root.join("x").to_str().unwrap(),
        ],
        &["unknown method `sama-7`", "sama-100-ft"],
    );
    bad(
        &[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--out",
            straight.to_str().unwrap(),
        ],
        &["a run exists here already", "--resume"],
    );

    bad(
        &[
            "eval",
            "--controllers",
            "sama,mpc",
            "--run",
            straight.to_str().unwrap(),
        ],
        &["unknown controller `mpc`"],
    );
    bad(
        &[
            "eval",
            "--controllers",
            "lqr,expert,lqr",
            "--run",
            straight.to_str().unwrap(),
        ],
        &["--controllers", "names `lqr` twice (entries 1 and 3)"],
    );
    bad(
        &[
            "eval",
            "--controllers",
            "sama,sa",
            "--run",
            straight.to_str().unwrap(),
        ],
        &["encoder mu", "--sa-run DIR"],
    );
    bad(
        &["reproduce", "--quick", "--out", straight.to_str().unwrap()],
        &["holds a training run", "give a new directory"],
    );
    let no_eval = root.join("no-eval.toml");
    std::fs::write(
        &no_eval,
        SMALL.replacen("eval_episodes = 1", "eval_episodes = 0", 1),
    )
    .unwrap();
    bad(
        &[
            "train",
            "--config",
            no_eval.to_str().unwrap(),
            "--out",
            root.join("y").to_str().unwrap(),
        ],
        &["no-eval.toml", "phase1.eval_episodes", "at least 1"],
    );
    bad(
        &[
            "train",
            "--resume",
            straight.to_str().unwrap(),
            "--phase",
            "1",
        ],
        &["Phase 2 already", "without --phase 1"],
    );
    // a run whose weights end after Phase 1 cannot fly `sama`
    let phase1_only = root.join("phase1-only");
    std::fs::create_dir_all(&phase1_only).unwrap();
    std::fs::copy(
        straight.join("config.toml"),
        phase1_only.join("config.toml"),
    )
    .unwrap();
    std::fs::copy(
        straight.join("checkpoint/phase1-2.safetensors"),
        phase1_only.join("weights.safetensors"),
    )
    .unwrap();
    bad(
        &[
            "simulate",
            "--controller",
            "sama",
            "--run",
            phase1_only.to_str().unwrap(),
        ],
        &["weights.safetensors", "needs the adaptation module phi"],
    );
    assert_default_controllers(
        &phase1_only,
        &["sama-true-z", "expert", "rtmpc-do"],
        &["lqr", "expert", "rtmpc-do", "sama-true-z"],
    );
    let sa_config = root.join("sa.toml");
    std::fs::write(&sa_config, SMALL.replace("sama-25", "sa")).unwrap();
    let sa_run = root.join("sa-run");
    let sa_dir = sa_run.to_str().unwrap();
    let out = sama(&[
        "train",
        "--config",
        sa_config.to_str().unwrap(),
        "--phase",
        "1",
        "--out",
        sa_dir,
        "--final-eval",
        "1",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_default_controllers(
        &sa_run,
        &["sa", "expert", "rtmpc-do"],
        &["lqr", "expert", "rtmpc-do", "sa"],
    );
    bad(
        &["simulate", "--controller", "sama", "--run", sa_dir],
        &["weights.safetensors", "this is an SA policy", "use `sa`"],
    );

    let corrupt = root.join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    std::fs::copy(straight.join("config.toml"), corrupt.join("config.toml")).unwrap();
    // a truncated file, and a NaN in the first tensor of the data section
    let header = u64::from_le_bytes(a[..8].try_into().unwrap()) as usize;
    let mut nan = a.clone();
    nan[8 + header..12 + header].copy_from_slice(&f32::NAN.to_le_bytes());
    for (bytes, rule) in [
        (&a[..a.len() / 3], "data offsets outside the file"),
        (&nan[..], "holds a NaN or an infinity"),
    ] {
        std::fs::write(corrupt.join("weights.safetensors"), bytes).unwrap();
        let run = corrupt.to_str().unwrap();
        bad(
            &["simulate", "--controller", "sama-true-z", "--run", run],
            &["weights.safetensors", rule],
        );
    }
    bad(
        &[
            "simulate",
            "--controller",
            "sa",
            "--run",
            straight.to_str().unwrap(),
        ],
        &["has an encoder mu"],
    );
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            straight.to_str().unwrap(),
            "--vehicle",
            "quadrotor",
        ],
        &["6 rotor thrusts", "4 rotors"],
    );

    // a run directory with the straight run's weights and an edit of its config.toml
    let text = std::fs::read_to_string(straight.join("config.toml")).unwrap();
    // the vehicle file, named relative to where it was trained, is kept by its absolute path,
    // so the run flies from another directory
    let stored: toml::Value = toml::from_str(&text).unwrap();
    let stored = Path::new(stored["vehicle"].as_str().unwrap());
    assert!(stored.is_absolute(), "{}", stored.display());
    assert_eq!(
        std::fs::canonicalize(stored).unwrap(),
        std::fs::canonicalize(repo_root().join("configs/vehicles/hexacopter.toml")).unwrap()
    );
    let elsewhere = Command::new(env!("CARGO_BIN_EXE_sama"))
        .args(["simulate", "--controller", "sama-true-z", "--run"])
        .arg(std::fs::canonicalize(&straight).unwrap())
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(
        elsewhere.status.success(),
        "{}",
        String::from_utf8_lossy(&elsewhere.stderr)
    );
    // the same file named as the user types it is no other vehicle: no note
    let same = sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        straight.to_str().unwrap(),
        "--vehicle",
        "configs/vehicles/hexacopter.toml",
    ]);
    let err = String::from_utf8_lossy(&same.stderr);
    assert!(same.status.success(), "{err}");
    assert!(!err.contains("note:"), "{err}");
    // the log may not replace a file of the run it flies
    let config_before = std::fs::read(straight.join("config.toml")).unwrap();
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            straight.to_str().unwrap(),
            "--out",
            straight.join("config.toml").to_str().unwrap(),
        ],
        &["--out", "a file this command reads (--run)"],
    );
    assert_eq!(
        std::fs::read(straight.join("config.toml")).unwrap(),
        config_before
    );
    let with_config = |name: &str, from: &str, to: &str| {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        assert!(text.contains(from), "{from}");
        std::fs::write(dir.join("config.toml"), text.replace(from, to)).unwrap();
        std::fs::copy(
            straight.join("weights.safetensors"),
            dir.join("weights.safetensors"),
        )
        .unwrap();
        dir
    };
    let other = with_config("other-version", "format = 1", "format = 99");
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            other.to_str().unwrap(),
        ],
        &["config.toml", "format 99", "reads format 1"],
    );
    bad(
        &["train", "--resume", other.to_str().unwrap()],
        &["format 99"],
    );
    // another sama version's run flies, but is not trained on by this one
    let version = format!("sama_version = \"{}\"", env!("CARGO_PKG_VERSION"));
    let older = with_config("older-version", &version, "sama_version = \"0.0.1\"");
    let flown = sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        older.to_str().unwrap(),
    ]);
    assert!(
        flown.status.success(),
        "{}",
        String::from_utf8_lossy(&flown.stderr)
    );
    bad(
        &["train", "--resume", older.to_str().unwrap()],
        &[
            "config.toml: field `sama_version`",
            "started by sama 0.0.1",
            "--config",
        ],
    );

    // weights that are not the networks the run's config.toml describes
    let mixed = with_config("mixed", "pi_hidden = 32", "pi_hidden = 48");
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            mixed.to_str().unwrap(),
        ],
        &["config.toml", "pi_hidden", "pi hidden 48", "pi hidden 32"],
    );

    // a checkpoint whose optimizer state does not decode, or whose index names a file outside
    // checkpoint/, is refused with the file named
    let copy_run = |name: &str| {
        let dir = root.join(name);
        std::fs::create_dir_all(dir.join("checkpoint")).unwrap();
        for sub in ["", "checkpoint"] {
            for e in std::fs::read_dir(straight.join(sub)).unwrap() {
                let e = e.unwrap();
                if e.file_type().unwrap().is_file() {
                    std::fs::copy(e.path(), dir.join(sub).join(e.file_name())).unwrap();
                }
            }
        }
        let index: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("checkpoint/phase2.json")).unwrap(),
        )
        .unwrap();
        (dir, index)
    };
    // `train` names the run before it reads the checkpoint: the error is the last line
    let bad_resume = |dir: &std::path::Path, needles: &[&str]| {
        let out = sama(&["train", "--resume", dir.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        let last = err.trim_end().lines().last().unwrap_or("");
        assert!(last.starts_with("error: "), "{err}");
        for n in needles {
            assert!(last.contains(n), "{last:?} should contain {n:?}");
        }
    };
    let (dir, index) = copy_run("bad-adam");
    let adam = index["optimizer"].as_str().unwrap().to_string();
    std::fs::write(dir.join("checkpoint").join(&adam), b"not adam").unwrap();
    bad_resume(&dir, &[&adam, "not an optimizer state"]);
    let (dir, mut index) = copy_run("bad-index");
    index["weights"] = "/etc/passwd".into();
    std::fs::write(dir.join("checkpoint/phase2.json"), index.to_string()).unwrap();
    bad_resume(&dir, &["phase2.json", "`/etc/passwd`", "plain file name"]);
    let (dir, mut index) = copy_run("short-index");
    index["data"] = serde_json::json!([]);
    std::fs::write(dir.join("checkpoint/phase2.json"), index.to_string()).unwrap();
    bad_resume(
        &dir,
        &["phase2.json", "field `data`", "lists 0 rollout files"],
    );

    // a finished run whose checkpoint/ is gone is not trained again over its weights
    let finished = root.join("no-checkpoint");
    std::fs::create_dir_all(&finished).unwrap();
    for f in [
        "config.toml",
        "weights.safetensors",
        "metrics.jsonl",
        "summary.json",
    ] {
        std::fs::copy(straight.join(f), finished.join(f)).unwrap();
    }
    let weights = std::fs::read(finished.join("weights.safetensors")).unwrap();
    bad_resume(
        &finished,
        &["this run finished", "nothing to resume", "--out NEW_DIR"],
    );
    assert_eq!(
        std::fs::read(finished.join("weights.safetensors")).unwrap(),
        weights
    );

    // a config.toml that names another phi input than its weights were trained with
    assert!(
        text.contains("phi_skip = true"),
        "the default phi has the skip path"
    );
    let other_phi = with_config("other-phi", "phi_skip = true", "phi_skip = false");
    bad(
        &[
            "simulate",
            "--controller",
            "sama",
            "--run",
            other_phi.to_str().unwrap(),
        ],
        &["config.toml", "phi_skip = false", "phi_skip = true"],
    );
    // and another latent (the run records its method's, the paper's for sama-25)
    let other_latent = with_config(
        "other-latent",
        "latent = \"learned\"",
        "latent = \"mass-force\"",
    );
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            other_latent.to_str().unwrap(),
        ],
        &[
            "config.toml",
            "phase1.latent is `mass-force`",
            "trained with `learned`",
        ],
    );
}

/// `--vehicle` and `--scenario` override the config, name the default run directory, are
/// recorded in its `config.toml`, and the run flies that vehicle.
#[test]
fn train_takes_the_vehicle_and_the_environment_as_flags() {
    let root = scratch("train_vehicle_flag");
    let config = root.join("small.toml");
    std::fs::write(&config, SMALL).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sama"))
        .args(["train", "--config"])
        .arg(&config)
        .args([
            "--vehicle",
            "quadrotor",
            "--scenario",
            "nominal",
            "--phase",
            "1",
            "--final-eval",
            "1",
        ])
        .current_dir(&root)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("with the quadrotor in `nominal`"), "{err}");
    let run = root.join("runs/sama-25-heart-quadrotor-nominal-seed3");
    let stored: toml::Value =
        toml::from_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(stored["vehicle"].as_str(), Some("quadrotor"));
    assert_eq!(stored["scenario"].as_str(), Some("nominal"));
    let flown = json(&sama(&[
        "simulate",
        "--controller",
        "sama-true-z",
        "--run",
        run.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(flown["vehicle"], "quadrotor");
    assert!(flown["ape_m"].as_f64().unwrap().is_finite());
    // --resume takes them from the run, not from flags
    let again = sama(&[
        "train",
        "--resume",
        run.to_str().unwrap(),
        "--vehicle",
        "hexacopter",
    ]);
    assert_eq!(again.status.code(), Some(2));
}

//! `sama train` at a small size: the run directory, flying the result, a kill and `--resume`
//! ending with the same weights, and bad input (unknown method, corrupted weights, a run of
//! another format) as one-line errors.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{json, repo_root, sama, scratch};

const SMALL: &str = r#"
seed = 3
[phase1]
method = "sama-25"
iterations = 2
demos_per_iteration = 2
epochs_first = 2
epochs = 1
eval_episodes = 1
pi_hidden = 32
mu_hidden = 16
"#;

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
    assert_eq!(lines.len(), 3);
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

    // kill a second run once iteration 0 is checkpointed, then resume it
    let killed = root.join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_sama"))
        .args([
            "train",
            "--config",
            config.to_str().unwrap(),
            "--out",
            killed.to_str().unwrap(),
            "--final-eval",
            "1",
        ])
        .current_dir(repo_root())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !killed.join("checkpoint/phase1.json").exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !killed.join("summary.json").exists(),
        "killed before the end"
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

    let corrupt = root.join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    std::fs::copy(straight.join("config.toml"), corrupt.join("config.toml")).unwrap();
    std::fs::write(corrupt.join("weights.safetensors"), &a[..a.len() / 3]).unwrap();
    bad(
        &[
            "simulate",
            "--controller",
            "sama-true-z",
            "--run",
            corrupt.to_str().unwrap(),
        ],
        &["weights.safetensors", "data offsets outside the file"],
    );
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

    let other = root.join("other-version");
    std::fs::create_dir_all(&other).unwrap();
    let text = std::fs::read_to_string(straight.join("config.toml")).unwrap();
    std::fs::write(
        other.join("config.toml"),
        text.replace("format = 1", "format = 99"),
    )
    .unwrap();
    std::fs::copy(
        straight.join("weights.safetensors"),
        other.join("weights.safetensors"),
    )
    .unwrap();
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
}

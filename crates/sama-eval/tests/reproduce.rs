//! `reproduce` at a tiny size: every artifact written, a second call reads every step back
//! with the same results, a fresh directory gives the same results.json byte for byte, a
//! partly deleted reproduction is completed to the same results, and a directory of other
//! sizes is refused naming its file.

use std::path::PathBuf;
use std::sync::Mutex;

use sama_eval::experiments::{ReproduceProgress, Step};
use sama_eval::{reproduce, write_report, ReproduceConfig, ReproduceDir};
use sama_learn::weights::PhiInput;
use sama_learn::{Method, Phase1Config, Phase2Config};

fn tiny() -> ReproduceConfig {
    let small = Phase1Config {
        iterations: 1,
        demos_per_iteration: 1,
        epochs_first: 2,
        epochs: 1,
        eval_episodes: 1,
        pi_hidden: 32,
        mu_hidden: 16,
        ..Phase1Config::default()
    };
    ReproduceConfig {
        policy_phase1: small.clone(),
        policy_phase2: Phase2Config {
            iterations: 1,
            rollouts_per_iteration: 2,
            updates_per_iteration: 2,
            chunks_per_batch: 2,
            windows_per_chunk: 16,
            eval_episodes: 1,
            ..Phase2Config::default()
        },
        table_episodes: 2,
        curve_methods: vec![Method::Dagger, Method::SamaFt],
        curve_seeds: 1,
        curve_phase1: small,
        ..ReproduceConfig::quick()
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Records the share of each step that ran (0: read back).
#[derive(Default)]
struct Record(Mutex<Vec<(String, f64)>>);

impl ReproduceProgress for Record {
    fn finished(&self, _k: usize, _n: usize, step: &Step, _wall_s: f64, ran: f64) {
        self.0.lock().unwrap().push((step.describe(), ran));
    }
}

fn run(dir: &ReproduceDir, cfg: &ReproduceConfig) -> (String, Vec<(String, f64)>) {
    let rec = Record::default();
    let (results, timing) = reproduce(dir, cfg, &rec).unwrap();
    write_report(dir, results, &timing, 1.0).unwrap();
    let json = std::fs::read_to_string(dir.root().join("results.json")).unwrap();
    (json, rec.0.into_inner().unwrap())
}

#[test]
fn a_tiny_reproduction_is_complete_resumable_and_deterministic() {
    let cfg = tiny();
    let root = scratch("reproduce-a");
    let dir = ReproduceDir::open(&root, &cfg).unwrap();
    let (first, steps) = run(&dir, &cfg);
    assert_eq!(steps.len(), cfg.steps().len());
    // a fresh directory: every step ran whole
    assert!(steps.iter().all(|(_, ran)| *ran == 1.0), "{steps:?}");

    // every artifact, and the report shows every figure beside the paper's numbers
    for f in [
        "fig3-train",
        "fig4-test",
        "fig5-heart-wind",
        "fig6-heart-wind-top",
        "fig7-eight-model-error-top",
    ] {
        for ext in ["png", "svg"] {
            let p = root.join("figures").join(format!("{f}.{ext}"));
            assert!(
                std::fs::metadata(&p).unwrap().len() > 1000,
                "{}",
                p.display()
            );
        }
    }
    let report = std::fs::read_to_string(root.join("report.md")).unwrap();
    for needle in [
        "figures/fig3-train.png",
        "figures/fig7-eight-model-error-top.png",
        "0.110",
        "0.772",
        "RTMPC+DO",
        "plan with the hover model's tilt residual",
    ] {
        assert!(report.contains(needle), "report.md lacks {needle}");
    }
    let results: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(results["table2"].as_array().unwrap().len(), 2);
    // each APE over the expert's, as Table II's rows give them
    let row_ape = |name: &str| {
        results["table2"][0]["rows"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["controller"] == name)
            .unwrap()["ape_mean_m"]
            .as_f64()
            .unwrap()
    };
    for (k, name) in ["sama", "rtmpc-do", "sa"].iter().enumerate() {
        let ratio = results["checks"]["table2_heart_over_expert"][k]
            .as_f64()
            .unwrap();
        assert!(
            (ratio - row_ape(name) / row_ape("expert")).abs() < 1e-12,
            "{name}"
        );
    }
    assert!(report.contains("Over the expert's APE on heart + wind"));
    // Table II names the episodes that diverged (their APE covers only the steps flown)
    for col in results["table2"].as_array().unwrap() {
        let line = format!(
            "Episodes that diverged on {} + {}",
            col["trajectory"].as_str().unwrap(),
            col["scenario"].as_str().unwrap()
        );
        let diverged: Vec<(String, u64, u64)> = col["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                let n = r["episodes"].as_u64().unwrap();
                let k = n - r["completed"].as_u64().unwrap();
                (r["controller"].as_str().unwrap().to_string(), k, n)
            })
            .filter(|(_, k, _)| *k > 0)
            .collect();
        assert_eq!(report.contains(&line), !diverged.is_empty(), "{line}");
        for (name, k, n) in diverged {
            assert!(
                report.contains(&format!(" {k} of {n}")),
                "{name}: {k} of {n}"
            );
        }
    }
    assert_eq!(results["table2"][0]["rows"].as_array().unwrap().len(), 5);
    // Fig. 3-4: every iteration of every curve run, judged in the test environment too
    let curves = results["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 2 * (cfg.curve_phase1.iterations + 1));
    assert!(curves
        .iter()
        .all(|p| p["test_ape_m"][0].as_f64().unwrap() > 0.0));
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("timing.json")).unwrap()).unwrap();
    assert_eq!(timing["table3"].as_array().unwrap().len(), 4);
    assert!(!first.contains("wall_s\": 1") && !first.contains("mean_ms"));

    // a second call reads every step back and gives the same results
    let (again, steps) = run(&dir, &cfg);
    assert!(steps.iter().all(|(_, ran)| *ran == 0.0), "{steps:?}");
    assert_eq!(first, again);

    // a partly deleted reproduction is completed: a curve run read back from its checkpoint
    // (the test-environment metrics live there; the run had ended, so it does not count as
    // trained here), a Table II column flown again
    std::fs::remove_file(root.join("data/run-curve-dagger-heart-seed0.json")).unwrap();
    std::fs::remove_file(root.join("data/table2-heart-wind.json")).unwrap();
    let (completed, steps) = run(&dir, &cfg);
    let fresh: Vec<&str> = steps
        .iter()
        .filter(|(_, ran)| *ran > 0.0)
        .map(|(s, _)| s.as_str())
        .collect();
    assert_eq!(fresh, ["Table II: heart + wind"], "{steps:?}");
    assert_eq!(first, completed);

    // a fresh directory: the same file, byte for byte
    let root_b = scratch("reproduce-b");
    let (other, _) = run(&ReproduceDir::open(&root_b, &cfg).unwrap(), &cfg);
    assert_eq!(first, other);

    // other sizes in the same directory: refused, naming the file
    let mut bigger = cfg.clone();
    bigger.table_episodes = 3;
    let err = ReproduceDir::open(&root, &bigger).unwrap_err().to_string();
    assert!(
        err.contains("reproduce.json") && err.contains("other settings"),
        "{err}"
    );

    // reproduce.json files from older versions, without a later setting: `older(name, keys)`
    // writes this run's file without `keys` into a fresh directory
    let text = std::fs::read_to_string(root.join("reproduce.json")).unwrap();
    let older = |name: &str, keys: &[&str]| {
        let mut old: serde_json::Value = serde_json::from_str(&text).unwrap();
        let p2 = old["policy_phase2"].as_object_mut().unwrap();
        for k in keys {
            p2.remove(*k).expect("written with the setting");
        }
        let dir = scratch(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("reproduce.json"), old.to_string()).unwrap();
        dir
    };
    // from before phi's input had a setting: it reads as the paper's pairs
    let root_c = older("reproduce-c", &["phi_input"]);
    let (mut pairs, mut force) = (cfg.clone(), cfg.clone());
    pairs.policy_phase2.phi_input = PhiInput::Pairs;
    force.policy_phase2.phi_input = PhiInput::PairsForce;
    assert!(ReproduceDir::open(&root_c, &force).is_err());
    assert!(ReproduceDir::open(&root_c, &pairs).is_ok());
    // … and from before the learning rate fell by default: it reads as a constant rate
    let root_d = older("reproduce-d", &["phi_input", "learning_rate_final"]);
    assert!(pairs.policy_phase2.learning_rate_final.is_some());
    assert!(ReproduceDir::open(&root_d, &pairs).is_err());
    pairs.policy_phase2.learning_rate_final = Some(pairs.policy_phase2.learning_rate);
    assert!(ReproduceDir::open(&root_d, &pairs).is_ok());
}

//! The parameter process and scenarios: seeded, portable, in range, switching at rate p, regions
//! applied where they hold.

use nalgebra::Vector3;
use sama_sim::process::{InitialParams, ParamProcess};
use sama_sim::scenario::BUILTIN_SCENARIOS;
use sama_sim::{EnvParams, Environment, Scenario, Vehicle};

#[test]
fn same_seed_gives_the_same_realization_and_others_differ() {
    let v = Vehicle::hexacopter();
    let s = Scenario::builtin("train").unwrap();
    let run = |seed| {
        let mut env = Environment::new(&s, &v, seed);
        (0..5000)
            .map(|_| {
                env.advance();
                env.params_at(&Vector3::zeros()).to_array()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11), run(12));
}

#[test]
fn portable_first_draws() {
    // The first draws of seed 0, fixed here so that a change in the generator or the draw
    // order is noticed (ChaCha8, 53-bit uniform; see process.rs).
    let v = Vehicle::hexacopter();
    let env = Environment::new(&Scenario::builtin("train").unwrap(), &v, 0);
    let e = env.params_at(&Vector3::zeros());
    let golden = GOLDEN_SEED0_TRAIN;
    for (i, (a, b)) in e.to_array().iter().zip(golden).enumerate() {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "entry {i} ({}): {a} vs {b}",
            EnvParams::NAMES[i]
        );
    }
}

const GOLDEN_SEED0_TRAIN: [f64; 13] = [
    1.425445249255937,
    0.008090949511326752,
    0.008837258376559142,
    0.01030085582817086,
    0.11516442871834474,
    0.00010198125075157787,
    0.18802891332167995,
    2.2642178151482715,
    1.5796645395854108,
    -1.7976853739735472,
    0.31979788878398824,
    0.22726516229367816,
    0.002020621020605802,
];

#[test]
fn switching_happens_at_rate_p_and_stays_in_range() {
    let v = Vehicle::hexacopter();
    for (name, ranges, p) in [
        ("train", *v.train_ranges(), 0.001),
        ("test", *v.test_ranges(), 0.002),
    ] {
        let mut process =
            ParamProcess::new(&ranges, p, InitialParams::Sample, &v.nominal_params(), 5);
        let steps = 200_000;
        let mut changes = 0usize;
        let mut prev = process.current().to_array();
        for _ in 0..steps {
            process.advance();
            let cur = process.current().to_array();
            changes += prev.iter().zip(&cur).filter(|(a, b)| a != b).count();
            assert!(
                ranges.contains(process.current()),
                "{name}: left its ranges"
            );
            prev = cur;
        }
        let expected = p * steps as f64 * 13.0;
        let rel = (changes as f64 - expected).abs() / expected;
        assert!(
            rel < 0.05,
            "{name}: {changes} changes, expected about {expected}"
        );
    }
}

#[test]
fn every_builtin_scenario_loads() {
    for (name, _) in BUILTIN_SCENARIOS {
        let s = Scenario::builtin(name).unwrap();
        assert_eq!(s.name, name);
    }
}

#[test]
fn wind_acts_only_where_px_is_not_positive() {
    let v = Vehicle::hexacopter();
    let env = Environment::new(&Scenario::builtin("wind").unwrap(), &v, 0);
    let inside = env.params_at(&Vector3::new(-0.1, 0.0, 1.0));
    let outside = env.params_at(&Vector3::new(0.1, 0.0, 1.0));
    assert_eq!(inside.force_ext_world(), Vector3::new(0.0, 6.0, 0.0));
    assert!(v.test_ranges().contains(&outside));
    assert_eq!(env.params_at(&Vector3::new(0.0, 0.0, 1.0)).fext_y, 6.0);
}

#[test]
fn model_error_scales_the_nominal_values() {
    let v = Vehicle::hexacopter();
    let n = v.nominal_params();
    let env = Environment::new(&Scenario::builtin("model-error").unwrap(), &v, 0);
    let e = env.params_at(&Vector3::new(-1.0, 0.0, 1.0));
    assert_eq!(e.mass, 2.0 * n.mass);
    assert_eq!(e.arm, 2.0 * n.arm);
    assert_eq!(e.cdv, 10.0 * n.cdv);
    assert_eq!(e.cdw, 10.0 * n.cdw);
    assert_eq!(e.text_x, 2.0);
}

#[test]
fn nominal_scenario_is_the_midpoint_of_the_train_ranges() {
    let v = Vehicle::hexacopter();
    let mut env = Environment::new(&Scenario::builtin("nominal").unwrap(), &v, 9);
    for _ in 0..100 {
        env.advance();
    }
    let e = env.params_at(&Vector3::new(-1.0, 0.0, 1.0));
    assert_eq!(e, v.nominal_params());
    assert!((e.mass - 1.3).abs() < 1e-15 && (e.arm - 0.165).abs() < 1e-15);
}

#[test]
fn scenario_errors_name_the_file_and_field() {
    let bad = "name = \"x\"\n[base]\nranges = \"train\"\nswitch_probability = 1.5\n";
    let err = Scenario::from_toml(bad, "x.toml").unwrap_err().to_string();
    assert!(
        err.contains("x.toml") && err.contains("base.switch_probability") && err.contains("[0, 1]"),
        "{err}"
    );
    let unknown = "name = \"x\"\n[base]\nranges = \"train\"\nswitch_probability = 0.1\n[[regions]]\nnormal = [1.0, 0.0, 0.0]\noffset_m = 0.0\nset = { wind = 3.0 }\n";
    let err = Scenario::from_toml(unknown, "y.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("y.toml:8") && err.contains("unknown field `wind`"),
        "{err}"
    );
    let negative = "name = \"x\"\n[base]\nranges = \"train\"\nswitch_probability = 0.1\n[[regions]]\nnormal = [1.0, 0.0, 0.0]\noffset_m = 0.0\nscale_nominal = { mass = -2.0 }\n";
    let err = Scenario::from_toml(negative, "z.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("z.toml")
            && err.contains("regions[0].scale_nominal.mass")
            && err.contains("> 0"),
        "{err}"
    );
    let empty = "name = \"x\"\n[base]\nranges = \"train\"\nswitch_probability = 0.1\n[[regions]]\nnormal = [1.0, 0.0, 0.0]\noffset_m = 0.0\n";
    let err = Scenario::from_toml(empty, "e.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("e.toml") && err.contains("regions[0].set") && err.contains("nothing"),
        "{err}"
    );
    let err = Scenario::resolve("windy").unwrap_err().to_string();
    assert!(
        err.contains("unknown scenario `windy`") && err.contains("model-error"),
        "{err}"
    );
}

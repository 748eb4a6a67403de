//! `sama inspect --json`: the fields of DESIGN.md §4.

mod common;

use common::{json, sama, scratch};

#[test]
fn inspect_reports_the_model_gains_and_allocation() {
    let j = json(&sama(&["inspect", "--json"]));
    assert_eq!(j["dt_plan"], 0.04);
    let shape = |k: &str| {
        (
            j[k].as_array().unwrap().len(),
            j[k][0].as_array().unwrap().len(),
        )
    };
    assert_eq!(shape("A"), (12, 12));
    assert_eq!(shape("B"), (12, 4));
    assert_eq!(shape("Q"), (12, 12));
    assert_eq!(shape("R"), (4, 4));
    assert_eq!(shape("K"), (4, 12));
    assert_eq!(shape("P"), (12, 12));
    assert_eq!(shape("allocation"), (4, 6));
    // A[3][7] = g·dt-ish coupling of pitch into v_x; B[5][0] ≈ dt / m.
    let b50 = j["B"][5][0].as_f64().unwrap();
    assert!((b50 - 0.04 / 1.3).abs() < 1e-3, "{b50}");
}

#[test]
fn inspect_takes_a_parameter_file_and_rejects_a_bad_one() {
    let dir = scratch("inspect_params");
    let good = dir.join("heavy.toml");
    std::fs::write(&good, "mass = 2.6\njx = 8.2e-3\njy = 8.2e-3\njz = 1.25e-2\ncdv = 1.0\ncdw = 1e-3\narm = 0.33\nfext_x = 0.0\nfext_y = 0.0\nfext_z = 0.0\ntext_x = 2.0\ntext_y = 0.0\ntext_z = 0.0\n").unwrap();
    let j = json(&sama(&[
        "inspect",
        "--params",
        good.to_str().unwrap(),
        "--json",
    ]));
    assert!((j["B"][5][0].as_f64().unwrap() - 0.04 / 2.6).abs() < 1e-3);
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "mass = -1.0\njx = 8.2e-3\njy = 8.2e-3\njz = 1.25e-2\ncdv = 1.0\ncdw = 1e-3\narm = 0.33\nfext_x = 0.0\nfext_y = 0.0\nfext_z = 0.0\ntext_x = 2.0\ntext_y = 0.0\ntext_z = 0.0\n").unwrap();
    let out = sama(&["inspect", "--params", bad.to_str().unwrap(), "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("`mass`") && err.contains("> 0"),
        "{err}"
    );
}

//! Discretization and LQR against scipy (`testdata/scipy_reference.json`, made by
//! `tools/scipy_reference.py`; the file records the scipy and numpy versions).
#![allow(non_snake_case)]

use nalgebra::SMatrix;
use sama_control::{hover_jacobian, lqr, solve_dare, zero_order_hold, ContinuousModel, NU, NX};
use sama_sim::EnvParams;
use serde_json::Value;

fn reference() -> Value {
    let text = include_str!("../../../testdata/scipy_reference.json");
    serde_json::from_str(text).expect("reference JSON parses")
}

fn matrix<const R: usize, const C: usize>(v: &Value) -> SMatrix<f64, R, C> {
    let rows = v.as_array().expect("array of rows");
    assert_eq!(rows.len(), R);
    SMatrix::from_fn(|i, j| rows[i][j].as_f64().expect("number"))
}

/// Largest entry-wise difference relative to the largest entry of the reference.
fn rel_err<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) -> f64 {
    (a - b).abs().max() / b.abs().max()
}

fn params(v: &Value) -> EnvParams {
    let get = |k: &str| v[k].as_f64().expect("param");
    EnvParams::from_array(EnvParams::NAMES.map(get))
}

#[test]
fn reference_file_names_its_tools() {
    let r = reference();
    assert!(r["scipy"].as_str().is_some_and(|s| !s.is_empty()));
    assert!(r["numpy"].as_str().is_some_and(|s| !s.is_empty()));
    assert!(r["cases"].as_array().expect("cases").len() >= 12);
}

#[test]
fn hover_jacobian_matches_the_reference_model() {
    for case in reference()["cases"].as_array().expect("cases") {
        let m = hover_jacobian(&params(&case["params"]));
        assert!(
            rel_err(&m.A, &matrix::<NX, NX>(&case["A_c"])) < 1e-15,
            "{}",
            case["name"]
        );
        assert!(
            rel_err(&m.B, &matrix::<NX, NU>(&case["B_c"])) < 1e-15,
            "{}",
            case["name"]
        );
    }
}

#[test]
fn zero_order_hold_matches_scipy_expm() {
    for case in reference()["cases"].as_array().expect("cases") {
        let model = ContinuousModel {
            A: matrix(&case["A_c"]),
            B: matrix(&case["B_c"]),
        };
        let d = zero_order_hold(&model, case["dt"].as_f64().expect("dt"));
        let (ea, eb) = (
            rel_err(&d.A, &matrix::<NX, NX>(&case["A_d"])),
            rel_err(&d.B, &matrix::<NX, NU>(&case["B_d"])),
        );
        assert!(
            ea < 1e-13 && eb < 1e-13,
            "{}: A {ea:e}, B {eb:e}",
            case["name"]
        );
        eprintln!("{}: expm rel. error A {ea:.1e}, B {eb:.1e}", case["name"]);
    }
}

#[test]
fn lqr_matches_scipy_solve_discrete_are() {
    for case in reference()["cases"].as_array().expect("cases") {
        let A: SMatrix<f64, NX, NX> = matrix(&case["A_d"]);
        let B: SMatrix<f64, NX, NU> = matrix(&case["B_d"]);
        let diag = |k: &str| -> Vec<f64> {
            case[k]
                .as_array()
                .expect("diag")
                .iter()
                .map(|x| x.as_f64().expect("number"))
                .collect()
        };
        let Q = SMatrix::<f64, NX, NX>::from_diagonal(&SMatrix::from_vec(diag("Q_diag")));
        let R = SMatrix::<f64, NU, NU>::from_diagonal(&SMatrix::from_vec(diag("R_diag")));
        let (K, P) = lqr(&A, &B, &Q, &R).expect("solves");
        let (ep, ek) = (
            rel_err(&P, &matrix::<NX, NX>(&case["P"])),
            rel_err(&K, &matrix::<NU, NX>(&case["K"])),
        );
        assert!(
            ep < 1e-8 && ek < 1e-8,
            "{}: P {ep:e}, K {ek:e}",
            case["name"]
        );
        eprintln!("{}: DARE rel. error P {ep:.1e}, K {ek:.1e}", case["name"]);
        let P2 = solve_dare(&A, &B, &Q, &R).expect("solves");
        assert_eq!(P, P2);
    }
}

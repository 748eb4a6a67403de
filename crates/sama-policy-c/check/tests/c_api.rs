//! The C interface against the Rust API: a C program (`check.c`) flies `sama`, a Phase-1
//! policy and SA through `sama_policy.h`, and its outputs equal `sama_policy::Policy`'s bit
//! for bit; every status code is reached with the arguments that should give it.

// The C interface is called through raw pointers.
#![allow(unsafe_code)]

use core::ffi::c_char;
use sama_learn::features::{RefFrame, N_ENV, N_OBS, N_REF, N_STATE};
use sama_learn::weights::{Architecture, PhiInput, PhiWeights, PolicyWeights};
use sama_policy::{History, Policy};
use sama_policy_c::*;
use sama_policy_c_check::{sama_c_check, sama_c_sizeof_history, sama_c_sizeof_policy};
use sama_sim::process::{seeded_rng, uniform};

const N_ACT: usize = 6;
const STEPS: usize = 600;

/// A policy with non-trivial normalizations: `latent` 0 is SA, `phi` adds the adaptation
/// module (residual-force rows).
fn weights(latent: usize, phi: bool) -> Vec<u8> {
    let mut rng = seeded_rng(11, latent as u64 + 2 * phi as u64);
    let arch = Architecture {
        n_act: N_ACT,
        n_latent: latent,
        pi_hidden: 64,
        mu_hidden: 32,
    };
    let mut w = PolicyWeights::init(&arch, RefFrame::Heading, "test", &mut rng);
    for j in 0..N_OBS {
        w.obs_norm.mean[j] = uniform(&mut rng, -0.5, 0.5) as f32;
        w.obs_norm.std[j] = uniform(&mut rng, 0.2, 2.0) as f32;
    }
    for j in 0..N_ACT {
        w.act_norm.mean[j] = uniform(&mut rng, 2.0, 4.0) as f32;
        w.act_norm.std[j] = uniform(&mut rng, 0.5, 1.5) as f32;
    }
    if phi {
        w.env_norm.mean[0] = 1.3;
        w.phi = Some(PhiWeights::init(
            PhiInput::PairsForce.row_len(N_ACT),
            latent,
            None,
            &mut rng,
        ));
        w.phi_input = PhiInput::PairsForce;
    }
    w.to_safetensors()
}

/// A random flight: states a random walk, windows and applied thrusts anywhere in range, e
/// inside the training ranges' scale.
struct Flight {
    xs: Vec<f32>,
    windows: Vec<f32>,
    applied: Vec<f32>,
    e: [f32; N_ENV],
}

fn flight() -> Flight {
    let mut rng = seeded_rng(12, 0);
    let mut x = [0.0f32; N_STATE];
    x.iter_mut()
        .for_each(|v| *v = uniform(&mut rng, -1.0, 1.0) as f32);
    let (mut xs, mut windows, mut applied) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..STEPS {
        x.iter_mut()
            .for_each(|v| *v += uniform(&mut rng, -5e-3, 5e-3) as f32);
        xs.extend_from_slice(&x);
        for k in 0..N_REF {
            // positions and velocities; the 6 attitude and rate entries of each point are 0
            let v = if k % N_STATE < 6 {
                uniform(&mut rng, -1.5, 1.5) as f32
            } else {
                0.0
            };
            windows.push(v);
        }
        for _ in 0..N_ACT {
            applied.push(uniform(&mut rng, 0.0, 8.0) as f32);
        }
    }
    let mut e = [0.0f32; N_ENV];
    e.iter_mut()
        .for_each(|v| *v = uniform(&mut rng, 0.05, 1.5) as f32);
    Flight {
        xs,
        windows,
        applied,
        e,
    }
}

/// ẑ (or z) and the thrusts at every step through the Rust API.
fn fly_rust(bytes: &[u8], f: &Flight) -> (Vec<f32>, Vec<f32>) {
    let p = Policy::from_bytes(bytes).unwrap();
    let (nz, na) = (p.n_latent(), p.n_act());
    let mut hist = Box::new(History::new());
    let mut z = vec![0.0f32; nz];
    if p.has_phi() {
        p.phi_reset(&mut hist, &f.xs[..N_STATE]);
    } else if nz > 0 {
        p.encode(&f.e, &mut z);
    }
    let (mut zs, mut thrusts) = (Vec::new(), Vec::new());
    let mut o = vec![0.0f32; N_OBS];
    for t in 0..STEPS {
        let x = &f.xs[N_STATE * t..N_STATE * (t + 1)];
        if p.has_phi() {
            p.phi_estimate(&hist, &mut z);
        }
        sama_policy::observation(x, &f.windows[N_REF * t..], p.ref_frame(), &mut o);
        let mut a = vec![0.0f32; na];
        p.act(&o, &z, &mut a);
        zs.extend_from_slice(&z);
        thrusts.extend_from_slice(&a);
        if p.has_phi() {
            p.phi_push(&mut hist, x, &f.applied[na * t..na * (t + 1)]);
        }
    }
    (zs, thrusts)
}

/// The same through `check.c`.
fn fly_c(bytes: &[u8], f: &Flight, latent: usize) -> Result<(Vec<f32>, Vec<f32>), String> {
    let mut zs = vec![f32::NAN; latent * STEPS];
    let mut thrusts = vec![f32::NAN; N_ACT * STEPS];
    let mut msg = [0u8; 200];
    // SAFETY: every array has the length `check.c` reads or writes.
    let s = unsafe {
        sama_c_check(
            bytes.as_ptr(),
            bytes.len(),
            f.xs.as_ptr(),
            f.windows.as_ptr(),
            f.applied.as_ptr(),
            f.e.as_ptr(),
            STEPS,
            zs.as_mut_ptr(),
            thrusts.as_mut_ptr(),
            msg.as_mut_ptr() as *mut c_char,
            msg.len(),
        )
    };
    if s != SAMA_OK {
        let end = msg.iter().position(|b| *b == 0).unwrap_or(msg.len());
        return Err(format!(
            "status {s}: {}",
            String::from_utf8_lossy(&msg[..end])
        ));
    }
    Ok((zs, thrusts))
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn the_c_interface_flies_sama_a_phase1_policy_and_sa_with_the_rust_apis_bits() {
    assert_eq!(unsafe { sama_c_sizeof_policy() }, size_of::<SamaPolicy>());
    assert_eq!(unsafe { sama_c_sizeof_history() }, size_of::<SamaHistory>());
    let f = flight();
    for (latent, phi) in [(8, true), (8, false), (0, false)] {
        let bytes = weights(latent, phi);
        let (z_r, a_r) = fly_rust(&bytes, &f);
        let (z_c, a_c) = fly_c(&bytes, &f, latent).unwrap();
        assert!(
            a_r.iter().all(|v| v.is_finite()) && a_r.iter().any(|v| *v != a_r[0]),
            "a flight that tests something"
        );
        if phi {
            // ẑ moves with the history
            assert!(z_r[..latent] != z_r[latent * (STEPS - 1)..]);
        }
        assert!(same_bits(&z_r, &z_c), "z, latent {latent}, phi {phi}");
        assert!(same_bits(&a_r, &a_c), "thrusts, latent {latent}, phi {phi}");
    }
}

/// A `sama_policy_t` initialized from `bytes`.
fn init(bytes: &[u8]) -> Box<SamaPolicy> {
    let mut p = Box::new(SamaPolicy::zeroed());
    let s = unsafe {
        sama_policy_init(
            &mut *p,
            bytes.as_ptr(),
            bytes.len(),
            std::ptr::null_mut(),
            0,
        )
    };
    assert_eq!(s, SAMA_OK);
    p
}

#[test]
fn every_status_comes_from_the_arguments_that_should_give_it() {
    let bytes = weights(8, true);
    let null = std::ptr::null_mut();
    let x = [0.1f32; N_STATE];
    let (mut z, mut a, mut o) = ([0.0f32; 8], [0.0f32; N_ACT], [0.0f32; N_OBS]);
    let window = [0.0f32; N_REF];
    unsafe {
        // a file that is not one: the message names the rule
        let mut p = Box::new(SamaPolicy::zeroed());
        let mut msg = [0xffu8; 120];
        let s = sama_policy_init(&mut *p, bytes.as_ptr(), 100, msg.as_mut_ptr() as _, 120);
        assert_eq!(s, SAMA_ERR_FILE);
        let text = std::ffi::CStr::from_bytes_until_nul(&msg)
            .unwrap()
            .to_str()
            .unwrap();
        assert!(text.contains("header"), "{text}");
        // a failed init over an initialized policy leaves it unusable (what the host build
        // allocated for the first is leaked, as the header says of an init without release)
        let mut q = init(&bytes);
        assert_eq!(sama_policy_n_act(&*q), N_ACT as i32);
        let s = sama_policy_init(&mut *q, bytes.as_ptr(), 100, null as _, 0);
        assert_eq!(s, SAMA_ERR_FILE);
        assert_eq!(sama_policy_n_act(&*q), SAMA_ERR_UNINIT);
        // a message buffer too short is cut, NUL-terminated
        let mut short = [0xffu8; 8];
        let s = sama_policy_init(&mut *p, bytes.as_ptr(), 100, short.as_mut_ptr() as _, 8);
        assert_eq!(s, SAMA_ERR_FILE);
        assert_eq!(short[7], 0);
        assert_eq!(&short[..7], &text.as_bytes()[..7]);

        // NULL, misaligned, uninitialized
        assert_eq!(
            sama_policy_init(null, bytes.as_ptr(), bytes.len(), null as _, 0),
            SAMA_ERR_NULL
        );
        assert_eq!(
            sama_policy_init(&mut *p, std::ptr::null(), 10, null as _, 0),
            SAMA_ERR_NULL
        );
        let zeroed = SamaPolicy::zeroed();
        assert_eq!(sama_policy_n_latent(&zeroed), SAMA_ERR_UNINIT);
        let mut raw = vec![0u64; SAMA_POLICY_STORAGE / 8 + 1];
        let off = (raw.as_mut_ptr() as *mut u8).add(4) as *mut SamaPolicy;
        assert_eq!(
            sama_policy_init(off, bytes.as_ptr(), bytes.len(), null as _, 0),
            SAMA_ERR_ALIGN
        );

        let p = init(&bytes);
        assert_eq!(sama_policy_n_act(&*p), N_ACT as i32);
        assert_eq!(sama_policy_n_latent(&*p), 8);
        assert_eq!(sama_policy_has_phi(&*p), 1);
        assert_eq!(
            sama_policy_observation(&*p, x.as_ptr(), std::ptr::null(), o.as_mut_ptr()),
            SAMA_ERR_NULL
        );
        assert_eq!(
            sama_policy_observation(&*p, x.as_ptr(), window.as_ptr(), o.as_mut_ptr()),
            SAMA_OK
        );
        // arrays shorter than the policy's
        assert_eq!(
            sama_policy_act(&*p, o.as_ptr(), z.as_ptr(), 7, a.as_mut_ptr(), N_ACT),
            SAMA_ERR_LEN
        );
        assert_eq!(
            sama_policy_act(&*p, o.as_ptr(), z.as_ptr(), 8, a.as_mut_ptr(), N_ACT - 1),
            SAMA_ERR_LEN
        );
        assert_eq!(
            sama_policy_act(&*p, o.as_ptr(), std::ptr::null(), 8, a.as_mut_ptr(), N_ACT),
            SAMA_ERR_NULL
        );
        assert_eq!(
            sama_policy_act(&*p, o.as_ptr(), z.as_ptr(), 8, a.as_mut_ptr(), N_ACT),
            SAMA_OK
        );
        let e = [1.0f32; N_ENV];
        assert_eq!(
            sama_policy_encode(&*p, e.as_ptr(), z.as_mut_ptr(), 4),
            SAMA_ERR_LEN
        );
        assert_eq!(
            sama_policy_encode(&*p, e.as_ptr(), z.as_mut_ptr(), 8),
            SAMA_OK
        );

        // the history: not reset, then reset
        let mut h = Box::new(SamaHistory::zeroed());
        assert_eq!(
            sama_phi_estimate(&*p, &*h, z.as_mut_ptr(), 8),
            SAMA_ERR_UNINIT
        );
        assert_eq!(
            sama_phi_push(&*p, &mut *h, x.as_ptr(), a.as_ptr(), N_ACT),
            SAMA_ERR_UNINIT
        );
        assert_eq!(sama_phi_reset(&*p, &mut *h, x.as_ptr()), SAMA_OK);
        assert_eq!(sama_phi_estimate(&*p, &*h, z.as_mut_ptr(), 8), SAMA_OK);
        assert_eq!(
            sama_phi_push(&*p, &mut *h, x.as_ptr(), a.as_ptr(), N_ACT - 1),
            SAMA_ERR_LEN
        );
        assert_eq!(
            sama_phi_push(&*p, &mut *h, x.as_ptr(), a.as_ptr(), N_ACT),
            SAMA_OK
        );
        assert_eq!(sama_phi_estimate(&*p, &*h, z.as_mut_ptr(), 7), SAMA_ERR_LEN);

        // phi on a policy without it
        let sa = init(&weights(0, false));
        assert_eq!(sama_policy_n_latent(&*sa), 0);
        assert_eq!(sama_policy_has_phi(&*sa), 0);
        assert_eq!(sama_phi_reset(&*sa, &mut *h, x.as_ptr()), SAMA_ERR_NO_PHI);
        assert_eq!(
            sama_policy_act(&*sa, o.as_ptr(), std::ptr::null(), 0, a.as_mut_ptr(), N_ACT),
            SAMA_OK
        );

        // released: unusable, and a second release says so
        let mut p = p;
        assert_eq!(sama_policy_release(&mut *p), SAMA_OK);
        assert_eq!(sama_policy_n_act(&*p), SAMA_ERR_UNINIT);
        assert_eq!(sama_policy_release(&mut *p), SAMA_ERR_UNINIT);
    }
}

#[test]
fn the_headers_constants_are_the_librarys() {
    let header = include_str!("../../include/sama_policy.h");
    let define = |name: &str| -> i64 {
        let line = header
            .lines()
            .find(|l| l.starts_with(&format!("#define {name} ")))
            .unwrap_or_else(|| panic!("{name} not in the header"));
        let value = line[format!("#define {name} ").len()..]
            .split("/*")
            .next()
            .unwrap()
            .trim()
            .trim_start_matches('(')
            .trim_end_matches(')');
        match value.split_once('*') {
            Some((a, b)) => a.trim().parse::<i64>().unwrap() * b.trim().parse::<i64>().unwrap(),
            None => value.parse().unwrap(),
        }
    };
    for (name, v) in [
        ("SAMA_N_STATE", N_STATE as i64),
        ("SAMA_N_REF", N_REF as i64),
        ("SAMA_N_OBS", N_OBS as i64),
        ("SAMA_N_ENV", N_ENV as i64),
        ("SAMA_OK", SAMA_OK as i64),
        ("SAMA_ERR_NULL", SAMA_ERR_NULL as i64),
        ("SAMA_ERR_ALIGN", SAMA_ERR_ALIGN as i64),
        ("SAMA_ERR_UNINIT", SAMA_ERR_UNINIT as i64),
        ("SAMA_ERR_FILE", SAMA_ERR_FILE as i64),
        ("SAMA_ERR_LEN", SAMA_ERR_LEN as i64),
        ("SAMA_ERR_NO_PHI", SAMA_ERR_NO_PHI as i64),
        ("SAMA_POLICY_STORAGE", SAMA_POLICY_STORAGE as i64),
        ("SAMA_HISTORY_STORAGE", SAMA_HISTORY_STORAGE as i64),
    ] {
        assert_eq!(define(name), v, "{name}");
    }
}

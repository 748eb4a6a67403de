//! phi three ways: burn's stride-4 network on whole windows (the paper's, as PyTorch computes
//! it), the dilated chunk form training uses, and `sama-policy`'s incremental form that flies.

use burn::tensor::{Tensor, TensorData};
use rand::RngCore;
use sama_learn::features::{RefFrame, N_STATE};
use sama_learn::net::{training_device, PhiNet, PHI_SPAN};
use sama_learn::phase2::Rollouts;
use sama_learn::weights::{Architecture, PhiWeights, PolicyWeights};
use sama_policy::{History, Policy, PHI_HISTORY};
use sama_sim::process::{seeded_rng, uniform};

const N_ACT: usize = 6;
const D: usize = N_STATE + N_ACT;
const T: usize = 700;

/// A policy with phi and non-trivial normalizations, and a random episode of (x, a).
fn setup() -> (PolicyWeights, Vec<[f32; N_STATE]>, Vec<[f32; N_ACT]>) {
    let mut rng = seeded_rng(7, 1);
    let arch = Architecture {
        n_act: N_ACT,
        n_latent: 8,
        pi_hidden: 64,
        mu_hidden: 32,
    };
    let mut w = PolicyWeights::init(&arch, RefFrame::Heading, "test", &mut rng);
    for j in 0..N_STATE {
        w.obs_norm.mean[j] = uniform(&mut rng, -1.0, 1.0) as f32;
        w.obs_norm.std[j] = uniform(&mut rng, 0.2, 2.0) as f32;
    }
    for j in 0..N_ACT {
        w.act_norm.mean[j] = uniform(&mut rng, 2.0, 4.0) as f32;
        w.act_norm.std[j] = uniform(&mut rng, 0.5, 1.5) as f32;
    }
    w.phi = Some(PhiWeights::init(N_ACT, 8, &mut rng));
    let mut xs = Vec::new();
    let mut acts = Vec::new();
    for _ in 0..T {
        let mut x = [0.0f32; N_STATE];
        x.iter_mut()
            .for_each(|v| *v = uniform(&mut rng, -2.0, 2.0) as f32);
        let mut a = [0.0f32; N_ACT];
        a.iter_mut()
            .for_each(|v| *v = uniform(&mut rng, 0.0, 8.0) as f32);
        xs.push(x);
        acts.push(a);
    }
    let _ = rng.next_u64();
    (w, xs, acts)
}

/// The normalized rows u_t and the fill row, as the policy builds them.
fn rows(
    policy: &Policy<Vec<u8>>,
    xs: &[[f32; N_STATE]],
    acts: &[[f32; N_ACT]],
) -> (Vec<f32>, Vec<f32>) {
    let mut fill = vec![0.0f32; D];
    policy.phi_input(&xs[0], None, &mut fill);
    let mut u = vec![0.0f32; T * D];
    for t in 0..T {
        policy.phi_input(&xs[t], Some(&acts[t]), &mut u[t * D..(t + 1) * D]);
    }
    (fill, u)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn incremental_phi_equals_burn_on_whole_windows_and_chunks() {
    let (w, xs, acts) = setup();
    let policy = Policy::from_bytes(w.to_safetensors()).expect("valid policy");
    assert!(policy.has_phi());
    // incremental: ẑ_t before pushing step t
    let mut hist = Box::new(History::new());
    policy.phi_reset(&mut hist, &xs[0]);
    let mut inc = vec![0.0f32; T * 8];
    for t in 0..T {
        policy.phi_estimate(&hist, &mut inc[t * 8..(t + 1) * 8]);
        policy.phi_push(&mut hist, &xs[t], &acts[t]);
    }
    let (fill, u) = rows(&policy, &xs, &acts);
    let device = training_device();
    let net = PhiNet::from_weights(w.phi.as_ref().expect("phi"), &device);

    // whole windows, newest row first, the fill before step 0
    let ts = [0usize, 1, 5, 63, 339, 340, 341, 399, 400, 401, 555, T - 1];
    let mut win = Vec::with_capacity(ts.len() * PHI_HISTORY * D);
    for &t in &ts {
        for i in 0..PHI_HISTORY {
            let tau = t as isize - 1 - i as isize;
            if tau < 0 {
                win.extend_from_slice(&fill);
            } else {
                win.extend_from_slice(&u[tau as usize * D..(tau as usize + 1) * D]);
            }
        }
    }
    let x = Tensor::<3>::from_data(TensorData::new(win, [ts.len(), PHI_HISTORY, D]), &device);
    let full: Vec<f32> = net
        .forward_windows(x)
        .into_data()
        .try_to_vec()
        .expect("f32");
    let mut worst = 0.0f32;
    for (k, &t) in ts.iter().enumerate() {
        worst = worst.max(max_diff(
            &full[k * 8..(k + 1) * 8],
            &inc[t * 8..(t + 1) * 8],
        ));
    }
    assert!(worst <= 1e-5, "incremental vs burn whole windows: {worst}");
    let scale = full.iter().map(|v| v.abs()).fold(0.0, f32::max);
    assert!(scale > 1e-3, "the outputs are not all ~0 ({scale})");

    // chunks: the rows of rollouts stored as training stores them
    let mut data = Rollouts::new(D);
    let z: Vec<f32> = (0..T * 8).map(|k| k as f32).collect();
    data.push(&fill, &u, &z);
    for (t0, b) in [(0usize, 64usize), (300, 64), (T - 100, 100), (17, 1)] {
        let (mut r, mut zz) = (Vec::new(), Vec::new());
        data.chunk(0, t0, b, &mut r, &mut zz);
        assert_eq!(r.len(), (b + PHI_SPAN - 1) * D);
        let x = Tensor::<3>::from_data(TensorData::new(r, [1, b + PHI_SPAN - 1, D]), &device);
        let out: Vec<f32> = net.forward_chunks(x).into_data().try_to_vec().expect("f32");
        for uix in 0..b {
            let t = t0 + b - 1 - uix;
            // the targets line up with the windows
            assert_eq!(zz[uix * 8], (t * 8) as f32);
            let d = max_diff(&out[uix * 8..(uix + 1) * 8], &inc[t * 8..(t + 1) * 8]);
            assert!(d <= 1e-5, "chunk ({t0}, {b}) window t = {t}: {d}");
        }
    }
}

#[test]
fn phi_round_trips_and_bad_phi_is_refused() {
    let (w, _, _) = setup();
    let bytes = w.to_safetensors();
    let back = PolicyWeights::from_safetensors(&bytes, "w.safetensors", None).expect("reads");
    assert_eq!(back, w);
    assert_eq!(back.to_safetensors(), bytes);
    // a phi of another width is named, with the rule
    let mut bad = w.clone();
    bad.phi.as_mut().expect("phi").head = sama_learn::weights::Dense {
        n_in: 64,
        n_out: 8,
        weight: vec![0.0; 64 * 8],
        bias: vec![0.0; 8],
    };
    let err = PolicyWeights::from_safetensors(&bad.to_safetensors(), "w.safetensors", None)
        .expect_err("refused");
    let msg = err.to_string();
    assert!(
        msg.contains("w.safetensors") && msg.contains("phi.head.weight"),
        "{msg}"
    );
    let err = Policy::from_bytes(bad.to_safetensors()).expect_err("refused");
    assert_eq!(err.name, "phi.head.weight");
}

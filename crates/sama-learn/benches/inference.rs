//! Criterion benchmarks of the onboard inference (`sama-policy`) at the paper's sizes: one pi
//! forward pass, one incremental phi step (push + estimate) on the paper's rows and on the
//! default's (the split residual force, the angular acceleration and the skip path), and phi
//! over a whole window the way PyTorch computes it (burn, for comparison).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use burn::tensor::{Tensor, TensorData};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use sama_learn::features::{RefFrame, N_OBS};
use sama_learn::net::{training_device, PhiNet};
use sama_learn::weights::{Architecture, PhiInput, PhiWeights, PolicyWeights};
use sama_policy::{History, Policy};
use sama_sim::process::seeded_rng;

fn weights(n_latent: usize) -> PolicyWeights {
    let mut rng = seeded_rng(0, 0);
    let arch = Architecture {
        n_act: 6,
        n_latent,
        pi_hidden: 256,
        mu_hidden: 128,
    };
    let mut w = PolicyWeights::init(&arch, RefFrame::Heading, "bench", &mut rng);
    if n_latent > 0 {
        w.phi = Some(PhiWeights::init(18, n_latent, None, &mut rng));
    }
    w
}

fn inference(c: &mut Criterion) {
    let sama = Policy::from_bytes(weights(8).to_safetensors()).expect("valid");
    let sa = Policy::from_bytes(weights(0).to_safetensors()).expect("valid");
    let o: Vec<f32> = (0..N_OBS).map(|i| (i as f32 * 0.37).sin()).collect();
    let x: Vec<f32> = (0..12).map(|i| (i as f32 * 0.7).cos()).collect();
    let a = [3.0f32, 3.1, 2.9, 3.2, 3.0, 2.8];
    let mut out = [0.0f32; 6];
    let mut z = [0.0f32; 8];
    c.bench_function("pi_with_latent", |b| {
        b.iter(|| sama.act(black_box(&o), black_box(&z), &mut out))
    });
    c.bench_function("pi_sa", |b| {
        b.iter(|| sa.act(black_box(&o), black_box(&z), &mut out))
    });
    let mut hist = Box::new(History::new());
    sama.phi_reset(&mut hist, &x);
    c.bench_function("phi_incremental_step", |b| {
        b.iter(|| {
            sama.phi_push(&mut hist, black_box(&x), black_box(&a));
            sama.phi_estimate(&hist, &mut z);
        })
    });
    // the default's phi: 25-entry rows, each with f̂ split and its force ring for the skip path
    let mut w = weights(8);
    let input = PhiInput::PairsSplitForceAlpha;
    let skip_at = input.force_at(6);
    w.phi = Some(PhiWeights::init(
        input.row_len(6),
        8,
        skip_at,
        &mut seeded_rng(0, 1),
    ));
    w.phi_input = input;
    let default = Policy::from_bytes(w.to_safetensors()).expect("valid");
    let mut hist = Box::new(History::new());
    default.phi_reset(&mut hist, &x);
    default.phi_push(&mut hist, &x, &a);
    c.bench_function("phi_incremental_step_default", |b| {
        b.iter(|| {
            default.phi_push(&mut hist, black_box(&x), black_box(&a));
            default.phi_estimate(&hist, &mut z);
        })
    });
    let device = training_device();
    let net = PhiNet::from_weights(weights(8).phi.as_ref().expect("phi"), &device);
    let win: Vec<f32> = (0..400 * 18).map(|i| (i as f32 * 0.01).sin()).collect();
    c.bench_function("phi_whole_window_burn", |b| {
        b.iter(|| {
            let t = Tensor::<3>::from_data(TensorData::new(win.clone(), [1, 400, 18]), &device);
            net.forward_windows(t).into_data()
        })
    });
}

criterion_group!(benches, inference);
criterion_main!(benches);

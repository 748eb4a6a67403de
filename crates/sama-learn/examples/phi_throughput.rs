//! Phase-2 training throughput of burn-flex on phi: windows per second for chunked minibatches
//! (chunks × consecutive windows, `PhiNet::forward_chunks`) against whole windows.
use burn::tensor::{Tensor, TensorData};
use rand::RngCore;
use sama_learn::net::{training_device, PhiNet, PhiTrainer, PHI_SPAN};
use sama_learn::weights::PhiWeights;
use std::time::Instant;

fn main() {
    let mut rng = sama_sim::process::seeded_rng(0, 0);
    let w = PhiWeights::init(18, 8, None, &mut rng);
    let d = 18;
    let mut mk = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|_| (rng.next_u32() as f32 / u32::MAX as f32) - 0.5)
            .collect()
    };
    for (chunks, b) in [
        (1usize, 512usize),
        (2, 256),
        (4, 128),
        (8, 64),
        (16, 32),
        (32, 16),
    ] {
        let mut t = PhiTrainer::new(&w, 1e-3, None).expect("trainer");
        let rows = mk(chunks * (b + PHI_SPAN - 1) * d);
        let z = mk(chunks * b * 8);
        let steps = 30;
        let t0 = Instant::now();
        let mut loss = 0.0;
        for _ in 0..steps {
            loss = t.step(rows.clone(), chunks, d, z.clone(), None).z;
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{chunks} chunks × {b} windows: {:.0} windows/s, {:.1} ms/step (loss {loss:.4})",
            (steps * chunks * b) as f64 / dt,
            1e3 * dt / steps as f64
        );
    }
    // the default minibatch with the `pi-sensitivity` loss's metric M (here I: the cost only)
    {
        let mut t = PhiTrainer::new(&w, 1e-3, None).expect("trainer");
        let eye: Vec<f32> = (0..64)
            .map(|k| if k % 9 == 0 { 1.0 } else { 0.0 })
            .collect();
        t.set_metric(&eye, 8);
        let (chunks, b) = (4, 128);
        let rows = mk(chunks * (b + PHI_SPAN - 1) * d);
        let z = mk(chunks * b * 8);
        let steps = 30;
        let t0 = Instant::now();
        for _ in 0..steps {
            t.step(rows.clone(), chunks, d, z.clone(), None);
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "4 chunks × 128 windows, loss with a metric M: {:.0} windows/s, {:.1} ms/step",
            (steps * chunks * b) as f64 / dt,
            1e3 * dt / steps as f64
        );
    }
    // forward only, whole windows vs one chunk (inference cost of the two forms)
    let device = training_device();
    let net = PhiNet::from_weights(&w, &device);
    let n = 64;
    let win = mk(n * 400 * d);
    let t0 = Instant::now();
    for _ in 0..5 {
        let x = Tensor::<3>::from_data(TensorData::new(win.clone(), [n, 400, d]), &device);
        let _ = net.forward_windows(x).into_data();
    }
    println!(
        "forward, whole windows: {:.0} windows/s",
        (5 * n) as f64 / t0.elapsed().as_secs_f64()
    );
}

//! Times the onboard inference on a run's weights: one pi forward pass (with the latent) and
//! one incremental phi step, median over 20 000 calls (no other dependency, so it also builds
//! quickly with other RUSTFLAGS, e.g. `-C target-cpu=native`).
//!
//! `cargo run --release -p sama-policy --example time_act -- RUN_DIR/weights.safetensors` (the
//! portable kernel: SSE2 on x86-64), and with `--features std` (the AVX kernel where the CPU
//! has it, as `sama` runs it).

use std::time::Instant;

use sama_policy::{zero_by_construction, History, Policy, N_OBS};

fn median_us(mut f: impl FnMut()) -> f64 {
    for _ in 0..2000 {
        f();
    }
    let mut t: Vec<f64> = (0..20_000)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() -> Result<(), String> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: time_act WEIGHTS.safetensors")?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    let p = Policy::from_bytes(&bytes[..]).map_err(|e| format!("{path}: {e}"))?;
    // an observation as `observation` builds it: the window's attitudes and rates are 0
    let o: Vec<f32> = (0..N_OBS)
        .map(|i| {
            if zero_by_construction(i) {
                0.0
            } else {
                (i as f32 * 0.37).sin()
            }
        })
        .collect();
    let x: Vec<f32> = (0..12).map(|i| (i as f32 * 0.7).cos()).collect();
    let a = vec![3.0f32; p.n_act()];
    let mut z = vec![0.0f32; p.n_latent()];
    let mut out = vec![0.0f32; p.n_act()];
    println!(
        "pi: {:.2} us",
        median_us(|| p.act(std::hint::black_box(&o), &z, &mut out))
    );
    // The memory floor: one pass over all the file's bytes (for an SA file, pi's weights and the
    // normalization), summed as integers in 32 lanes, so that only the reading costs.
    let floor = median_us(|| {
        let mut acc = [0u32; 32];
        for c in std::hint::black_box(&bytes[..]).as_chunks::<128>().0 {
            for (i, a) in acc.iter_mut().enumerate() {
                *a = a.wrapping_add(u32::from_le_bytes([
                    c[4 * i],
                    c[4 * i + 1],
                    c[4 * i + 2],
                    c[4 * i + 3],
                ]));
            }
        }
        std::hint::black_box(acc);
    });
    println!(
        "reading the file's {} KB once: {floor:.2} us",
        bytes.len() / 1024
    );
    if p.has_phi() {
        let mut h = Box::new(History::new());
        p.phi_reset(&mut h, &x);
        println!(
            "phi step (push + estimate): {:.2} us",
            median_us(|| {
                p.phi_push(&mut h, std::hint::black_box(&x), &a);
                p.phi_estimate(&h, &mut z);
            })
        );
    }
    Ok(())
}

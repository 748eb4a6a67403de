//! Phase-1 training throughput of burn-flex on pi+mu: samples per second at several batch sizes.
use rand::RngCore;
use sama_learn::features::{RefFrame, N_ENV, N_OBS};
use sama_learn::net::Trainer;
use sama_learn::weights::{Architecture, PolicyWeights};
use std::time::Instant;

fn main() {
    let mut rng = sama_sim::process::seeded_rng(0, 0);
    let arch = Architecture {
        n_act: 6,
        n_latent: 8,
        pi_hidden: 256,
        mu_hidden: 128,
    };
    let w = PolicyWeights::init(&arch, RefFrame::Relative, "probe", &mut rng);
    for batch in [64usize, 128, 256, 512, 1024] {
        let mut t = Trainer::new(&w, 1e-3);
        let mk = |n: usize, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
            (0..n)
                .map(|_| (rng.next_u32() as f32 / u32::MAX as f32) - 0.5)
                .collect()
        };
        let (o, e, a) = (
            mk(batch * N_OBS, &mut rng),
            mk(batch * N_ENV, &mut rng),
            mk(batch * 6, &mut rng),
        );
        let steps = (40_000 / batch).max(10);
        let t0 = Instant::now();
        let mut loss = 0.0;
        for _ in 0..steps {
            loss = t.step(o.clone(), e.clone(), a.clone(), batch);
        }
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "batch {batch}: {:.0} samples/s ({steps} steps, loss {loss:.4})",
            (steps * batch) as f64 / dt
        );
    }
}

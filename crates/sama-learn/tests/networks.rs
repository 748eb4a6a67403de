//! The plain f32 forward pass equals burn's; the safetensors file round-trips; bad files are
//! refused with the file and the rule.

use burn::tensor::{Tensor, TensorData};
use sama_learn::features::{RefFrame, N_ENV, N_OBS};
use sama_learn::net::{training_device, PolicyNet};
use sama_learn::weights::{Architecture, Normalizer, PolicyWeights};
use sama_sim::process::{seeded_rng, uniform};

fn arch(n_latent: usize) -> Architecture {
    Architecture {
        n_act: 6,
        n_latent,
        pi_hidden: 64,
        mu_hidden: 32,
    }
}

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = seeded_rng(seed, 1);
    (0..n)
        .map(|_| uniform(&mut rng, -2.0, 2.0) as f32)
        .collect()
}

#[test]
fn plain_forward_equals_burn() {
    for latent in [8, 0] {
        let mut rng = seeded_rng(3, 0);
        let w = PolicyWeights::init(&arch(latent), RefFrame::Relative, "test", &mut rng);
        let rows = 5;
        let obs = random(rows * N_OBS, 1);
        let env = random(rows * N_ENV, 2);
        let device = training_device();
        let net = PolicyNet::from_weights(&w, &device);
        let out = net.forward(
            Tensor::from_data(TensorData::new(obs.clone(), [rows, N_OBS]), &device),
            Tensor::from_data(TensorData::new(env.clone(), [rows, N_ENV]), &device),
        );
        let burn: Vec<f32> = out.into_data().try_to_vec::<f32>().unwrap();
        let mut ws = w.workspace();
        let mut z = vec![0.0; latent];
        let mut a = vec![0.0; 6];
        for r in 0..rows {
            w.encode(&env[r * N_ENV..(r + 1) * N_ENV], &mut ws, &mut z);
            w.act(&obs[r * N_OBS..(r + 1) * N_OBS], &z, &mut ws, &mut a);
            for j in 0..6 {
                let d = (a[j] - burn[r * 6 + j]).abs();
                assert!(
                    d < 1e-5,
                    "latent {latent} row {r} out {j}: plain {} burn {}",
                    a[j],
                    burn[r * 6 + j]
                );
            }
        }
        // and back: the weights read from burn equal the ones written
        let mut back = w.clone();
        net.write_into(&mut back);
        assert_eq!(back, w);
    }
}

#[test]
fn safetensors_round_trip_and_bad_files() {
    let mut rng = seeded_rng(4, 0);
    let mut w = PolicyWeights::init(&arch(8), RefFrame::Relative, "sama-100-ft", &mut rng);
    w.obs_norm = Normalizer::fit(&random(10 * N_OBS, 5), N_OBS, &[0.0; N_OBS]);
    let bytes = w.to_safetensors().unwrap();
    let back = PolicyWeights::from_safetensors(&bytes, "w.safetensors", Some(&arch(8))).unwrap();
    assert_eq!(back, w);

    let err = PolicyWeights::from_safetensors(&bytes[..bytes.len() / 2], "cut.safetensors", None)
        .unwrap_err();
    assert!(err.to_string().starts_with("cut.safetensors: "), "{err}");
    let err = PolicyWeights::from_safetensors(&bytes, "w.safetensors", Some(&arch(0))).unwrap_err();
    assert!(err.to_string().contains("architecture"), "{err}");
    let err = PolicyWeights::from_safetensors(b"not a file at all", "junk.bin", None).unwrap_err();
    assert!(err.to_string().contains("junk.bin"), "{err}");
}

#[test]
fn adam_state_survives_the_checkpoint() {
    use sama_learn::net::Trainer;
    let mut rng = seeded_rng(5, 0);
    let w = PolicyWeights::init(&arch(8), RefFrame::Relative, "test", &mut rng);
    let rows = 8;
    let batch = |k: u64| {
        (
            random(rows * N_OBS, 10 + k),
            random(rows * N_ENV, 20 + k),
            random(rows * 6, 30 + k),
        )
    };
    let mut straight = Trainer::new(&w, 1e-3);
    for k in 0..3 {
        let (o, e, a) = batch(k);
        straight.step(o, e, a, rows);
    }
    let mut mid = w.clone();
    straight.write_into(&mut mid);
    let mut resumed = Trainer::resume(&mid, 1e-3, straight.optimizer_bytes().unwrap()).unwrap();
    for k in 3..5 {
        let (o, e, a) = batch(k);
        let l1 = straight.step(o.clone(), e.clone(), a.clone(), rows);
        let l2 = resumed.step(o, e, a, rows);
        assert_eq!(l1, l2, "step {k}");
    }
    let (mut w1, mut w2) = (w.clone(), w.clone());
    straight.write_into(&mut w1);
    resumed.write_into(&mut w2);
    assert!(w1 == w2, "weights after resuming Adam differ");
}

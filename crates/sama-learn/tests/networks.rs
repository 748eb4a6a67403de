//! The plain f32 forward pass equals burn's; the safetensors file round-trips; bad files are
//! refused with the file and the rule.

use burn::tensor::{Tensor, TensorData};
use sama_learn::features::{RefFrame, N_ENV, N_OBS};
use sama_learn::net::{training_device, PolicyNet};
use sama_learn::weights::{Architecture, Latent, Normalizer, PolicyWeights};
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

/// Observations with the reference window's attitudes and rates at 0, as
/// `features::observation` builds them (`sama-policy` then leaves them out of pi's first layer).
fn window_attitudes_zero(mut obs: Vec<f32>) -> Vec<f32> {
    for (i, v) in obs.iter_mut().enumerate() {
        if sama_policy::zero_by_construction(i % N_OBS) {
            *v = 0.0;
        }
    }
    obs
}

/// The onboard forward pass (`sama-policy`, no_std, reading the safetensors bytes in place)
/// equals burn's on the same weights, with observations of any values and with the window's
/// attitudes at 0 as flight gives them, and with z's last four entries e's mass and force
/// ([`Latent::MassForce`]).
#[test]
fn onboard_forward_equals_burn() {
    for (latent, as_flown, kind) in [
        (8, false, Latent::Learned),
        (0, false, Latent::Learned),
        (8, true, Latent::Learned),
        (0, true, Latent::Learned),
        (8, true, Latent::MassForce),
    ] {
        let shape = |o: Vec<f32>| {
            if as_flown {
                window_attitudes_zero(o)
            } else {
                o
            }
        };
        let mut rng = seeded_rng(3, 0);
        let mut w = PolicyWeights::init(&arch(latent), RefFrame::Relative, "test", &mut rng);
        w.latent = kind;
        w.obs_norm = Normalizer::fit(&shape(random(50 * N_OBS, 7)), N_OBS, &[0.0; N_OBS]);
        w.act_norm = Normalizer::fit(&random(50 * 6, 8), 6, &[0.0; 6]);
        let rows = 5;
        let obs = shape(random(rows * N_OBS, 1));
        let env = random(rows * N_ENV, 2);
        let device = training_device();
        let net = PolicyNet::from_weights(&w, &device);
        // burn sees normalized inputs and gives normalized thrusts
        let mut on = obs.clone();
        for r in on.chunks_exact_mut(N_OBS) {
            w.obs_norm.apply_in_place(r);
        }
        let mut en = env.clone();
        for r in en.chunks_exact_mut(N_ENV) {
            w.env_norm.apply_in_place(r);
        }
        let out = net.forward(
            Tensor::from_data(TensorData::new(on, [rows, N_OBS]), &device),
            Tensor::from_data(TensorData::new(en.clone(), [rows, N_ENV]), &device),
            kind,
        );
        let burn: Vec<f32> = out.into_data().try_to_vec::<f32>().unwrap();
        let bytes = w.to_safetensors();
        let onboard = sama_policy::Policy::from_bytes(&bytes[..]).unwrap();
        assert_eq!(onboard.n_latent(), latent);
        assert_eq!(onboard.latent(), kind);
        let mut z = vec![0.0; latent];
        let mut a = [0.0f32; 6];
        for r in 0..rows {
            onboard.encode(&env[r * N_ENV..(r + 1) * N_ENV], &mut z);
            if kind == Latent::MassForce {
                let e_n = &en[r * N_ENV..(r + 1) * N_ENV];
                assert_eq!(z[4], e_n[0], "z's 5th entry is the normalized mass");
                assert_eq!(
                    z[5..8],
                    e_n[7..10],
                    "z's last three are the normalized force"
                );
            }
            onboard.act(&obs[r * N_OBS..(r + 1) * N_OBS], &z, &mut a);
            for j in 0..6 {
                let b = w.act_norm.mean[j] + w.act_norm.std[j] * burn[r * 6 + j];
                let d = (a[j] - b).abs();
                assert!(
                    d < 1e-5 * b.abs().max(1.0),
                    "latent {latent} as flown {as_flown} row {r} out {j}: onboard {} burn {b}",
                    a[j]
                );
            }
        }
        // and back: the weights read from burn equal the ones written
        let mut back = w.clone();
        net.write_into(&mut back);
        assert_eq!(back, w);

        // every truncation and a flipped byte in the header give an error or a policy, never a
        // panic
        for cut in (0..bytes.len()).step_by(997) {
            let _ = sama_policy::Policy::from_bytes(&bytes[..cut]);
        }
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        for k in (8..8 + header_len).step_by(7) {
            let mut b = bytes.clone();
            b[k] ^= 0x5a;
            let _ = sama_policy::Policy::from_bytes(&b[..]);
        }
    }
}

#[test]
fn safetensors_round_trip_and_bad_files() {
    let mut rng = seeded_rng(4, 0);
    let mut w = PolicyWeights::init(&arch(8), RefFrame::Relative, "sama-100-ft", &mut rng);
    w.obs_norm = Normalizer::fit(&random(10 * N_OBS, 5), N_OBS, &[0.0; N_OBS]);
    let bytes = w.to_safetensors();
    let back = PolicyWeights::from_safetensors(&bytes, "w.safetensors", Some(&arch(8))).unwrap();
    assert_eq!(back, w);

    let err = PolicyWeights::from_safetensors(&bytes[..bytes.len() / 2], "cut.safetensors", None)
        .unwrap_err();
    assert!(err.to_string().starts_with("cut.safetensors: "), "{err}");
    let err = PolicyWeights::from_safetensors(&bytes, "w.safetensors", Some(&arch(0))).unwrap_err();
    assert!(err.to_string().contains("architecture"), "{err}");
    let err = PolicyWeights::from_safetensors(b"not a file at all", "junk.bin", None).unwrap_err();
    assert!(err.to_string().contains("junk.bin"), "{err}");

    // z with the mass and the force (metadata `latent`): round-trips; an unknown value, and the
    // key on a policy without mu, are refused by both readers
    let mut mf = w.clone();
    mf.latent = Latent::MassForce;
    let mf_bytes = mf.to_safetensors();
    let back = PolicyWeights::from_safetensors(&mf_bytes, "mf.safetensors", None).unwrap();
    assert_eq!(back, mf);
    assert_eq!(
        PolicyWeights::from_safetensors(&bytes, "w.safetensors", None)
            .unwrap()
            .latent,
        Latent::Learned,
        "a file without the key holds the paper's latent"
    );
    let unknown = {
        let k = mf_bytes
            .windows(10)
            .position(|v| v == b"mass-force")
            .unwrap();
        let mut b = mf_bytes.clone();
        b[k..k + 10].copy_from_slice(b"mass-fo_ce");
        b
    };
    let err = PolicyWeights::from_safetensors(&unknown, "mf.safetensors", None).unwrap_err();
    assert_eq!(
        err.to_string(),
        "mf.safetensors: metadata `latent` must be learned or mass-force, got `mass-fo_ce`"
    );
    let err = sama_policy::Policy::from_bytes(&unknown[..]).unwrap_err();
    assert_eq!(err.to_string(), "`latent`: must be learned or mass-force");
    let mut sa = PolicyWeights::init(&arch(0), RefFrame::Relative, "sa", &mut rng);
    sa.latent = Latent::MassForce;
    let sa_bytes = sa.to_safetensors();
    let err = PolicyWeights::from_safetensors(&sa_bytes, "sa.safetensors", None).unwrap_err();
    assert!(err.to_string().contains("mass-force needs mu"), "{err}");
    let err = sama_policy::Policy::from_bytes(&sa_bytes[..]).unwrap_err();
    assert!(
        err.to_string().starts_with("`latent`: mass-force needs mu"),
        "{err}"
    );

    // edits of the header (same length): both readers refuse them, and say what they found
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap();
    let edit = |at: usize, from: &str, to: &str| {
        let k = at + header[at..].find(from).unwrap();
        let mut b = bytes.clone();
        b[8 + k..8 + k + from.len()].copy_from_slice(to.as_bytes());
        b
    };
    let tanh = edit(0, "\"activation\":\"relu\"", "\"activation\":\"tanh\"");
    let err = PolicyWeights::from_safetensors(&tanh, "w.safetensors", None).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("metadata `activation` must be relu"), "{msg}");
    assert!(msg.ends_with("got `tanh`"), "{msg}");
    let err = sama_policy::Policy::from_bytes(&tanh[..]).unwrap_err();
    assert!(
        err.to_string().starts_with("`activation`: must be relu"),
        "{err}"
    );
    // the second layer of pi takes 46 inputs where the first gives 64
    let narrow = edit(
        header.find("\"pi.2.weight\"").unwrap(),
        "\"shape\":[64,64]",
        "\"shape\":[64,46]",
    );
    // (the safetensors crate checks shapes against the data offsets first)
    let err = PolicyWeights::from_safetensors(&narrow, "w.safetensors", None).unwrap_err();
    assert!(err.to_string().starts_with("w.safetensors: "), "{err}");
    let err = sama_policy::Policy::from_bytes(&narrow[..]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "`pi.2.weight`: does not take the previous layer's outputs (expected [64, 64], found \
         [64, 46])"
    );
    // a bias of the wrong length
    let short = edit(
        header.find("\"pi.0.bias\"").unwrap(),
        "\"shape\":[64]",
        "\"shape\":[46]",
    );
    let err = sama_policy::Policy::from_bytes(&short[..]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "`pi.0.bias`: has the wrong shape (expected [64], found [46])"
    );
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

/// mu's input normalization maps the ends of every training range to ±1, however small the
/// range in SI units (the built-in rotational drag, 1e-4 ± 2e-5 N m s/rad; a 30 g vehicle's
/// inertia), and only shifts an entry held fixed in training.
#[test]
fn environment_normalization_spans_every_training_range() {
    let vehicle = sama_sim::vehicle::Vehicle::builtin("hexacopter").unwrap();
    let mut ranges = vehicle.train_ranges().as_array();
    ranges[1] = [1.1e-5, 1.7e-5]; // J_x of a 30 g vehicle [kg m²]
    ranges[2] = [4.0e-3, 4.0e-3]; // held fixed
    let norm = Normalizer::from_ranges(&ranges);
    for (j, r) in ranges.iter().enumerate() {
        let mut ends = [r[0] as f32, r[1] as f32];
        let (m, s) = (norm.mean[j], norm.std[j]);
        ends.iter_mut().for_each(|v| *v = (*v - m) / s);
        if j == 2 {
            assert_eq!((s, ends), (1.0, [0.0, 0.0]), "entry {j}");
        } else {
            assert!(
                (ends[0] + 1.0).abs() < 1e-4 && (ends[1] - 1.0).abs() < 1e-4,
                "entry {j}: {r:?} maps to {ends:?}"
            );
        }
    }
}

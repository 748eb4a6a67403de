//! Where pi's fitting error lies: its residual on the Phase-1 dataset (pi with the true z,
//! after Phase 1) split into the part that the allocation turns into a wrench (thrust and
//! torques) and the part in the allocation's null space, which moves no wrench. A per-rotor
//! MSE spends capacity on both alike; a wrench-space loss would spend it on the first.
//!
//! `cargo run --release -p sama-learn --example residual_split -- RUN_DIR [ITERATION]`
//! (ITERATION of `checkpoint/phase1-ITERATION.{data,safetensors}`, default the run's
//! `[phase1] iterations`).

use burn::tensor::{Tensor, TensorData};
use nalgebra::{DMatrix, DVector};
use sama_learn::data::Dataset;
use sama_learn::net::{training_device, PolicyNet};
use sama_learn::weights::PolicyWeights;
use sama_learn::RunDir;
use sama_policy::{N_ENV, N_OBS};
use sama_sim::Vehicle;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let run = std::path::Path::new(
        args.get(1)
            .ok_or("usage: residual_split RUN_DIR [ITERATION]")?,
    );
    let (_, config) = RunDir::open(run).map_err(|e| e.to_string())?;
    let it = match args.get(2) {
        Some(s) => s.parse::<usize>().map_err(|e| e.to_string())?,
        None => config.phase1.iterations,
    };
    let ck = run.join("checkpoint");
    let file = ck.join(format!("phase1-{it}.safetensors"));
    let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let w = PolicyWeights::from_safetensors(&bytes, &file.display().to_string(), None)
        .map_err(|e| e.to_string())?;
    let data_file = ck.join(format!("phase1-{it}.data"));
    let data = Dataset::read(&mut std::io::BufReader::new(
        std::fs::File::open(&data_file).map_err(|e| format!("{}: {e}", data_file.display()))?,
    ))?;
    let vehicle = Vehicle::resolve(&config.vehicle).map_err(|e| e.to_string())?;
    let n = data.len();
    let n_act = w.n_act();

    // the networks' inputs, normalized as in training
    let (mut obs, mut env) = (vec![0.0f32; n * N_OBS], vec![0.0f32; n * N_ENV]);
    for i in 0..n {
        let o = &mut obs[i * N_OBS..(i + 1) * N_OBS];
        data.observation(i, w.ref_frame, o);
        w.obs_norm.apply_in_place(o);
        w.env_norm
            .apply(data.environment(i), &mut env[i * N_ENV..(i + 1) * N_ENV]);
    }
    let device = training_device();
    let net = PolicyNet::from_weights(&w, &device);
    let pred = net
        .forward(
            Tensor::<2>::from_data(TensorData::new(obs, [n, N_OBS]), &device),
            Tensor::<2>::from_data(TensorData::new(env, [n, N_ENV]), &device),
            w.latent,
        )
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| format!("{e:?}"))?;

    // residuals in newtons per rotor, split at the allocation M (4 × rotors, nominal arm)
    let arm = vehicle.nominal_params().arm;
    let m: DMatrix<f64> = vehicle.allocation_matrix(arm);
    let row_space = m.clone().pseudo_inverse(1e-12)? * &m; // projector onto M's row space
    let (mut all, mut wrench_part, mut norm_all) = (0.0, 0.0, 0.0);
    let mut wrench_sq = DVector::<f64>::zeros(m.nrows());
    let mut label = vec![0.0f32; n_act];
    for i in 0..n {
        w.act_norm.apply(data.action(i), &mut label);
        let r_n: Vec<f64> = (0..n_act)
            .map(|j| (pred[i * n_act + j] - label[j]) as f64)
            .collect();
        norm_all += r_n.iter().map(|v| v * v).sum::<f64>();
        let r = DVector::from_iterator(
            n_act,
            r_n.iter()
                .enumerate()
                .map(|(j, v)| v * w.act_norm.std[j] as f64),
        );
        let rw = &row_space * &r;
        all += r.norm_squared();
        wrench_part += rw.norm_squared();
        wrench_sq += (&m * &r).map(|v| v * v);
    }
    let rms = |s: f64| (s / n as f64).sqrt();
    println!(
        "{}: {n} samples, pi after Phase-1 iteration {it}: MSE on normalized thrusts {:.5}",
        run.display(),
        norm_all / (n * n_act) as f64
    );
    println!(
        "residual {:.4} N RMS per sample (all rotors): {:.1} % of its square in M's row space (moves the wrench), {:.1} % in the null space ({} of {} directions)",
        rms(all),
        100.0 * wrench_part / all,
        100.0 * (1.0 - wrench_part / all),
        n_act - m.nrows(),
        n_act
    );
    println!(
        "wrench error RMS: thrust {:.4} N, τx {:.5} N m, τy {:.5} N m, τz {:.5} N m",
        rms(wrench_sq[0]),
        rms(wrench_sq[1]),
        rms(wrench_sq[2]),
        rms(wrench_sq[3])
    );
    Ok(())
}

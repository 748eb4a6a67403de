//! Pi fine-tuned on ẑ by DAgger in Phase 2's last iterations (our addition to the paper's
//! method; `[phase2] finetune_iterations`, 0 is the paper's Phase 2; docs/adaptation.md).
//!
//! Pi was trained on z = mu(e), and flies on ẑ = phi(history), which is late after every switch
//! of e and off where phi cannot tell the entries of e apart. In the fine-tuning iterations the
//! expert labels the states of Phase 2's rollouts at 20 Hz (flown by `sama` with ẑ, as in
//! Phase 1's DAgger), and pi takes `finetune_epochs` epochs of Adam on the labels with the ẑ it
//! flew with, [o_n, ẑ] → u*, together with Phase 1's dataset on [o_n, mu(e)] → u* (mu stays as
//! it is, so phi's target does not move). Each fine-tuning iteration starts a fresh Adam, or
//! goes on with the previous one's (`[phase2] finetune_optimizer = "carried"`, checkpointed).

use crate::data::Dataset;
use crate::features::N_OBS;
use crate::net::Trainer;
use crate::phase1::{normalized_sample, run_epochs, LearnError, Progress};
use crate::weights::{Mlp, PolicyWeights};

/// Expert labels of Phase-2 rollouts and the ẑ each labelled step flew with.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Labels {
    /// The labelled states, their windows and e, and the expert's rotor thrusts.
    pub data: Dataset,
    /// ẑ per sample of `data`, `[samples, n_latent]`.
    pub z_hat: Vec<f32>,
}

impl Labels {
    /// None yet, for `n_act` rotors.
    pub fn new(n_act: usize) -> Self {
        Labels {
            data: Dataset::new(n_act),
            z_hat: Vec::new(),
        }
    }

    /// Appends `other`.
    pub fn append(&mut self, other: &Labels) {
        self.data.append(&other.data);
        self.z_hat.extend_from_slice(&other.z_hat);
    }

    const MAGIC: &'static [u8; 8] = b"SAMAFT01";

    /// As bytes (checkpoints): magic, the dataset's length in bytes, the dataset
    /// ([`Dataset::write`]), then ẑ as little-endian f32.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut ds = Vec::new();
        self.data
            .write(&mut ds)
            .expect("writing to a Vec cannot fail");
        let mut out = Vec::with_capacity(16 + ds.len() + 4 * self.z_hat.len());
        out.extend_from_slice(Self::MAGIC);
        out.extend_from_slice(&(ds.len() as u64).to_le_bytes());
        out.extend_from_slice(&ds);
        for v in &self.z_hat {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads what [`Labels::to_bytes`] wrote, for latents of `n_latent`; the error says what
    /// is wrong.
    pub fn from_bytes(bytes: &[u8], n_latent: usize) -> Result<Self, String> {
        if bytes.len() < 16 || &bytes[..8] != Self::MAGIC {
            return Err("not a sama label file (bad header)".into());
        }
        let n = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
        let end = usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_add(16))
            .filter(|e| *e <= bytes.len())
            .ok_or("corrupted or truncated label file")?;
        let data = Dataset::read(&mut &bytes[16..end])?;
        let rest = &bytes[end..];
        if rest.len() != 4 * n_latent * data.len() {
            return Err(format!(
                "{} bytes of ẑ, {} samples of {n_latent} need {}",
                rest.len(),
                data.len(),
                4 * n_latent * data.len()
            ));
        }
        let z_hat = rest
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Labels { data, z_hat })
    }
}

const FINETUNE_STREAM: u64 = 0x7069_6674_0000_0000; // "pift"

/// `epochs` epochs of Adam (rate `lr`, minibatches of `batch`; its state from `optimizer` if
/// given, else fresh) on pi of `weights` over Phase 1's `phase1` data with z = mu(e) and the
/// `labels` with their ẑ; minibatches shuffled by (seed, iteration, epoch). Returns the new
/// pi, the last epoch's mean batch loss and Adam's state (`weights` is only read, so the
/// fine-tuning can run beside phi's updates).
#[allow(clippy::too_many_arguments)]
pub(crate) fn finetune_pi(
    weights: &PolicyWeights,
    phase1: &Dataset,
    labels: &Labels,
    optimizer: Option<Vec<u8>>,
    epochs: usize,
    lr: f64,
    batch: usize,
    seed: u64,
    iteration: usize,
    progress: &dyn Progress,
) -> Result<(Mlp, f64, Vec<u8>), LearnError> {
    // z = mu(e) as the policy computes it onboard (the targets of phi, the same bits)
    let bad = |rule: String| LearnError::File {
        file: "<policy>".into(),
        rule,
    };
    if weights.mu.is_none() {
        return Err(bad("fine-tuning pi on ẑ needs the encoder mu".into()));
    }
    let policy = sama_policy::Policy::from_bytes(weights.to_safetensors())
        .map_err(|e| bad(e.to_string()))?;
    let n_lat = weights.n_latent();
    let n_act = weights.n_act();
    let n_in = N_OBS + n_lat;
    // z = mu(e) of Phase 1's samples, once (mu does not change)
    let mut z1 = vec![0.0f32; phase1.len() * n_lat];
    for (i, z) in z1.chunks_exact_mut(n_lat).enumerate() {
        policy.encode(phase1.environment(i), z);
    }
    let adam_err = |e: String| LearnError::File {
        file: "phase-2 checkpoint".into(),
        rule: format!("pi's optimizer state: {e}"),
    };
    let mut alone = weights.pi_alone();
    let mut trainer = match optimizer {
        None => Trainer::new(&alone, lr),
        Some(bytes) => Trainer::resume(&alone, lr, bytes).map_err(adam_err)?,
    };
    let n1 = phase1.len();
    let stage = format!("phase 2, iteration {iteration}: fine-tuning pi on ẑ");
    let stream = FINETUNE_STREAM + ((iteration as u64) << 20);
    let n = n1 + labels.data.len();
    let last = run_epochs(
        n,
        batch,
        epochs,
        (seed, stream),
        &stage,
        progress,
        |chunk| {
            let rows = chunk.len();
            let mut input = vec![0.0f32; rows * n_in];
            let mut act = vec![0.0f32; rows * n_act];
            for (r, &i) in chunk.iter().enumerate() {
                let i = i as usize;
                let row = &mut input[r * n_in..(r + 1) * n_in];
                let (o, z) = row.split_at_mut(N_OBS);
                let (data, k, zs) = if i < n1 {
                    (phase1, i, &z1)
                } else {
                    (&labels.data, i - n1, &labels.z_hat)
                };
                normalized_sample(weights, data, k, o, &mut act[r * n_act..(r + 1) * n_act]);
                z.copy_from_slice(&zs[k * n_lat..(k + 1) * n_lat]);
            }
            // pi alone reads no e: one zero column stands in
            trainer.step(input, vec![0.0; rows], act, rows)
        },
    )?;
    trainer.write_into(&mut alone);
    Ok((alone.pi, last, trainer.optimizer_bytes().map_err(adam_err)?))
}

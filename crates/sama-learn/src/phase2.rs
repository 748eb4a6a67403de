//! Phase 2 (paper §III-B, §V-C): the adaptation module phi trained by supervised regression on
//! z = mu(e), with pi and mu frozen, from on-policy rollouts.
//!
//! Each of `iterations` iterations flies `rollouts_per_iteration` 10 s episodes of the training
//! environment in parallel, records every 2 ms step's history row u_t = (x_t, a_t) (normalized)
//! and target z_t = mu(e_t), adds them to the aggregated rollouts, and takes
//! `updates_per_iteration` Adam steps on (ẑ_t − z_t)ᵀ M (ẑ_t − z_t), M from pi's sensitivity
//! to z (the default since session 16), or on the paper's MSE ‖ẑ_t − z_t‖² ([`Phase2Loss`]).
//! Iteration 0 flies with the true
//! z (β = 1: phi is still random, as in Phase 1's first demonstration); every later iteration
//! flies with ẑ from the current phi (β = 0). Each iteration ends with an evaluation of `sama`
//! on fixed realizations (APE, robustness, R² of ẑ) and a checkpoint. In the last
//! `finetune_iterations` (our addition) the expert also labels the rollouts and pi is
//! fine-tuned on the ẑ it flew with ([`crate::finetune`]).
//!
//! Training cost: a rollout of T steps is T windows of 400 rows that share 399 of their rows
//! with the next. A minibatch is `chunks_per_batch` chunks of `windows_per_chunk` consecutive
//! windows, and each chunk is computed once row by row ([`crate::net::PhiNet::forward_chunks`]:
//! the per-step MLP and every convolution once per row, dilated), so a chunk of 64 windows costs
//! the rows of 403 steps instead of 64 × 400. `docs/learning.md` has the measured speeds.

use std::sync::Arc;
use std::time::Instant;

use rand::RngCore;
use rayon::prelude::*;
use sama_control::Expert;
use sama_policy::PHI_MAX_ROTORS;
use sama_sim::process::seeded_rng;
use sama_sim::{
    run_episode, Access, Controller, Environment, EpisodeConfig, EpisodeSummary, Observation,
    RotorThrusts, Scenario, Vehicle, N_LATENT,
};
use serde::{Deserialize, Serialize};

use crate::collect::{label_every, CollectSetup, EvalSummary};
use crate::data::Dataset;
use crate::features::{environment, N_ENV, N_OBS};
use crate::finetune::{finetune_pi, Labels};
use crate::net::{ActionBatch, PhiStepLoss, PhiTrainer, PHI_SPAN};
use crate::phase1::{
    check_falling_rate, check_learning_rate, check_positive, IterationMetrics, LearnError, Progress,
};
use crate::policy::{latent_r2, state_f32, SamaController};
use crate::weights::{PhiInput, PhiWeights, PolicyWeights};

/// Settings of Phase 2 (the `[phase2]` table of the training config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Phase2Config {
    /// Iterations of rollouts and updates (paper: 20; 0 skips Phase 2).
    pub iterations: usize,
    /// Rollouts per iteration, flown in parallel (paper: 10).
    pub rollouts_per_iteration: usize,
    /// Adam steps after each iteration's rollouts.
    pub updates_per_iteration: usize,
    /// Chunks of consecutive windows per minibatch.
    pub chunks_per_batch: usize,
    /// Consecutive windows per chunk.
    pub windows_per_chunk: usize,
    /// Adam's learning rate (paper: 1e-3).
    pub learning_rate: f64,
    /// If set, the learning rate falls geometrically from `learning_rate` in iteration 0 to
    /// this in the last iteration, so it is at most `learning_rate` (default 1e-4 since session
    /// 13; the paper's constant rate is `learning_rate_final = learning_rate`;
    /// docs/adaptation.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_rate_final: Option<f64>,
    /// Realizations of the training environment `sama` is evaluated on after each iteration.
    pub eval_episodes: usize,
    /// What phi's history rows hold: `pairs+split-force+alpha` (default since session 28: the
    /// pair, the residual force of eq. 8 on the nominal mass split at the body's z axis into
    /// the part across the thrust and the part along it, and the angular acceleration on the
    /// nominal inertia, [`PhiInput::PairsSplitForceAlpha`]), `pairs+force+alpha` (the force
    /// whole, [`PhiInput::PairsForceAlpha`]: the default of sessions 25–27), `pairs+force`
    /// (without the angular acceleration, [`PhiInput::PairsForce`]: the default of sessions
    /// 10–24, which the runs of those sessions state in their config) or `pairs` (the paper's
    /// (x, a), and what a run config without the key, from before session 10, was trained
    /// with).
    #[serde(with = "crate::features::phi_input_serde")]
    pub phi_input: PhiInput,
    /// Whether phi has a linear skip path from the mean residual force of its newest 8 rows
    /// (f̂_⊥, the part across the thrust, with `pairs+split-force+alpha`) to ẑ (our addition;
    /// true, the default since session 28; false is the paper's phi, and what a run config
    /// without the key, from before session 27, was trained with; needs `phi_input` with the
    /// force; [`sama_policy::PHI_SKIP_ROWS`], docs/adaptation.md sessions 27–28).
    pub phi_skip: bool,
    /// Phase 2's loss: `pi-sensitivity` (default since session 16: (ẑ − z)ᵀ M (ẑ − z) with
    /// M = ½ (I + M̂), M̂ = E[Jᵀ J] for J = ∂pi/∂z [N per unit of z] on the steps of iteration
    /// 0's rollouts scaled to trace 8; [`Sensitivity::metric`], docs/adaptation.md) or `mse`
    /// (the paper's ‖ẑ − z‖²; a run or reproduction written before, without the key, keeps it).
    pub loss: Phase2Loss,
    /// The last this many iterations also fine-tune pi on ẑ by DAgger (our addition: 6 by
    /// default in sessions 19–29, 10 since session 30; 0 is the paper's Phase 2 with pi
    /// frozen, and what a run or reproduction written before, without the key, keeps;
    /// [`crate::finetune`], docs/adaptation.md). Never iteration 0, which flies the true z:
    /// with fewer iterations, all but the first.
    pub finetune_iterations: usize,
    /// Epochs of each fine-tuning iteration over Phase 1's data and the labels so far.
    pub finetune_epochs: usize,
    /// Adam's learning rate of the fine-tuning.
    pub finetune_learning_rate: f64,
    /// Whether each fine-tuning iteration starts a fresh Adam (`per-iteration`, the default)
    /// or goes on with the previous iteration's state (`carried`, checkpointed; measured in
    /// session 20 to change nothing, docs/adaptation.md).
    pub finetune_optimizer: FinetuneOptimizer,
    /// Weight λ of phi's action loss (our addition; the default 0 is off, the paper's loss):
    /// in the fine-tuning iterations phi's loss adds λ times the mean over the expert's labels
    /// that fall inside the minibatch's chunks, and over their rotors, of (pi([o_n, ẑ]) −
    /// u*_n)² (the per-entry mean of pi's own loss; a minibatch without labels adds nothing),
    /// through the current pi, frozen (`u*_n`, `o_n` normalized as pi reads them), so ẑ also
    /// answers for what pi does with it. Needs fine-tuning iterations (the labels). Session
    /// 21, docs/adaptation.md.
    pub action_loss_weight: f64,
}

/// Adam's state across the fine-tuning iterations ([`Phase2Config::finetune_optimizer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FinetuneOptimizer {
    /// A fresh Adam in each fine-tuning iteration.
    PerIteration,
    /// One Adam from the first fine-tuning iteration to the last.
    Carried,
}

/// The regression loss of Phase 2 ([`Phase2Config::loss`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase2Loss {
    /// ‖ẑ − z‖² (paper §III-B).
    Mse,
    /// (ẑ − z)ᵀ M (ẑ − z), M = ½ (I + M̂), M̂ the mean of Jᵀ J over pi's Jacobian J = ∂pi/∂z.
    PiSensitivity,
}

/// Steps between two Jacobians ∂pi/∂z in a rollout of iteration 0 ([`Phase2Loss::PiSensitivity`]):
/// 500 per rollout, 5000 for M.
const SENSITIVITY_EVERY: usize = 10;
/// Step of z for the one-sided differences of ∂pi/∂z (z is of order 1).
const SENSITIVITY_DZ: f32 = 1e-2;

impl Default for Phase2Config {
    fn default() -> Self {
        Phase2Config {
            iterations: 20,
            rollouts_per_iteration: 10,
            updates_per_iteration: 800,
            chunks_per_batch: 4,
            windows_per_chunk: 128,
            learning_rate: 1e-3,
            learning_rate_final: Some(1e-4),
            eval_episodes: 10,
            phi_input: PhiInput::PairsSplitForceAlpha,
            phi_skip: true,
            loss: Phase2Loss::PiSensitivity,
            finetune_iterations: 10,
            finetune_epochs: 10,
            finetune_learning_rate: 3e-4,
            finetune_optimizer: FinetuneOptimizer::PerIteration,
            action_loss_weight: 0.0,
        }
    }
}

impl Phase2Config {
    /// Checks the rules of every field; `file` names the config in the error.
    pub fn validate(&self, file: &str) -> Result<(), sama_sim::ConfigError> {
        check_positive(
            file,
            &[
                ("phase2.rollouts_per_iteration", self.rollouts_per_iteration),
                ("phase2.updates_per_iteration", self.updates_per_iteration),
                ("phase2.chunks_per_batch", self.chunks_per_batch),
                ("phase2.windows_per_chunk", self.windows_per_chunk),
                ("phase2.eval_episodes", self.eval_episodes),
            ],
        )?;
        if self.windows_per_chunk > 5000 {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase2.windows_per_chunk",
                format!(
                    "must be at most 5000 (the steps of a 10 s episode), got {}",
                    self.windows_per_chunk
                ),
            ));
        }
        check_learning_rate(file, "phase2.learning_rate", self.learning_rate)?;
        if let Some(lr) = self.learning_rate_final {
            check_falling_rate(
                file,
                ("phase2.learning_rate", self.learning_rate),
                ("phase2.learning_rate_final", lr),
            )?;
        }
        if self.finetune_iterations > 0 {
            check_positive(file, &[("phase2.finetune_epochs", self.finetune_epochs)])?;
            check_learning_rate(
                file,
                "phase2.finetune_learning_rate",
                self.finetune_learning_rate,
            )?;
        }
        if !(self.action_loss_weight >= 0.0 && self.action_loss_weight.is_finite()) {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase2.action_loss_weight",
                format!(
                    "must be finite and at least 0, got {}",
                    self.action_loss_weight
                ),
            ));
        }
        if self.action_loss_weight > 0.0 && self.first_finetune_iteration().is_none() {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase2.action_loss_weight",
                "the action loss reads the fine-tuning's expert labels: set \
                 phase2.finetune_iterations above 0 and phase2.iterations above 1 (iteration 0 \
                 never fine-tunes), or the weight to 0"
                    .to_string(),
            ));
        }
        if self.phi_skip && self.phi_input == PhiInput::Pairs {
            return Err(sama_sim::ConfigError::invalid(
                file,
                "phase2.phi_skip",
                "the skip path reads the residual force: set phase2.phi_input to \
                 \"pairs+force+alpha\", \"pairs+split-force+alpha\" or \"pairs+force\", or \
                 phi_skip to false"
                    .to_string(),
            ));
        }
        Ok(())
    }

    /// The first iteration that fine-tunes pi (and so labels its rollouts), if any: the last
    /// `finetune_iterations`, but never iteration 0 (which flies the true z).
    pub fn first_finetune_iteration(&self) -> Option<usize> {
        (self.finetune_iterations > 0 && self.iterations > 1).then(|| {
            self.iterations
                .saturating_sub(self.finetune_iterations)
                .max(1)
        })
    }

    /// The learning rate of `iteration`.
    pub fn learning_rate_at(&self, iteration: usize) -> f64 {
        match self.learning_rate_final {
            Some(end) if self.iterations > 1 => {
                let f = iteration as f64 / (self.iterations - 1) as f64;
                self.learning_rate * (end / self.learning_rate).powf(f)
            }
            _ => self.learning_rate,
        }
    }
}

/// Recorded rollouts: per rollout its fill row (the history before the first step), and per
/// step the history row u_t and the target z_t.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rollouts {
    /// Width of a history row (12 + rotors).
    pub row_len: usize,
    lens: Vec<usize>,
    starts: Vec<usize>,
    fills: Vec<f32>,
    rows: Vec<f32>,
    z: Vec<f32>,
}

impl Rollouts {
    /// None yet, for rows of `row_len`.
    pub fn new(row_len: usize) -> Self {
        Rollouts {
            row_len,
            ..Default::default()
        }
    }

    /// Rollouts held.
    pub fn count(&self) -> usize {
        self.lens.len()
    }

    /// Steps (windows) held.
    pub fn steps(&self) -> usize {
        self.rows.len() / self.row_len.max(1)
    }

    /// Adds one rollout.
    pub fn push(&mut self, fill: &[f32], rows: &[f32], z: &[f32]) {
        self.starts.push(self.steps());
        self.lens.push(rows.len() / self.row_len);
        self.fills.extend_from_slice(fill);
        self.rows.extend_from_slice(rows);
        self.z.extend_from_slice(z);
    }

    /// Adds every rollout of `other`.
    pub fn append(&mut self, other: &Rollouts) {
        for r in 0..other.count() {
            let (fill, rows, z) = other.rollout(r);
            self.push(fill, rows, z);
        }
    }

    /// Rollouts `from..` as a new set.
    pub fn since(&self, from: usize) -> Rollouts {
        let mut out = Rollouts::new(self.row_len);
        for r in from..self.count() {
            let (fill, rows, z) = self.rollout(r);
            out.push(fill, rows, z);
        }
        out
    }

    fn rollout(&self, r: usize) -> (&[f32], &[f32], &[f32]) {
        let (s, n, d) = (self.starts[r], self.lens[r], self.row_len);
        (
            &self.fills[r * d..(r + 1) * d],
            &self.rows[s * d..(s + n) * d],
            &self.z[s * N_LATENT..(s + n) * N_LATENT],
        )
    }

    /// History row of rollout `r` at step `tau` (the fill row before step 0).
    fn row(&self, r: usize, tau: isize) -> &[f32] {
        let d = self.row_len;
        if tau < 0 {
            &self.fills[r * d..(r + 1) * d]
        } else {
            let s = self.starts[r] + tau as usize;
            &self.rows[s * d..(s + 1) * d]
        }
    }

    /// Appends the rows and targets of a chunk of `b` consecutive windows of rollout `r`, the
    /// newest window first: windows of steps t = t0 + b − 1 − u, u = 0…b−1, over chunk rows
    /// q = 0…b + 338 holding step τ = t0 + b − 2 − q (the fill row where τ < 0), the input of
    /// [`crate::net::PhiNet::forward_chunks`]. Needs t0 + b ≤ the rollout's steps.
    pub fn chunk(&self, r: usize, t0: usize, b: usize, rows: &mut Vec<f32>, z: &mut Vec<f32>) {
        let top = (t0 + b) as isize - 2;
        for q in 0..b + PHI_SPAN - 1 {
            rows.extend_from_slice(self.row(r, top - q as isize));
        }
        let (_, _, zs) = self.rollout(r);
        for u in 0..b {
            let t = t0 + b - 1 - u;
            z.extend_from_slice(&zs[t * N_LATENT..(t + 1) * N_LATENT]);
        }
    }

    const MAGIC: &'static [u8; 8] = b"SAMARO01";

    /// The rollouts as bytes (checkpoints): magic, row length, count, then per rollout its
    /// length, then fills, rows and z as little-endian f32.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            24 + 8 * self.count() + 4 * (self.fills.len() + self.rows.len() + self.z.len()),
        );
        out.extend_from_slice(Self::MAGIC);
        out.extend_from_slice(&(self.row_len as u64).to_le_bytes());
        out.extend_from_slice(&(self.count() as u64).to_le_bytes());
        for n in &self.lens {
            out.extend_from_slice(&(*n as u64).to_le_bytes());
        }
        for v in self.fills.iter().chain(&self.rows).chain(&self.z) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads what [`Rollouts::to_bytes`] wrote; the error says what is wrong.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < 24 || &bytes[..8] != Self::MAGIC {
            return Err("not a sama rollout file (bad header)".into());
        }
        let word = |k: usize| -> Option<usize> {
            let b = bytes.get(8 + 8 * k..16 + 8 * k)?;
            usize::try_from(u64::from_le_bytes(b.try_into().ok()?)).ok()
        };
        let bad = || "corrupted or truncated rollout file".to_string();
        let (row_len, count) = (word(0).ok_or_else(bad)?, word(1).ok_or_else(bad)?);
        if row_len == 0 || row_len > sama_policy::PHI_MAX_INPUT || count > bytes.len() / 8 {
            return Err(bad());
        }
        let lens: Vec<usize> = (0..count)
            .map(|r| word(2 + r))
            .collect::<Option<_>>()
            .ok_or_else(bad)?;
        let steps = lens
            .iter()
            .try_fold(0usize, |a, n| a.checked_add(*n))
            .ok_or_else(bad)?;
        let floats = steps
            .checked_mul(row_len + N_LATENT)
            .and_then(|f| f.checked_add(count * row_len))
            .ok_or_else(bad)?;
        let body_at = 24 + 8 * count;
        if bytes.len() != body_at + 4 * floats {
            return Err(bad());
        }
        let mut vals = bytes[body_at..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        let mut take = |n: usize| -> Vec<f32> { vals.by_ref().take(n).collect() };
        let fills = take(count * row_len);
        let rows = take(steps * row_len);
        let z = take(steps * N_LATENT);
        let mut starts = Vec::with_capacity(count);
        let mut at = 0;
        for n in &lens {
            starts.push(at);
            at += n;
        }
        Ok(Rollouts {
            row_len,
            lens,
            starts,
            fills,
            rows,
            z,
        })
    }
}

/// The recording controller of a rollout: privileged because it computes the target z = mu(e);
/// the `sama` controller it wraps never sees e (it flies z only when told to, β = 1).
struct Recorder {
    sama: SamaController,
    fly_true_z: bool,
    fill: Vec<f32>,
    rows: Vec<f32>,
    z: Vec<f32>,
    z_hat: Vec<f32>,
    /// Pi's sensitivity to z on every [`SENSITIVITY_EVERY`]th step, if asked.
    sensitivity: Option<Sensitivity>,
    /// The expert's labels at 20 Hz with the ẑ flown, if asked ([`crate::finetune`]).
    labeler: Option<Labeler>,
}

/// The expert labelling a rollout's states for the fine-tuning of pi.
struct Labeler {
    expert: Expert,
    vehicle: Vehicle,
    every: usize,
    labels: Labels,
}

/// What a rollout records besides its history rows and z.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Record {
    /// Fly z = mu(e) instead of ẑ (β = 1).
    pub fly_true_z: bool,
    /// Pi's sensitivity to z ([`Sensitivity`]).
    pub sensitivity: bool,
    /// The expert's labels with the ẑ flown ([`crate::finetune::Labels`]).
    pub labels: bool,
}

/// Σ Jᵀ J over `count` steps, J = ∂pi/∂z (rotor thrusts [N] per unit of z, `[n_act, 8]`) by
/// one-sided differences of [`SENSITIVITY_DZ`] at the step's observation and true z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensitivity {
    /// Σ Jᵀ J, row-major 8 × 8.
    pub sum: [f64; N_LATENT * N_LATENT],
    /// Steps measured.
    pub count: usize,
}

impl Sensitivity {
    fn new() -> Self {
        Sensitivity {
            sum: [0.0; N_LATENT * N_LATENT],
            count: 0,
        }
    }

    /// Adds Jᵀ J at observation `o` and latent `z`.
    fn add(&mut self, policy: &sama_policy::Policy<Arc<[u8]>>, o: &[f32], z: &[f32; N_LATENT]) {
        let n_act = policy.n_act();
        let (mut a0, mut a) = ([0.0f32; PHI_MAX_ROTORS], [0.0f32; PHI_MAX_ROTORS]);
        policy.act(o, z, &mut a0);
        let mut jac = [0.0f64; PHI_MAX_ROTORS * N_LATENT];
        for j in 0..N_LATENT {
            let mut zj = *z;
            zj[j] += SENSITIVITY_DZ;
            policy.act(o, &zj, &mut a);
            for i in 0..n_act {
                jac[i * N_LATENT + j] = ((a[i] - a0[i]) / SENSITIVITY_DZ) as f64;
            }
        }
        for j in 0..N_LATENT {
            for k in 0..N_LATENT {
                self.sum[j * N_LATENT + k] += (0..n_act)
                    .map(|i| jac[i * N_LATENT + j] * jac[i * N_LATENT + k])
                    .sum::<f64>();
            }
        }
        self.count += 1;
    }

    /// The loss's M of [`Phase2Loss::PiSensitivity`], row-major: ½ (I + M̂), M̂ the mean Jᵀ J
    /// over all of `parts` scaled to trace 8 (the MSE's, so that the learning rate means the
    /// same; M̂ alone neglects directions of z that matter outside the training ranges,
    /// docs/adaptation.md); the identity (the MSE) if pi did not depend on z anywhere.
    pub fn metric<'a>(parts: impl IntoIterator<Item = &'a Sensitivity>) -> Vec<f32> {
        let mut total = Sensitivity::new();
        for p in parts {
            for (a, b) in total.sum.iter_mut().zip(&p.sum) {
                *a += b;
            }
            total.count += p.count;
        }
        let eye = |k: usize| if k % (N_LATENT + 1) == 0 { 1.0 } else { 0.0 };
        let trace: f64 = (0..N_LATENT).map(|j| total.sum[j * (N_LATENT + 1)]).sum();
        if total.count == 0 || !trace.is_finite() || trace <= 0.0 {
            return (0..N_LATENT * N_LATENT).map(|k| eye(k) as f32).collect();
        }
        total
            .sum
            .iter()
            .enumerate()
            .map(|(k, v)| (0.5 * (eye(k) + v * N_LATENT as f64 / trace)) as f32)
            .collect()
    }
}

impl Controller for Recorder {
    fn name(&self) -> &str {
        "phase2-recorder"
    }

    fn access(&self) -> Access {
        Access::Privileged
    }

    fn reset(&mut self) {
        self.sama.reset();
        self.fill.clear();
        self.rows.clear();
        self.z.clear();
        self.z_hat.clear();
        if let Some(s) = &mut self.sensitivity {
            *s = Sensitivity::new();
        }
        if let Some(l) = &mut self.labeler {
            l.expert.reset();
            l.labels = Labels::new(l.vehicle.rotor_count());
        }
    }

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let e = obs.privileged.expect("the recorder is privileged");
        let policy = self.sama.policy();
        let mut env = [0.0f32; N_ENV];
        environment(e, &mut env);
        let mut z = [0.0f32; N_LATENT];
        policy.encode(&env, &mut z);
        let x = state_f32(obs.state);
        let d = policy.phi_input_len();
        if self.fill.is_empty() {
            self.fill.resize(d, 0.0);
            policy.phi_input(&x, None, None, &mut self.fill);
        }
        let observed = Observation {
            privileged: None,
            ..*obs
        };
        let a = self.sama.step(&observed, self.fly_true_z.then_some(&z[..]));
        // the row the controller pushed for this step
        self.rows.extend_from_slice(&self.sama.last_row()[..d]);
        self.z.extend_from_slice(&z);
        self.z_hat.extend_from_slice(self.sama.z_hat());
        let step = self.z.len() / N_LATENT - 1;
        if let Some(s) = &mut self.sensitivity {
            if step % SENSITIVITY_EVERY == 0 {
                s.add(self.sama.policy(), self.sama.observation(), &z);
            }
        }
        if let Some(l) = &mut self.labeler {
            if step % l.every == 0 {
                let u = l.vehicle.clip(l.expert.act(obs));
                l.labels.data.push_context(obs.reference, e);
                l.labels.data.push_sample(obs.state, &u);
                l.labels.z_hat.extend_from_slice(self.sama.z_hat());
            }
        }
        a
    }
}

/// One rollout's record.
#[derive(Debug, Clone)]
pub struct RolloutResult {
    /// The rollout as training data.
    pub data: Rollouts,
    /// ẑ per step, `[steps, 8]`.
    pub z_hat: Vec<f32>,
    /// The episode.
    pub summary: EpisodeSummary,
    /// Pi's sensitivity to z along the rollout (if asked).
    pub sensitivity: Option<Sensitivity>,
    /// The expert's labels (if asked).
    pub labels: Option<Labels>,
}

/// Flies `sama` on `bytes` in realization `seed` of `scenario` and records it, with what
/// `record` asks for.
pub fn rollout(
    setup: &CollectSetup,
    scenario: &Scenario,
    bytes: &Arc<[u8]>,
    seed: u64,
    record: Record,
) -> Result<RolloutResult, LearnError> {
    let sama = SamaController::new(bytes.clone(), "<policy>")?
        .with_thrust_limits(setup.vehicle.thrust_limits());
    let row_len = sama.policy().phi_input_len();
    let mut rec = Recorder {
        sama,
        fly_true_z: record.fly_true_z,
        fill: Vec::new(),
        rows: Vec::new(),
        z: Vec::new(),
        z_hat: Vec::new(),
        sensitivity: record.sensitivity.then(Sensitivity::new),
        labeler: record.labels.then(|| Labeler {
            expert: Expert::new(setup.vehicle, setup.expert),
            vehicle: setup.vehicle.clone(),
            every: label_every(),
            labels: Labels::new(setup.vehicle.rotor_count()),
        }),
    };
    let mut env = Environment::new(scenario, setup.vehicle, seed);
    let config = EpisodeConfig {
        record: false,
        ..Default::default()
    };
    let episode = run_episode(setup.vehicle, &mut env, setup.trajectory, &mut rec, &config);
    let mut data = Rollouts::new(row_len);
    if !rec.rows.is_empty() {
        data.push(&rec.fill, &rec.rows, &rec.z);
    }
    Ok(RolloutResult {
        data,
        z_hat: rec.z_hat,
        summary: episode.summary,
        sensitivity: rec.sensitivity,
        labels: rec.labeler.map(|l| l.labels),
    })
}

/// Rollouts of `seeds` in parallel (results in seed order, equal to a serial run).
pub fn rollouts(
    setup: &CollectSetup,
    scenario: &Scenario,
    bytes: &Arc<[u8]>,
    seeds: &[u64],
    record: Record,
    on_done: &(dyn Fn() + Sync),
) -> Result<Vec<RolloutResult>, LearnError> {
    seeds
        .par_iter()
        .map(|s| {
            let r = rollout(setup, scenario, bytes, *s, record);
            on_done();
            r
        })
        .collect()
}

/// APE and robustness of `sama` and how well ẑ follows z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptationSummary {
    /// APE and robustness.
    #[serde(flatten)]
    pub eval: EvalSummary,
    /// Mean over episodes of the pooled R² of ẑ against z ([`latent_r2`]).
    pub latent_r2: f64,
    /// Mean over episodes and latent dimensions of the per-dimension R².
    pub latent_r2_per_dim: f64,
}

/// Summary of evaluation rollouts.
pub fn summarize(results: &[RolloutResult]) -> AdaptationSummary {
    let summaries: Vec<EpisodeSummary> = results.iter().map(|r| r.summary).collect();
    // the mean over the episodes that have an R² (NaN if none has: z never varied)
    let r2: Vec<(f64, f64)> = results
        .iter()
        .filter_map(|r| latent_r2(&r.data.z, &r.z_hat, N_LATENT))
        .collect();
    let n = r2.len() as f64;
    let (pooled, per_dim) = if r2.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        r2.iter()
            .fold((0.0, 0.0), |(a, b), (p, d)| (a + p / n, b + d / n))
    };
    AdaptationSummary {
        eval: EvalSummary::from_episodes(&summaries),
        latent_r2: pooled,
        latent_r2_per_dim: per_dim,
    }
}

/// `sama` flying the policy of `bytes` on realizations `seeds` of `scenario`.
pub fn evaluate_sama(
    setup: &CollectSetup,
    scenario: &Scenario,
    bytes: &Arc<[u8]>,
    seeds: &[u64],
) -> Result<AdaptationSummary, LearnError> {
    Ok(evaluate_sama_episodes(setup, scenario, bytes, seeds)?.0)
}

/// [`evaluate_sama`], and each episode's summary in the order of `seeds`.
pub fn evaluate_sama_episodes(
    setup: &CollectSetup,
    scenario: &Scenario,
    bytes: &Arc<[u8]>,
    seeds: &[u64],
) -> Result<(AdaptationSummary, Vec<EpisodeSummary>), LearnError> {
    let results = rollouts(setup, scenario, bytes, seeds, Record::default(), &|| {})?;
    let episodes = results.iter().map(|r| r.summary).collect();
    Ok((summarize(&results), episodes))
}

/// The state after a finished Phase-2 iteration.
#[derive(Debug, Clone)]
pub struct Phase2Checkpoint {
    /// The last finished iteration.
    pub iteration: usize,
    /// The policy with phi after it.
    pub weights: PolicyWeights,
    /// Adam's state.
    pub optimizer: Vec<u8>,
    /// The aggregated rollouts.
    pub data: Rollouts,
    /// Index of the first rollout of this iteration in `data` (a store may write only those).
    pub new_from: usize,
    /// Phase-2 metrics of iterations 0…`iteration`.
    pub metrics: Vec<IterationMetrics>,
    /// The loss's M (row-major 8 × 8) with [`Phase2Loss::PiSensitivity`], from iteration 0.
    pub metric: Option<Vec<f32>>,
    /// The expert's labels of the fine-tuning iterations so far (empty without them).
    pub labels: Labels,
    /// Adam's state of the fine-tuning of pi, with [`FinetuneOptimizer::Carried`] after a
    /// fine-tuning iteration.
    pub pi_optimizer: Option<Vec<u8>>,
}

/// Where Phase-2 checkpoints go.
pub trait Phase2Store {
    /// The latest checkpoint, if any.
    fn load_phase2(&mut self) -> Result<Option<Phase2Checkpoint>, LearnError>;
    /// Saves `checkpoint` atomically.
    fn save_phase2(&mut self, checkpoint: &Phase2Checkpoint) -> Result<(), LearnError>;
}

/// Seed of rollout `r` of Phase-2 iteration `iteration`.
pub fn rollout_seed(seed: u64, iteration: usize, r: usize) -> u64 {
    let mut rng = seeded_rng(
        seed,
        0x7068_6932_0000_0000 + ((iteration as u64) << 16) + r as u64, // "phi2"
    );
    rng.next_u64()
}

const PHI_INIT_STREAM: u64 = 0x7068_6930; // "phi0"
const BATCH_STREAM: u64 = 0x7068_6962_0000_0000; // "phib"

/// What Phase 2 produced.
#[derive(Debug, Clone)]
pub struct Phase2Outcome {
    /// The policy with phi.
    pub weights: PolicyWeights,
    /// One line per iteration.
    pub metrics: Vec<IterationMetrics>,
    /// Steps (windows) in the final rollouts.
    pub windows: usize,
}

/// Runs (or resumes) Phase 2 on the Phase-1 policy `base` (mu stays as it is, and so does pi
/// unless `cfg.finetune_iterations` > 0: then the last iterations fine-tune it on ẑ with
/// Phase 1's dataset `phase1_data`, which they need). `eval_scenario` is where each
/// iteration's evaluation flies.
#[allow(clippy::too_many_arguments)]
pub fn run_phase2(
    setup: &CollectSetup,
    cfg: &Phase2Config,
    base: &PolicyWeights,
    phase1_data: Option<&Dataset>,
    seed: u64,
    eval_scenario: &Scenario,
    store: &mut dyn Phase2Store,
    progress: &dyn Progress,
) -> Result<Phase2Outcome, LearnError> {
    let n_act = base.n_act();
    let n_latent = base.n_latent();
    if n_latent == 0 {
        return Err(LearnError::File {
            file: "<policy>".into(),
            rule: "Phase 2 needs a policy with the encoder mu (an SA policy has no latent)".into(),
        });
    }
    let phase1_data = match (cfg.finetune_iterations, phase1_data) {
        (0, _) => None,
        (_, Some(d)) => Some(d),
        (_, None) => {
            return Err(LearnError::File {
                file: "phase-1 checkpoint".into(),
                rule: "phase2.finetune_iterations: fine-tuning pi needs Phase 1's dataset, and \
                       the run has none (train Phase 1 in this run, or set it to 0)"
                    .into(),
            })
        }
    };
    let file_err = |rule: String| LearnError::File {
        file: "checkpoint optimizer state".into(),
        rule,
    };
    let carried = cfg.finetune_optimizer == FinetuneOptimizer::Carried;
    let (state, mut trainer, first) = match store.load_phase2()? {
        Some(mut cp) => {
            let phi = cp.weights.phi.clone().ok_or_else(|| LearnError::File {
                file: "phase-2 checkpoint".into(),
                rule: "the checkpoint's policy has no phi".into(),
            })?;
            crate::phase1::check_resume_iterations(cp.iteration + 1, cfg.iterations, "phase2")?;
            // the stored rollouts and phi's first layer are rows of the checkpoint's kind
            if cp.weights.phi_input != cfg.phi_input {
                return Err(LearnError::File {
                    file: "phase-2 checkpoint".into(),
                    rule: format!(
                        "phi_input: the checkpoint was trained with \"{}\", the config asks for \
                         \"{}\" (set [phase2] phi_input back, or train Phase 2 afresh)",
                        cp.weights.phi_input.as_str(),
                        cfg.phi_input.as_str()
                    ),
                });
            }
            if phi.skip.is_some() != cfg.phi_skip {
                return Err(LearnError::File {
                    file: "phase-2 checkpoint".into(),
                    rule: format!(
                        "phi_skip: the checkpoint was trained with phi_skip = {}, the config asks \
                         for {} (set [phase2] phi_skip back, or train Phase 2 afresh)",
                        phi.skip.is_some(),
                        cfg.phi_skip
                    ),
                });
            }
            if cp.metric.is_some() != (cfg.loss == Phase2Loss::PiSensitivity) {
                return Err(LearnError::File {
                    file: "phase-2 checkpoint".into(),
                    rule: "loss: the checkpoint was trained with the other [phase2] loss (set it \
                           back, or train Phase 2 afresh)"
                        .into(),
                });
            }
            let mut trainer = PhiTrainer::new(
                &phi,
                cfg.learning_rate,
                Some(std::mem::take(&mut cp.optimizer)),
            )
            .map_err(file_err)?;
            if let Some(m) = &cp.metric {
                if m.len() != n_latent * n_latent || m.iter().any(|v| !v.is_finite()) {
                    return Err(LearnError::File {
                        file: "phase-2 checkpoint".into(),
                        rule: format!(
                            "metric: {} values, the loss's M is {n_latent} × {n_latent} finite ones",
                            m.len()
                        ),
                    });
                }
                trainer.set_metric(m, n_latent);
            }
            // a carried Adam is in the checkpoint after the first fine-tuning iteration
            if cp.pi_optimizer.is_some() != (carried && !cp.labels.data.is_empty()) {
                return Err(LearnError::File {
                    file: "phase-2 checkpoint".into(),
                    rule: format!(
                        "finetune_optimizer: the checkpoint was trained with \"{}\" (set it \
                             back, or train Phase 2 afresh)",
                        if carried { "per-iteration" } else { "carried" }
                    ),
                });
            }
            if cfg.action_loss_weight > 0.0 {
                check_action_labels(&cp, cfg)?;
            }
            let first = cp.iteration + 1;
            (cp, trainer, first)
        }
        None => {
            let mut rng = seeded_rng(seed, PHI_INIT_STREAM);
            let input = cfg.phi_input;
            let row_len = input.row_len(n_act);
            // validate() refuses the skip path on rows without the force
            let skip_at = input.force_at(n_act).filter(|_| cfg.phi_skip);
            let phi = PhiWeights::init(row_len, n_latent, skip_at, &mut rng);
            let trainer = PhiTrainer::new(&phi, cfg.learning_rate, None).map_err(file_err)?;
            let mut w = base.clone();
            w.phi = Some(phi);
            w.phi_input = input;
            let fresh = Phase2Checkpoint {
                iteration: 0,
                weights: w,
                optimizer: Vec::new(),
                data: Rollouts::new(row_len),
                new_from: 0,
                metrics: Vec::new(),
                metric: None,
                labels: Labels::new(n_act),
                pi_optimizer: None,
            };
            (fresh, trainer, 0)
        }
    };
    let Phase2Checkpoint {
        mut weights,
        mut data,
        mut metrics,
        mut metric,
        mut labels,
        mut pi_optimizer,
        ..
    } = state;
    let seeds = crate::phase1::eval_seeds(cfg.eval_episodes);
    for it in first..cfg.iterations {
        let t0 = Instant::now();
        let bytes: Arc<[u8]> = weights.to_safetensors().into();
        let rseeds: Vec<u64> = (0..cfg.rollouts_per_iteration)
            .map(|r| rollout_seed(seed, it, r))
            .collect();
        progress.stage(
            &format!("phase 2, iteration {it}: rollouts"),
            rseeds.len() as u64,
        );
        let sensitivity = it == 0 && cfg.loss == Phase2Loss::PiSensitivity;
        let finetune = cfg.first_finetune_iteration().is_some_and(|f| it >= f);
        let record = Record {
            fly_true_z: it == 0,
            sensitivity,
            labels: finetune,
        };
        let results = rollouts(setup, setup.scenario, &bytes, &rseeds, record, &|| {
            progress.advance(1)
        })?;
        progress.finish();
        if sensitivity {
            let m = Sensitivity::metric(results.iter().filter_map(|r| r.sensitivity.as_ref()));
            trainer.set_metric(&m, n_latent);
            metric = Some(m);
        }
        let new_from = data.count();
        for r in &results {
            data.append(&r.data);
            if let Some(l) = &r.labels {
                labels.append(l);
            }
        }
        let collect_s = t0.elapsed().as_secs_f64();
        if progress.should_stop() {
            return Err(LearnError::Interrupted);
        }
        let t1 = Instant::now();
        trainer.set_learning_rate(cfg.learning_rate_at(it));
        let actions = if cfg.action_loss_weight > 0.0 && finetune {
            trainer.set_pi(&weights);
            Some(ActionLabels::new(&weights, &labels, &data, cfg)?)
        } else {
            None
        };
        // phi's updates and pi's fine-tuning do not read each other's result: phi trains on
        // z = mu(e) (its action loss through the pi of before the fine-tuning, `actions`), pi
        // on Phase 1's data and the labels with ẑ as flown. So they run side by side, each on
        // a core (one network's training keeps one busy), to the same bits as one after the
        // other; the progress bar follows phi's updates.
        let (loss, finetuned) = rayon::join(
            || {
                train_updates(
                    &mut trainer,
                    &data,
                    cfg,
                    seed,
                    it,
                    actions.as_ref(),
                    progress,
                )
            },
            || {
                phase1_data.filter(|_| finetune).map(|d| {
                    finetune_pi(
                        &weights,
                        d,
                        &labels,
                        pi_optimizer.take(),
                        cfg.finetune_epochs,
                        cfg.finetune_learning_rate,
                        // Phase 1's minibatch
                        crate::phase1::Phase1Config::default().batch_size,
                        seed,
                        it,
                        &StopOnly(progress),
                    )
                })
            },
        );
        let loss = loss?;
        weights.phi = Some(trainer.weights());
        let pi_loss = finetuned.transpose()?.map(|(pi, loss, adam)| {
            weights.pi = pi;
            pi_optimizer = carried.then_some(adam);
            loss
        });
        let train_s = t1.elapsed().as_secs_f64();

        let eval = evaluate_sama(
            setup,
            eval_scenario,
            &weights.to_safetensors().into(),
            &seeds,
        )?;
        let before = metrics.last().map_or(0.0, |m: &IterationMetrics| m.wall_s);
        let m = IterationMetrics {
            method: base.method.clone(),
            phase: 2,
            iteration: it,
            demos: data.count(),
            samples: data.steps(),
            wall_s: before + collect_s + train_s,
            loss: loss.z,
            eval_ape_m: eval.eval.ape_mean_m,
            eval_robustness: eval.eval.robustness,
            collect_s,
            train_s,
            fallback_labels: 0,
            latent_r2: Some(eval.latent_r2),
            test_ape_m: None,
            test_robustness: None,
            pi_loss,
            action_loss: loss.action,
        };
        progress.iteration(&m);
        metrics.push(m);
        let optimizer = trainer.optimizer_bytes().map_err(file_err)?;
        store.save_phase2(&Phase2Checkpoint {
            iteration: it,
            weights: weights.clone(),
            optimizer,
            data: data.clone(),
            new_from,
            metrics: metrics.clone(),
            metric: metric.clone(),
            labels: labels.clone(),
            pi_optimizer: pi_optimizer.clone(),
        })?;
    }
    if metrics.is_empty() {
        // no iteration ran (iterations = 0): no phi to give
        weights.phi = None;
    }
    Ok(Phase2Outcome {
        windows: data.steps(),
        weights,
        metrics,
    })
}

/// Refuses at load a checkpoint whose labels the action loss could not map with `cfg`: its
/// map ([`ActionLabels::new`]) follows from `rollouts_per_iteration` rollouts per finished
/// iteration and from the first fine-tuning iteration, so a resume with another
/// `iterations`, `rollouts_per_iteration` or `finetune_iterations` would pair labels with
/// the wrong windows.
fn check_action_labels(cp: &Phase2Checkpoint, cfg: &Phase2Config) -> Result<(), LearnError> {
    let want = (cp.iteration + 1) * cfg.rollouts_per_iteration;
    if cp.data.count() != want {
        return Err(LearnError::File {
            file: "phase-2 checkpoint".into(),
            rule: format!(
                "phase2.rollouts_per_iteration: the checkpoint holds {} rollouts after {} \
                 iterations, the config's {} per iteration make {want}, and the action loss \
                 maps its labels by them (set it back, or train Phase 2 afresh)",
                cp.data.count(),
                cp.iteration + 1,
                cfg.rollouts_per_iteration
            ),
        });
    }
    ActionLabels::new(&cp.weights, &cp.labels, &cp.data, cfg).map(|_| ())
}

/// A [`Progress`] that shows nothing and stops when `.0` stops: for work that runs beside a
/// stage that `.0` shows.
struct StopOnly<'a>(&'a dyn Progress);

impl Progress for StopOnly<'_> {
    fn should_stop(&self) -> bool {
        self.0.should_stop()
    }
}

/// The fine-tuning's expert labels by rollout and step, for phi's action loss
/// ([`Phase2Config::action_loss_weight`]).
struct ActionLabels<'a> {
    weights: &'a PolicyWeights,
    labels: &'a Labels,
    /// Per rollout of the data, the index of its first label (None: not labelled).
    first: Vec<Option<usize>>,
    every: usize,
}

impl<'a> ActionLabels<'a> {
    /// The rollouts of the fine-tuning iterations are labelled at steps 0, `every`, 2 ·
    /// `every`, … in the order they were recorded: the map follows from the rollouts' lengths
    /// (and so needs nothing more in a checkpoint); a count that does not add up is an error.
    fn new(
        weights: &'a PolicyWeights,
        labels: &'a Labels,
        data: &Rollouts,
        cfg: &Phase2Config,
    ) -> Result<Self, LearnError> {
        let every = label_every();
        let from = cfg
            .first_finetune_iteration()
            .map_or(data.count(), |f| f * cfg.rollouts_per_iteration);
        let mut first = vec![None; data.count()];
        let mut next = 0;
        for (r, f) in first.iter_mut().enumerate().skip(from) {
            *f = Some(next);
            next += data.lens[r].div_ceil(every);
        }
        if next != labels.data.len() {
            return Err(LearnError::File {
                file: "phase-2 checkpoint".into(),
                rule: format!(
                    "the fine-tuning's labels ({}) are not those of its rollouts ({next}): \
                     were phase2.iterations, rollouts_per_iteration or finetune_iterations \
                     changed since the checkpoint? Train Phase 2 afresh",
                    labels.data.len()
                ),
            });
        }
        Ok(ActionLabels {
            weights,
            labels,
            first,
            every,
        })
    }

    /// Appends to `batch` the labels of rollout `r`'s windows `t0..t0 + b`, chunk `c` of the
    /// minibatch (its windows newest first, as [`Rollouts::chunk`] lays them out).
    fn add_chunk(&self, r: usize, t0: usize, b: usize, c: usize, batch: &mut ActionBatch) {
        let Some(start) = self.first[r] else { return };
        let n_act = self.weights.n_act();
        for t in (t0.div_ceil(self.every) * self.every..t0 + b).step_by(self.every) {
            let i = start + t / self.every;
            batch.windows.push((c * b + (t0 + b - 1 - t)) as i64);
            let (o0, a0) = (batch.obs.len(), batch.act.len());
            batch.obs.resize(o0 + N_OBS, 0.0);
            batch.act.resize(a0 + n_act, 0.0);
            crate::phase1::normalized_sample(
                self.weights,
                &self.labels.data,
                i,
                &mut batch.obs[o0..],
                &mut batch.act[a0..],
            );
        }
    }
}

/// `updates_per_iteration` Adam steps on minibatches drawn by (seed, iteration, step): each
/// chunk is a rollout drawn in proportion to the chunks it holds and a uniform start; with
/// `actions`, the action loss over the labels inside the chunks. Returns the mean batch losses:
/// ℓ_z over every step, ℓ_a over the steps whose chunks held labels (none if no step did).
fn train_updates(
    trainer: &mut PhiTrainer,
    data: &Rollouts,
    cfg: &Phase2Config,
    seed: u64,
    iteration: usize,
    actions: Option<&ActionLabels>,
    progress: &dyn Progress,
) -> Result<PhiStepLoss, LearnError> {
    let b = cfg.windows_per_chunk;
    // chunk starts per rollout, cumulated
    let mut cum = Vec::with_capacity(data.count());
    let mut total = 0u64;
    for n in &data.lens {
        total += (*n + 1).saturating_sub(b) as u64;
        cum.push(total);
    }
    if total == 0 {
        return Ok(PhiStepLoss {
            z: f64::NAN,
            action: None,
        });
    }
    progress.stage(
        &format!("phase 2, iteration {iteration}: training phi"),
        cfg.updates_per_iteration as u64,
    );
    let d = data.row_len;
    let mut sum = 0.0;
    let (mut sum_a, mut n_a) = (0.0, 0usize);
    for step in 0..cfg.updates_per_iteration {
        let mut rng = seeded_rng(
            seed,
            BATCH_STREAM + ((iteration as u64) << 24) + step as u64,
        );
        let mut rows = Vec::with_capacity(cfg.chunks_per_batch * (b + PHI_SPAN - 1) * d);
        let mut z = Vec::with_capacity(cfg.chunks_per_batch * b * N_LATENT);
        let mut batch = actions.map(|_| ActionBatch {
            weight: cfg.action_loss_weight,
            ..ActionBatch::default()
        });
        for c in 0..cfg.chunks_per_batch {
            let k = rng.next_u64() % total;
            let r = cum.partition_point(|c| *c <= k);
            let t0 = (k - if r == 0 { 0 } else { cum[r - 1] }) as usize;
            data.chunk(r, t0, b, &mut rows, &mut z);
            if let (Some(a), Some(batch)) = (actions, batch.as_mut()) {
                a.add_chunk(r, t0, b, c, batch);
            }
        }
        let loss = trainer.step(rows, cfg.chunks_per_batch, d, z, batch);
        sum += loss.z;
        if let Some(l_a) = loss.action {
            sum_a += l_a;
            n_a += 1;
        }
        progress.advance(1);
        if progress.should_stop() {
            progress.finish();
            return Err(LearnError::Interrupted);
        }
    }
    progress.finish();
    Ok(PhiStepLoss {
        z: sum / cfg.updates_per_iteration as f64,
        action: (n_a > 0).then(|| sum_a / n_a as f64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::RefFrame;
    use crate::weights::Architecture;

    /// Two iterations of one rollout each, the second a fine-tuning one: its labels at steps 0,
    /// 25, 50 (37 … 60 steps), each label's state holding its step in p_x.
    fn labelled(len: [usize; 2]) -> (Rollouts, Labels, Phase2Config) {
        let cfg = Phase2Config {
            iterations: 2,
            rollouts_per_iteration: 1,
            finetune_iterations: 1,
            action_loss_weight: 1.0,
            ..Phase2Config::default()
        };
        let mut data = Rollouts::new(18);
        for n in len {
            data.push(&[0.0; 18], &vec![0.0; 18 * n], &vec![0.0; N_LATENT * n]);
        }
        let mut labels = Labels::new(6);
        let window = sama_sim::Trajectory::resolve("heart").unwrap().window(1.0);
        let e = sama_sim::EnvParams::from_array([1.5; 13]);
        for t in (0..len[1]).step_by(label_every()) {
            labels.data.push_context(&window, &e);
            let x = sama_sim::State::from_fn(|i, _| if i == 0 { t as f64 } else { 0.0 });
            labels
                .data
                .push_sample(&x, &sama_sim::RotorThrusts::zeros(6));
        }
        (data, labels, cfg)
    }

    #[test]
    fn the_action_loss_reads_the_label_of_each_labelled_window() {
        let arch = Architecture {
            n_act: 6,
            n_latent: 8,
            pi_hidden: 16,
            mu_hidden: 8,
        };
        let mut rng = sama_sim::process::seeded_rng(0, 0);
        let w = PolicyWeights::init(&arch, RefFrame::Absolute, "sama-100-ft", &mut rng);
        let (data, labels, cfg) = labelled([40, 60]);
        let a = ActionLabels::new(&w, &labels, &data, &cfg).unwrap();
        // rollout 0 is not labelled; rollout 1's windows 20…59 as chunk 1 of 40 windows
        let mut batch = ActionBatch::default();
        a.add_chunk(0, 0, 40, 0, &mut batch);
        assert!(batch.windows.is_empty());
        a.add_chunk(1, 20, 40, 1, &mut batch);
        // steps 25 and 50; a chunk lays its windows out newest first (step t0 + b − 1 first)
        assert_eq!(batch.windows, [40 + (59 - 25), 40 + (59 - 50)]);
        let p_x = |k: usize| batch.obs[k * N_OBS] * w.obs_norm.std[0] + w.obs_norm.mean[0];
        assert_eq!((p_x(0), p_x(1)), (25.0, 50.0));
        assert_eq!(batch.act.len(), 2 * 6);
        // labels that are not the rollouts' are refused
        let (data, labels, cfg) = labelled([40, 60]);
        let short = Rollouts {
            lens: vec![40, 30],
            ..data.clone()
        };
        assert!(ActionLabels::new(&w, &labels, &short, &cfg).is_err());
    }
}

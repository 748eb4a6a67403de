//! The learned controllers: `sama` (pi with ẑ from the adaptation module phi, deployable),
//! `sama-true-z` (pi with z = mu(e) from the true e, the Phase-1 policy) and `sa` (pi without
//! z). They fly on `sama-policy`, the `no_std` inference that goes onboard, from the
//! safetensors bytes of the policy.

use std::sync::Arc;

use sama_policy::{History, Policy};
use sama_sim::{
    Access, Controller, EnvParams, Latent, Observation, RotorThrusts, StepRecord, N_LATENT,
};

use crate::features::{environment, observation, N_ENV, N_OBS, N_STATE};
use crate::weights::{PolicyWeights, WeightsError};

/// A Phase-1 policy as a controller.
#[derive(Debug, Clone)]
pub struct PolicyController {
    policy: Policy<Arc<[u8]>>,
    obs: Vec<f32>,
    env: Vec<f32>,
    z: Vec<f32>,
    out: Vec<f32>,
    name: &'static str,
}

/// Why a weights file cannot make the controller asked for.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The bytes are not a policy `sama-policy` can fly.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// `sama-true-z` needs mu; the file is an SA policy.
    #[error("{0}: controller `sama-true-z` needs an encoder mu, but this policy has none (an SA policy: use `sa`)")]
    NeedsEncoder(String),
    /// `sa` takes no latent; the file has mu.
    #[error("{0}: controller `sa` flies a policy without latent, but this policy has an encoder mu (use `sama-true-z`)")]
    HasEncoder(String),
    /// `sama` needs phi; the file ends after Phase 1.
    #[error("{0}: controller `sama` needs the adaptation module phi, but this policy has none (Phase 2 has not run: `sama train --resume DIR`, or fly `sama-true-z`)")]
    NeedsPhi(String),
    /// `sama` needs a latent; the file is an SA policy, which has no Phase 2.
    #[error("{0}: controller `sama` needs an encoder mu and the adaptation module phi, but this is an SA policy, which has neither (use `sa`)")]
    SaNotSama(String),
}

fn read_policy(bytes: Arc<[u8]>, file: &str) -> Result<Policy<Arc<[u8]>>, PolicyError> {
    Ok(Policy::from_bytes(bytes).map_err(|e| WeightsError {
        file: file.to_string(),
        rule: e.to_string(),
    })?)
}

fn to_thrusts(out: &[f32]) -> RotorThrusts {
    let mut a = RotorThrusts::zeros(out.len());
    for (t, v) in a.as_mut_slice().iter_mut().zip(out) {
        *t = *v as f64;
    }
    a
}

/// x as f32.
pub(crate) fn state_f32(x: &sama_sim::State) -> [f32; N_STATE] {
    let mut x32 = [0.0f32; N_STATE];
    for (d, s) in x32.iter_mut().zip(x.iter()) {
        *d = *s as f32;
    }
    x32
}

impl PolicyController {
    fn new(bytes: Arc<[u8]>, file: &str, name: Option<&'static str>) -> Result<Self, PolicyError> {
        let policy = read_policy(bytes, file)?;
        let has_mu = policy.n_latent() > 0;
        let name = match name {
            Some("sama-true-z") if !has_mu => return Err(PolicyError::NeedsEncoder(file.into())),
            Some("sa") if has_mu => return Err(PolicyError::HasEncoder(file.into())),
            Some(n) => n,
            None if has_mu => "sama-true-z",
            None => "sa",
        };
        Ok(PolicyController {
            obs: vec![0.0; N_OBS],
            env: vec![0.0; N_ENV],
            z: vec![0.0; policy.n_latent()],
            out: vec![0.0; policy.n_act()],
            policy,
            name,
        })
    }

    /// `sama-true-z`: pi with z = mu(e) from the true e (privileged), from the bytes of a
    /// weights file called `file`.
    pub fn true_z(bytes: Arc<[u8]>, file: &str) -> Result<Self, PolicyError> {
        Self::new(bytes, file, Some("sama-true-z"))
    }

    /// `sa`: pi on state and reference alone.
    pub fn sa(bytes: Arc<[u8]>, file: &str) -> Result<Self, PolicyError> {
        Self::new(bytes, file, Some("sa"))
    }

    /// The student of DAgger (and of every evaluation during training) flying `weights`:
    /// `sama-true-z` if the policy has mu, else `sa`. Clones share the bytes.
    pub fn student(weights: &PolicyWeights) -> Result<Self, PolicyError> {
        Self::new(weights.to_safetensors().into(), "<student>", None)
    }

    /// Rotor thrusts out.
    pub fn n_act(&self) -> usize {
        self.policy.n_act()
    }
}

impl Controller for PolicyController {
    fn name(&self) -> &str {
        self.name
    }

    fn access(&self) -> Access {
        if self.policy.n_latent() > 0 {
            Access::Privileged
        } else {
            Access::Observed
        }
    }

    fn reset(&mut self) {}

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        observation(
            obs.state,
            obs.reference,
            self.policy.ref_frame(),
            &mut self.obs,
        );
        if self.policy.n_latent() > 0 {
            match obs.privileged {
                Some(e) => environment(e, &mut self.env),
                // the runner gives e to privileged controllers; without it there is no z
                None => self.env.fill(f32::NAN),
            }
            self.policy.encode(&self.env, &mut self.z);
        }
        self.policy.act(&self.obs, &self.z, &mut self.out);
        to_thrusts(&self.out)
    }

    fn latent(&self) -> Option<Latent> {
        if self.z.len() != N_LATENT {
            return None;
        }
        let mut z = [0.0; N_LATENT];
        for (d, s) in z.iter_mut().zip(&self.z) {
            *d = *s as f64;
        }
        Some(Latent {
            z,
            z_hat: [f64::NAN; N_LATENT],
        })
    }
}

/// `sama`: a_t = pi(x_t, ẑ_t, x_ref) with ẑ_t = phi(x_{t−400:t−1}, a_{t−400:t−1}) (paper
/// §III-B, the Phase-2 pair of equations), from state, reference and its own past actions
/// only; phi runs incrementally on `sama-policy` (the history starts as 400 copies of
/// (x₀, mean thrust), see [`sama_policy::History`]).
#[derive(Debug, Clone)]
pub struct SamaController {
    policy: Policy<Arc<[u8]>>,
    history: Box<History>,
    started: bool,
    obs: Vec<f32>,
    z_hat: Vec<f32>,
    out: Vec<f32>,
    applied: Vec<f32>,
    limits: (f32, f32),
}

impl SamaController {
    /// From the bytes of a weights file called `file`, which must hold phi.
    pub fn new(bytes: Arc<[u8]>, file: &str) -> Result<Self, PolicyError> {
        let policy = read_policy(bytes, file)?;
        if policy.n_latent() == 0 {
            return Err(PolicyError::SaNotSama(file.into()));
        }
        if !policy.has_phi() {
            return Err(PolicyError::NeedsPhi(file.into()));
        }
        Ok(SamaController {
            obs: vec![0.0; N_OBS],
            z_hat: vec![0.0; policy.n_latent()],
            out: vec![0.0; policy.n_act()],
            applied: vec![0.0; policy.n_act()],
            limits: (f32::NEG_INFINITY, f32::INFINITY),
            history: Box::new(History::new()),
            started: false,
            policy,
        })
    }

    /// The rotor limits [N] of the vehicle flown: the history holds the thrusts as the rotors
    /// apply them (saturated), not as pi asked for them; a flight controller knows both.
    pub fn with_thrust_limits(mut self, (min_n, max_n): (f64, f64)) -> Self {
        self.limits = (min_n as f32, max_n as f32);
        self
    }

    /// The rotor thrusts of the last action as pushed into the history (saturated) [N].
    pub fn applied(&self) -> &[f32] {
        &self.applied
    }

    /// The history row of the last action (normalized, [`Policy::phi_input_len`] entries
    /// first).
    pub fn last_row(&self) -> &[f32] {
        &self.history.last_row()[..]
    }

    /// Rotor thrusts out.
    pub fn n_act(&self) -> usize {
        self.policy.n_act()
    }

    /// The policy flown.
    pub fn policy(&self) -> &Policy<Arc<[u8]>> {
        &self.policy
    }

    /// Pi's observation of the last step ([`crate::features::observation`]).
    pub(crate) fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// ẑ of the last action.
    pub fn z_hat(&self) -> &[f32] {
        &self.z_hat
    }

    /// One action with latent `z` instead of ẑ if given (Phase 2's first rollouts); ẑ is
    /// estimated and the pair pushed either way.
    pub(crate) fn step(&mut self, obs: &Observation, z: Option<&[f32]>) -> RotorThrusts {
        let x = state_f32(obs.state);
        if !self.started {
            self.policy.phi_reset(&mut self.history, &x);
            self.started = true;
        }
        self.policy.phi_estimate(&self.history, &mut self.z_hat);
        observation(
            obs.state,
            obs.reference,
            self.policy.ref_frame(),
            &mut self.obs,
        );
        let z = z.unwrap_or(&self.z_hat);
        self.policy.act(&self.obs, z, &mut self.out);
        for (a, o) in self.applied.iter_mut().zip(&self.out) {
            *a = o.clamp(self.limits.0, self.limits.1);
        }
        self.policy.phi_push(&mut self.history, &x, &self.applied);
        to_thrusts(&self.out)
    }

    /// z = mu(e) for evaluation (the encoder sees the true e; the controller never does).
    pub fn true_latent(&self, e: &EnvParams) -> [f64; N_LATENT] {
        let mut env = [0.0f32; N_ENV];
        environment(e, &mut env);
        let mut z = [0.0f32; N_LATENT];
        self.policy.encode(&env, &mut z);
        z.map(|v| v as f64)
    }

    /// Fills z = mu(e) into the latents of a logged episode from the e it logged.
    pub fn log_true_latent(&self, log: &mut [StepRecord]) {
        for r in log {
            if let Some(l) = &mut r.latent {
                l.z = self.true_latent(&r.params);
            }
        }
    }
}

impl Controller for SamaController {
    fn name(&self) -> &str {
        "sama"
    }

    fn reset(&mut self) {
        self.started = false;
    }

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        self.step(obs, None)
    }

    fn latent(&self) -> Option<Latent> {
        let mut z_hat = [f64::NAN; N_LATENT];
        for (d, s) in z_hat.iter_mut().zip(&self.z_hat) {
            *d = *s as f64;
        }
        Some(Latent {
            z: [f64::NAN; N_LATENT],
            z_hat,
        })
    }
}

/// R² of ẑ against z over the steps of one episode: pooled (1 − Σ_d SS_res,d / Σ_d SS_tot,d,
/// the fraction of z's variation over the episode that ẑ follows) and the mean over the
/// dimensions of their own R². `z` and `z_hat` are row-major `[steps, n]`. A dimension in
/// which z does not vary over the episode (variance ≤ [`R2_MIN_VARIANCE`], e.g. every
/// dimension in a scenario without switches) has no R² and is left out of both; with none
/// left there is no R² (None).
pub fn latent_r2(z: &[f32], z_hat: &[f32], n: usize) -> Option<(f64, f64)> {
    let steps = z.len() / n.max(1);
    let mut mean = vec![0.0f64; n];
    for r in z.chunks_exact(n) {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += *v as f64 / steps as f64;
        }
    }
    let (mut res, mut tot) = (vec![0.0f64; n], vec![0.0f64; n]);
    for (r, h) in z.chunks_exact(n).zip(z_hat.chunks_exact(n)) {
        for d in 0..n {
            res[d] += (r[d] as f64 - h[d] as f64).powi(2);
            tot[d] += (r[d] as f64 - mean[d]).powi(2);
        }
    }
    let varies: Vec<usize> = (0..n)
        .filter(|&d| tot[d] > R2_MIN_VARIANCE * steps as f64)
        .collect();
    if varies.is_empty() {
        return None;
    }
    let (sr, st) = varies
        .iter()
        .fold((0.0, 0.0), |(a, b), &d| (a + res[d], b + tot[d]));
    let per_dim = varies.iter().map(|&d| 1.0 - res[d] / tot[d]).sum::<f64>() / varies.len() as f64;
    Some((1.0 - sr / st, per_dim))
}

/// Variance of a latent dimension over an episode below which [`latent_r2`] counts it as
/// constant (z is O(1); an f32 constant read back through its f64 mean varies by ~1e-14).
pub const R2_MIN_VARIANCE: f64 = 1e-10;

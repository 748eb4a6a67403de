//! The learned controllers: `sama-true-z` (pi with z = mu(e) from the true e, the Phase-1
//! policy) and `sa` (pi without z). They fly on `sama-policy`, the `no_std` inference that goes
//! onboard, from the safetensors bytes of the policy.

use std::sync::Arc;

use sama_policy::Policy;
use sama_sim::{Access, Controller, Latent, Observation, RotorThrusts, N_LATENT};

use crate::features::{environment, observation, N_ENV, N_OBS};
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
}

impl PolicyController {
    fn new(bytes: Arc<[u8]>, file: &str, name: Option<&'static str>) -> Result<Self, PolicyError> {
        let policy = Policy::from_bytes(bytes).map_err(|e| WeightsError {
            file: file.to_string(),
            rule: e.to_string(),
        })?;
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
        let mut a = RotorThrusts::zeros(self.out.len());
        for (t, v) in a.as_mut_slice().iter_mut().zip(&self.out) {
            *t = *v as f64;
        }
        a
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

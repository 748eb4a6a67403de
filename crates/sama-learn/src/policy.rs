//! The learned controllers flown from [`PolicyWeights`]: `sama-true-z` (pi with z = mu(e) from
//! the true e, the Phase-1 policy) and `sa` (pi without z).

use std::sync::Arc;

use sama_sim::{Access, Controller, Latent, Observation, RotorThrusts, N_LATENT};

use crate::features::{environment, observation, N_ENV, N_OBS};
use crate::weights::{PolicyWeights, Workspace};

/// A Phase-1 policy as a controller.
#[derive(Debug, Clone)]
pub struct PolicyController {
    weights: Arc<PolicyWeights>,
    ws: Workspace,
    obs: Vec<f32>,
    env: Vec<f32>,
    z: Vec<f32>,
    out: Vec<f32>,
    name: &'static str,
}

/// Why a weights file cannot make the controller asked for.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// `sama-true-z` needs mu; the file is an SA policy.
    #[error("controller `{0}` needs an encoder mu, but the run's policy has none (an SA policy: use `sa`)")]
    NeedsEncoder(&'static str),
    /// `sa` takes no latent; the file has mu.
    #[error("controller `sa` flies a policy without latent, but the run's policy has an encoder mu (use `sama-true-z`)")]
    HasEncoder,
}

impl PolicyController {
    fn new(weights: Arc<PolicyWeights>, name: &'static str) -> Self {
        PolicyController {
            ws: weights.workspace(),
            obs: vec![0.0; N_OBS],
            env: vec![0.0; N_ENV],
            z: vec![0.0; weights.n_latent()],
            out: vec![0.0; weights.n_act()],
            weights,
            name,
        }
    }

    /// `sama-true-z`: pi with z = mu(e) from the true e (privileged).
    pub fn true_z(weights: Arc<PolicyWeights>) -> Result<Self, PolicyError> {
        if weights.mu.is_none() {
            return Err(PolicyError::NeedsEncoder("sama-true-z"));
        }
        Ok(Self::new(weights, "sama-true-z"))
    }

    /// `sa`: pi on state and reference alone.
    pub fn sa(weights: Arc<PolicyWeights>) -> Result<Self, PolicyError> {
        if weights.mu.is_some() {
            return Err(PolicyError::HasEncoder);
        }
        Ok(Self::new(weights, "sa"))
    }

    /// Either, by whether the weights have mu (what DAgger's student is).
    pub fn student(weights: Arc<PolicyWeights>) -> Self {
        let name = if weights.mu.is_some() {
            "sama-true-z"
        } else {
            "sa"
        };
        Self::new(weights, name)
    }

    /// The weights flown.
    pub fn weights(&self) -> &PolicyWeights {
        &self.weights
    }
}

impl Controller for PolicyController {
    fn name(&self) -> &str {
        self.name
    }

    fn access(&self) -> Access {
        if self.weights.mu.is_some() {
            Access::Privileged
        } else {
            Access::Observed
        }
    }

    fn reset(&mut self) {}

    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let w = &self.weights;
        observation(obs.state, obs.reference, w.ref_frame, &mut self.obs);
        if w.mu.is_some() {
            match obs.privileged {
                Some(e) => environment(e, &mut self.env),
                // the runner gives e to privileged controllers; without it there is no z
                None => self.env.fill(f32::NAN),
            }
            w.encode(&self.env, &mut self.ws, &mut self.z);
        }
        w.act(&self.obs, &self.z, &mut self.ws, &mut self.out);
        let mut a = RotorThrusts::zeros(self.out.len());
        for (t, v) in a.as_mut_slice().iter_mut().zip(&self.out) {
            *t = *v as f64;
        }
        a
    }

    fn latent(&self) -> Option<Latent> {
        if self.weights.mu.is_none() || self.z.len() != N_LATENT {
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

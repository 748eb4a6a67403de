//! Metrics of a controller over seeded episodes: APE, robustness, R² of ẑ (paper §V), the time
//! per action (paper Table III), and recorded episodes for the figures.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use sama_learn::phase2::evaluate_sama_episodes;
use sama_learn::{CollectSetup, EvalSummary};
use sama_sim::{
    run_episode, Controller, ControllerStats, Environment, Episode, EpisodeConfig, EpisodeSummary,
    Observation, RotorThrusts,
};

use crate::controllers::Prototype;
use crate::EvalError;

/// APE and robustness of one controller over seeded episodes (one row of `sama eval`);
/// robustness tolerances: docs/reproduce.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerEval {
    /// The controller's name.
    pub controller: String,
    /// APE mean and SD, robustness, episodes flown and completed (in JSON, fields of this
    /// object).
    #[serde(flatten)]
    pub summary: EvalSummary,
    /// `sama`: mean over episodes of the pooled R² of ẑ against z = mu(e).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_r2: Option<f64>,
    /// `sama`: mean over episodes and latent dimensions of the per-dimension R².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_r2_per_dim: Option<f64>,
}

/// `proto`, called `name`, flown on the realizations `seeds` of `setup.scenario` (in parallel;
/// the same numbers as serially).
pub fn evaluate(
    name: &str,
    proto: &Prototype,
    setup: &CollectSetup,
    seeds: &[u64],
) -> Result<ControllerEval, EvalError> {
    Ok(evaluate_episodes(name, proto, setup, seeds)?.0)
}

/// [`evaluate`], and each episode's summary in the order of `seeds` (which realizations were
/// not robust, for `sama eval`).
pub fn evaluate_episodes(
    name: &str,
    proto: &Prototype,
    setup: &CollectSetup,
    seeds: &[u64],
) -> Result<(ControllerEval, Vec<EpisodeSummary>), EvalError> {
    let (episodes, r2) = match proto {
        Prototype::Sama(c) => {
            let (s, episodes) =
                evaluate_sama_episodes(setup, setup.scenario, c.policy().bytes(), seeds)?;
            (episodes, Some((s.latent_r2, s.latent_r2_per_dim)))
        }
        _ => {
            let make = || proto.make();
            let episodes = sama_learn::evaluate_episodes(
                setup.vehicle,
                setup.scenario,
                setup.trajectory,
                &make,
                seeds,
            );
            (episodes, None)
        }
    };
    let row = ControllerEval {
        controller: name.to_string(),
        summary: EvalSummary::from_episodes(&episodes),
        latent_r2: r2.map(|r| r.0),
        latent_r2_per_dim: r2.map(|r| r.1),
    };
    Ok((row, episodes))
}

/// The time per action of one controller over one episode (a row of `sama bench`, paper
/// Table III) [ms].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionTiming {
    /// The controller's name.
    pub controller: String,
    /// Actions timed.
    pub actions: usize,
    /// Mean [ms].
    pub mean_ms: f64,
    /// Standard deviation [ms].
    pub sd_ms: f64,
    /// Fastest [ms].
    pub min_ms: f64,
    /// Slowest [ms].
    pub max_ms: f64,
    /// Median [ms].
    pub median_ms: f64,
    /// 99th percentile [ms].
    pub p99_ms: f64,
    /// The episode's APE [m].
    pub ape_m: f64,
    /// The controller's solver failures in the episode.
    pub solver_failures: usize,
}

/// Times every `act` call of the controller inside.
struct Timed<'a> {
    inner: &'a mut dyn Controller,
    samples_s: Vec<f64>,
}

impl Controller for Timed<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn access(&self) -> sama_sim::Access {
        self.inner.access()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn act(&mut self, obs: &Observation) -> RotorThrusts {
        let t0 = Instant::now();
        let f = self.inner.act(obs);
        self.samples_s.push(t0.elapsed().as_secs_f64());
        f
    }
    fn stats(&self) -> ControllerStats {
        self.inner.stats()
    }
}

/// Times each action of `proto` over one episode of realization `seed`, on this thread.
pub fn time_actions(
    name: &str,
    proto: &Prototype,
    setup: &CollectSetup,
    seed: u64,
) -> ActionTiming {
    let mut controller = proto.make();
    let mut timed = Timed {
        inner: controller.as_mut(),
        samples_s: Vec::with_capacity(5000),
    };
    let mut env = Environment::new(setup.scenario, setup.vehicle, seed);
    let config = EpisodeConfig {
        record: false,
        ..EpisodeConfig::default()
    };
    let episode = run_episode(
        setup.vehicle,
        &mut env,
        setup.trajectory,
        &mut timed,
        &config,
    );
    let mut ms: Vec<f64> = timed.samples_s.iter().map(|s| s * 1e3).collect();
    ms.sort_by(f64::total_cmp);
    let n = ms.len().max(1) as f64;
    let mean = ms.iter().sum::<f64>() / n;
    let sd = (ms.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let pct = |p: f64| {
        ms.get(((ms.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    ActionTiming {
        controller: name.to_string(),
        actions: ms.len(),
        mean_ms: mean,
        sd_ms: sd,
        min_ms: ms.first().copied().unwrap_or(f64::NAN),
        max_ms: ms.last().copied().unwrap_or(f64::NAN),
        median_ms: pct(0.5),
        p99_ms: pct(0.99),
        ape_m: episode.summary.ape_m,
        solver_failures: episode.summary.solver_failures,
    }
}

/// One recorded episode of `proto` on realization `seed` of `setup.scenario`; for `sama` the
/// log also holds z = mu(e), computed from the logged e after the flight.
pub fn fly_recorded(proto: &Prototype, setup: &CollectSetup, seed: u64) -> Episode {
    let mut controller = proto.make();
    let mut env = Environment::new(setup.scenario, setup.vehicle, seed);
    let config = EpisodeConfig {
        record: true,
        ..EpisodeConfig::default()
    };
    let mut episode = run_episode(
        setup.vehicle,
        &mut env,
        setup.trajectory,
        controller.as_mut(),
        &config,
    );
    if let Prototype::Sama(c) = proto {
        c.log_true_latent(&mut episode.log);
    }
    episode
}

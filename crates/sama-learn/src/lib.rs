//! # sama-learn
//!
//! Learning for sama (paper §III-B, §IV-B, §V-A): the base policy pi and the environment encoder
//! mu trained by DAgger with tube-guided data augmentation from the RTMPC expert (Phase 1), the
//! adaptation module phi trained by regression on z = mu(e) from on-policy rollouts (Phase 2),
//! and the learned controllers `sama`, `sama-true-z` and `sa`.
//!
//! Data flows sim → control → learn: demonstrations are episodes of `sama-sim` labelled by the
//! `sama-control` expert ([`collect`]); the networks train in burn ([`net`]) and fly as plain
//! f32 code ([`weights`], [`policy`]).

pub mod collect;
pub mod data;
pub mod features;
pub mod finetune;
pub mod net;
pub mod phase1;
pub mod phase2;
pub mod policy;
pub mod run;
pub mod weights;

pub use collect::{evaluate, evaluate_episodes, CollectSetup, EvalSummary};
pub use phase1::{
    run_phase1, Checkpoint, CheckpointStore, IterationMetrics, LearnError, MemoryStore, Method,
    Phase1Config, Progress, Quiet,
};
pub use phase2::{
    run_phase2, AdaptationSummary, FinetuneOptimizer, Phase2Config, Phase2Loss, Phase2Store,
};
pub use policy::{PolicyController, SamaController};
pub use run::{RunDir, TrainConfig, RUN_FORMAT};
pub use weights::{PolicyWeights, WeightsError};

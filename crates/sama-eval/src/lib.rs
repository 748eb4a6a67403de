//! # sama-eval
//!
//! Evaluation and reproduction for sama (paper §V): the controllers by name ([`controllers`]),
//! APE, robustness and R² over seeded episodes and the time per action ([`metrics`]), each of
//! the paper's tables and figures as one function ([`experiments`]), the figures as PNG and SVG
//! ([`plot`]) and the report with the paper's numbers beside ours ([`report`]).
//!
//! Data flows sim → control → learn → eval: this crate flies the controllers of the three below
//! and trains through `sama-learn`; it prints nothing (progress goes through
//! [`sama_learn::Progress`] and callbacks).

pub mod controllers;
mod error;
pub mod experiments;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod train;

pub use controllers::{Prototype, CONTROLLER_NAMES};
pub use error::EvalError;
pub use experiments::{reproduce, ReproduceConfig, ReproduceDir, Results, Step, Timing};
pub use metrics::{
    evaluate, evaluate_episodes, fly_recorded, time_actions, ActionTiming, ControllerEval,
};
pub use report::{write_report, Checks, ResultsFile};

//! Errors of evaluation and reproduction.

use sama_learn::LearnError;

/// What can go wrong while evaluating or reproducing.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A user config, scenario, vehicle or trajectory is bad (names the file and field).
    #[error(transparent)]
    Config(#[from] sama_sim::ConfigError),
    /// Training, a run directory or a weights file failed.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// A learned controller cannot be built from its file.
    #[error(transparent)]
    Policy(#[from] sama_learn::policy::PolicyError),
    /// The LQR design at a vehicle's nominal e failed (its hover model is not stabilizable).
    #[error(
        "vehicle `{vehicle}`: the LQR design at its nominal parameters (the middle of \
         params.train) failed: {error}"
    )]
    Design {
        /// The vehicle's name.
        vehicle: String,
        /// Why the DARE failed (not a `source`: the CLI prints the chain of sources, and
        /// would say it twice).
        error: sama_control::DareError,
    },
    /// A wrong name or a missing argument.
    #[error("{0}")]
    Usage(String),
    /// A controller name that does not exist.
    #[error("unknown controller `{name}`: expected one of {expected}")]
    UnknownController {
        /// The name given.
        name: String,
        /// The names that exist, comma separated.
        expected: String,
    },
    /// A file could not be written or read.
    #[error("{file}: {rule}")]
    File {
        /// The file.
        file: String,
        /// What went wrong.
        rule: String,
    },
}

impl EvalError {
    /// A file error.
    pub fn file(path: &std::path::Path, rule: impl std::fmt::Display) -> Self {
        EvalError::File {
            file: path.display().to_string(),
            rule: rule.to_string(),
        }
    }
}

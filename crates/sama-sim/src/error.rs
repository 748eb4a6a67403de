//! Errors on user input: every message names the file, the field and the rule it broke.

use std::path::Path;

/// An error in a file or a name that a user gave (vehicle, scenario, trajectory, parameters).
///
/// The `Display` form is one line, suitable for the CLI's stderr.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file as the user named it.
        file: String,
        /// What the operating system said.
        reason: String,
    },
    /// The file is not valid TOML/CSV, or a field has the wrong type or is unknown.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file as the user named it.
        file: String,
        /// 1-based line of the offending text.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A field parsed but breaks a rule (a negative mass, an empty range, …).
    #[error("{file}: field `{field}`: {rule}")]
    Invalid {
        /// The file as the user named it.
        file: String,
        /// The field path, e.g. `params.train.mass`.
        field: String,
        /// The rule, with the value found.
        rule: String,
    },
    /// A built-in name that does not exist.
    #[error(
        "unknown {kind} `{name}`: expected one of {expected}, or a path to a {extension} file"
    )]
    UnknownName {
        /// What was named (scenario, vehicle, trajectory).
        kind: &'static str,
        /// The name given.
        name: String,
        /// The built-in names, comma separated.
        expected: String,
        /// The file extension of a user file (toml, csv).
        extension: &'static str,
    },
}

impl ConfigError {
    /// Shorthand for [`ConfigError::Invalid`].
    pub fn invalid(file: &str, field: impl Into<String>, rule: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            field: field.into(),
            rule: rule.into(),
        }
    }

    /// The same error with the field named inside `section` of a larger file (`horizon` of an
    /// expert config is `expert.horizon` in a training config).
    pub fn in_section(self, section: &str) -> Self {
        match self {
            ConfigError::Invalid { file, field, rule } => ConfigError::Invalid {
                file,
                field: format!("{section}.{field}"),
                rule,
            },
            e => e,
        }
    }
}

/// Reads a file to a string, naming the file in the error.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        file: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Parses TOML into `T`, turning toml's multi-line report into one line with the line number.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
            .unwrap_or(1);
        ConfigError::Parse {
            file: file.to_string(),
            line,
            message: e.message().trim().replace('\n', " "),
        }
    })
}

/// Checks that a value is finite, naming the field otherwise.
pub(crate) fn check_finite(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be finite, got {v}"),
        ))
    }
}

/// serde `deserialize_with` for a fixed-length array field: exactly `N` entries. serde's own
/// array impl reads the first `N` and, under the `toml` crate, ignores the rest, so
/// `mass = [1.0, 1.3, 1.6]` would silently become `[1.0, 1.3]`.
pub fn exact_array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    use serde::Deserialize;
    struct Entries(usize);
    impl serde::de::Expected for Entries {
        fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an array of {} numbers", self.0)
        }
    }
    let v = Vec::<T>::deserialize(d)?;
    let len = v.len();
    v.try_into()
        .map_err(|_| serde::de::Error::invalid_length(len, &Entries(N)))
}

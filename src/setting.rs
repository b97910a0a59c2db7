//! The settings a user gives, named as each front end spells them, and their checks.
//!
//! A setting is checked once, by the option type it belongs to (a fit's, a render's, an integrator's),
//! and a setting out of range is a [`SettingError`] naming it by its [`Key`]. The key is the setting's
//! Python keyword; the command line's option is the same with dashes, so that one check gives each
//! front end a message in its own words ([`Message`]):
//!
//! | front end | a value | a flag |
//! |---|---|---|
//! | [`Front::Cli`] (the `Display` of every error) | `--time-limit -1` | `--ignore-nonfinite` |
//! | [`Front::Python`] | `time_limit = -1` | `ignore_nonfinite=True` |

use std::fmt::Display;
use std::time::Duration;

/// A front end, for the spelling of the settings in its messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Front {
    /// The command line: `--time-limit 3`.
    #[default]
    Cli,
    /// The Python package: `time_limit = 3`.
    Python,
}

/// A setting, named by its Python keyword (`time_limit`; on the command line `--time-limit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Key(pub &'static str);

impl Key {
    /// The setting's name as `front` spells it.
    pub fn name(self, front: Front) -> String {
        match front {
            Front::Cli => format!("--{}", self.0.replace('_', "-")),
            Front::Python => self.0.to_string(),
        }
    }

    /// The setting with a value: `--spp 3`, `spp = 3`.
    pub fn with_value(self, value: impl Display, front: Front) -> String {
        match front {
            Front::Cli => format!("{} {value}", self.name(front)),
            Front::Python => format!("{} = {value}", self.0),
        }
    }

    /// The setting as a switch turned on: `--ignore-nonfinite`, `ignore_nonfinite=True`.
    pub fn flag(self, front: Front) -> String {
        match front {
            Front::Cli => self.name(front),
            Front::Python => format!("{}=True", self.0),
        }
    }
}

/// A message in the words of a front end: the settings it names spelled as `front` spells them.
pub trait Message {
    /// The message for `front`.
    fn message(&self, front: Front) -> String;
}

/// A setting out of its range: which, the value given, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.message(Front::Cli))]
pub struct SettingError {
    /// The setting.
    pub key: Key,
    /// The value given, as text.
    pub value: String,
    /// What is wrong with it.
    pub problem: String,
}

impl SettingError {
    /// `key` with `value` is out of range: `problem`.
    pub fn new(key: Key, value: impl Display, problem: impl Into<String>) -> Self {
        Self {
            key,
            value: value.to_string(),
            problem: problem.into(),
        }
    }
}

impl Message for SettingError {
    fn message(&self, front: Front) -> String {
        format!(
            "{}: {}",
            self.key.with_value(&self.value, front),
            self.problem
        )
    }
}

/// Two settings that exclude each other, both given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.message(Front::Cli))]
pub struct ConflictError {
    /// The first setting and its value.
    pub first: (Key, String),
    /// The second setting and its value.
    pub second: (Key, String),
    /// Why they exclude each other.
    pub why: String,
}

impl Message for ConflictError {
    fn message(&self, front: Front) -> String {
        format!(
            "{} cannot be used with {}: {}",
            self.first.0.with_value(&self.first.1, front),
            self.second.0.with_value(&self.second.1, front),
            self.why
        )
    }
}

/// A time limit in seconds: positive and finite, or none.
pub fn time_limit(key: Key, seconds: Option<f64>) -> Result<Option<Duration>, SettingError> {
    match seconds {
        None => Ok(None),
        Some(t) if t.is_finite() && t > 0.0 => Ok(Some(Duration::from_secs_f64(t))),
        Some(t) => Err(SettingError::new(
            key,
            t,
            "must be a positive number of seconds",
        )),
    }
}

/// A memory limit in GB (positive and finite), in bytes.
pub fn gigabytes(key: Key, gb: f64) -> Result<usize, SettingError> {
    if gb.is_finite() && gb > 0.0 {
        Ok((gb * 1e9) as usize)
    } else {
        Err(SettingError::new(
            key,
            gb,
            "must be a positive number of GB",
        ))
    }
}

/// A number of threads: at least one, or none (the default pool).
pub fn threads(key: Key, n: Option<i64>) -> Result<Option<usize>, SettingError> {
    match n {
        None => Ok(None),
        Some(n) if n >= 1 => Ok(Some(n as usize)),
        Some(n) => Err(SettingError::new(key, n, "at least one thread is needed")),
    }
}

/// A positive, finite fraction (a noise level, say).
pub fn positive(key: Key, x: f64, what: &str) -> Result<f64, SettingError> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(SettingError::new(key, x, format!("must be {what}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_front_end_spells_a_setting_its_own_way() {
        let e = time_limit(Key("time_limit"), Some(-1.0)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--time-limit -1: must be a positive number of seconds"
        );
        assert_eq!(
            e.message(Front::Python),
            "time_limit = -1: must be a positive number of seconds"
        );
        assert_eq!(
            Key("ignore_nonfinite").flag(Front::Cli),
            "--ignore-nonfinite"
        );
        assert_eq!(
            Key("ignore_nonfinite").flag(Front::Python),
            "ignore_nonfinite=True"
        );
        assert_eq!(
            time_limit(Key("t"), Some(2.5)),
            Ok(Some(Duration::from_millis(2500)))
        );
        assert!(gigabytes(Key("max_memory"), f64::NAN).is_err());
        assert_eq!(
            threads(Key("threads"), Some(0)).unwrap_err().to_string(),
            "--threads 0: at least one thread is needed"
        );
    }
}

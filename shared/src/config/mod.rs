//! The configuration schema: the cell, the part catalog and the topologies.
//!
//! Files are TOML. Every field names its unit (`_mm`, `_kpa`, `_deg`, `_ms`, `_hz`, `_g`): config
//! is written by people, so it uses the units people measure in, and the accessors convert to the
//! SI units of the wire (m, Pa, rad, s, kg). Unknown keys are errors (a typo must not silently
//! fall back to a default), every field that may be left out has a documented default, and a
//! bad file gives a [`ConfigError`] that names the file, the field and the value.

mod cell;
mod error;
mod part;
mod topology;

pub use cell::*;
pub use error::*;
pub use part::*;
pub use topology::*;

use serde::de::DeserializeOwned;
use std::path::Path;

/// Reads and parses one TOML file into `T` (no validation beyond the types).
pub fn load_toml<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ConfigError::read(path, source, "run from the repository root"))?;
    parse_toml(path, &text)
}

/// Parses TOML text that came from `path` (used for error messages only).
pub fn parse_toml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let parse_error = |field: String, e: &toml::de::Error| ConfigError::Parse {
        file: path.to_path_buf(),
        line: e.span().map(|s| line_of(text, s.start)),
        field,
        message: e.message().trim().to_string(),
    };
    let de = toml::Deserializer::parse(text).map_err(|e| parse_error(String::new(), &e))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." { String::new() } else { path };
        parse_error(field, e.inner())
    })
}

/// Writes a config as TOML (tools and tests that generate config files).
pub fn to_toml<T: serde::Serialize>(value: &T) -> Result<String, String> {
    toml::to_string(value).map_err(|e| e.to_string())
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())].matches('\n').count() + 1
}

/// Collects the first invalid field of a file during validation.
pub(crate) struct Check<'a> {
    file: &'a Path,
}

impl<'a> Check<'a> {
    pub(crate) fn new(file: &'a Path) -> Self {
        Self { file }
    }

    /// Fails with `field` = `value` and `reason` unless `ok`.
    pub(crate) fn that(
        &self,
        ok: bool,
        field: &str,
        value: impl core::fmt::Display,
        reason: &str,
    ) -> Result<(), ConfigError> {
        if ok {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                file: self.file.to_path_buf(),
                field: field.to_string(),
                value: value.to_string(),
                reason: reason.to_string(),
            })
        }
    }

    /// A finite number strictly above zero.
    pub(crate) fn positive(&self, field: &str, value: f64) -> Result<(), ConfigError> {
        self.that(
            value.is_finite() && value > 0.0,
            field,
            value,
            "must be a finite number above 0",
        )
    }

    /// A finite number.
    pub(crate) fn finite(&self, field: &str, value: f64) -> Result<(), ConfigError> {
        self.that(value.is_finite(), field, value, "must be a finite number")
    }

    /// Every element finite.
    pub(crate) fn finite_all(&self, field: &str, values: &[f64]) -> Result<(), ConfigError> {
        for (i, v) in values.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *v)?;
        }
        Ok(())
    }

    /// Every element finite and above zero.
    pub(crate) fn positive_all(&self, field: &str, values: &[f64]) -> Result<(), ConfigError> {
        for (i, v) in values.iter().enumerate() {
            self.positive(&format!("{field}[{i}]"), *v)?;
        }
        Ok(())
    }
}

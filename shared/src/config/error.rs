//! Config errors: always the file, and the field and value when there is one.

use std::path::PathBuf;

/// A config file that cannot be used. `Display` gives one line a cell engineer can act on.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (missing, no permission, ...).
    #[error("{}: cannot read config file: {source}{hint}", file.display())]
    Read {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
        /// What to do, for a relative path that is not there (" (…)"), else empty.
        hint: String,
    },
    /// The file is not valid TOML, or a field has the wrong type, is unknown, or is missing.
    #[error("{}{}: {}{message}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default(),
        if field.is_empty() { String::new() } else { format!("field `{field}`: ") })]
    Parse {
        /// The file.
        file: PathBuf,
        /// The line the parser stopped at, when known.
        line: Option<usize>,
        /// The dotted path of the field (`jig.dome_radius_mm`), empty at the top level.
        field: String,
        /// The parser's message (it names an unknown key and lists the expected ones).
        message: String,
    },
    /// A field parsed but its value is not acceptable.
    #[error("{}: field `{field}` = {value}: {reason}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted path of the field.
        field: String,
        /// The offending value, as written.
        value: String,
        /// What would be acceptable.
        reason: String,
    },
}

impl ConfigError {
    /// The error for a file that cannot be read: a relative path that is not there says where
    /// it was looked for, and `what_to_do`.
    pub fn read(file: &std::path::Path, source: std::io::Error, what_to_do: &str) -> Self {
        let hint = match std::env::current_dir() {
            Ok(cwd) if file.is_relative() && source.kind() == std::io::ErrorKind::NotFound => {
                format!(" (looked for from {}: {what_to_do})", cwd.display())
            }
            _ => String::new(),
        };
        ConfigError::Read {
            file: file.to_path_buf(),
            source,
            hint,
        }
    }

    /// This error with `what_to_do` as its hint when it is a relative file not found (a
    /// default path, run from elsewhere than the repository root).
    pub fn hint(self, what_to_do: &str) -> Self {
        match self {
            ConfigError::Read { file, source, .. } => ConfigError::read(&file, source, what_to_do),
            e => e,
        }
    }

    /// The field the error is about (empty for unreadable files and top-level syntax errors).
    pub fn field(&self) -> &str {
        match self {
            ConfigError::Read { .. } => "",
            ConfigError::Parse { field, .. } | ConfigError::Invalid { field, .. } => field,
        }
    }
}

//! The bag's settings shared by the recorder and the launcher (`cargo xtask sim --bag-clouds`,
//! `cargo xtask replay --only --speed`), which checks them before any process starts. The bag's format is in [`crate::wire`].

use crate::msg::ServiceId;
use std::str::FromStr;

/// Which point clouds a bag keeps. A full frame is 4.9 MB: 30 Hz of them is 147 MB/s before
/// compression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CloudPolicy {
    /// Every cloud that arrives while a grade request is unanswered (the frame the grader used
    /// is among them), and at least one a second.
    Graded,
    /// Every cloud.
    All,
    /// No cloud.
    Off,
    /// At most this many a second, Hz.
    Rate(f64),
}

impl FromStr for CloudPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "graded" => Ok(Self::Graded),
            "all" => Ok(Self::All),
            "off" => Ok(Self::Off),
            _ => {
                let hz = s.strip_suffix("_hz").unwrap_or(s);
                match hz.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > 0.0 => Ok(Self::Rate(v)),
                    _ => Err(format!(
                        "--clouds {s:?}: expected graded, all, off or a rate in Hz (5, 5_hz)"
                    )),
                }
            }
        }
    }
}

impl std::fmt::Display for CloudPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Graded => f.write_str("graded"),
            Self::All => f.write_str("all"),
            Self::Off => f.write_str("off"),
            Self::Rate(hz) => write!(f, "{hz}_hz"),
        }
    }
}

/// The services a replay can run: those whose every answer names its request.
pub const REPLAYABLE: [ServiceId; 2] = [ServiceId::Grader, ServiceId::Planner];

/// How fast a replay feeds the services.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Recorded time divided by this factor (1 = as recorded).
    Factor(f64),
    /// As fast as the services answer (lock-step).
    Max,
}

impl FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "max" {
            return Ok(Self::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Self::Factor(f)),
            _ => Err(format!(
                "--speed {s:?}: expected max or a factor above 0 (1 = as recorded)"
            )),
        }
    }
}

/// Parses `--only grader,planner`.
pub fn parse_only(s: &str) -> Result<Vec<ServiceId>, String> {
    let mut out = Vec::new();
    for name in s.split(',').map(str::trim) {
        let id = ServiceId::from_name(name)
            .filter(|id| REPLAYABLE.contains(id))
            .ok_or_else(|| {
                format!(
                    "--only {s:?}: {name:?} cannot be replayed (replayable: {})",
                    REPLAYABLE.map(ServiceId::name).join(", ")
                )
            })?;
        if !out.contains(&id) {
            out.push(id);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_are_errors_that_name_the_value() {
        for bad in ["", "0", "-1", "fast", "nan_hz"] {
            let e = bad.parse::<CloudPolicy>().expect_err(bad);
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
        assert_eq!("5_hz".parse::<CloudPolicy>(), Ok(CloudPolicy::Rate(5.0)));
        assert_eq!(CloudPolicy::Rate(5.0).to_string(), "5_hz");
    }
}

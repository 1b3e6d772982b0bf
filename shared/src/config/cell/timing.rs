//! `[timing]`: heartbeats and status timeouts shared by every process.

use super::CellConfig;
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// Liveness and timeouts shared by all processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingConfig {
    /// Every process's heartbeat period, ms.
    pub heartbeat_period_ms: u64,
    /// A critical process that has not beaten for this long counts as lost, ms.
    pub heartbeat_timeout_ms: u64,
    /// How long the supervisor waits for status reports, ms.
    pub status_timeout_ms: u64,
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self {
            heartbeat_period_ms: 50,
            heartbeat_timeout_ms: 300,
            status_timeout_ms: 3000,
        }
    }
}

impl TimingConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, cell: &CellConfig) -> Result<(), ConfigError> {
        let t = self;
        let io = &cell.io;
        c.that(
            t.heartbeat_period_ms > 0,
            "timing.heartbeat_period_ms",
            t.heartbeat_period_ms,
            "must be above 0",
        )?;
        c.that(
            t.heartbeat_timeout_ms > t.heartbeat_period_ms,
            "timing.heartbeat_timeout_ms",
            t.heartbeat_timeout_ms,
            "must be longer than timing.heartbeat_period_ms",
        )?;
        c.that(
            t.status_timeout_ms > 0,
            "timing.status_timeout_ms",
            t.status_timeout_ms,
            "must be above 0",
        )?;
        c.that(
            io.request_timeout_ms > 0 && io.request_timeout_ms < t.heartbeat_timeout_ms,
            "io.request_timeout_ms",
            io.request_timeout_ms,
            "must be above 0 and below timing.heartbeat_timeout_ms",
        )?;
        Ok(())
    }
}

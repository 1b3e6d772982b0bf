//! The bridge's cycle timing, kept without allocating per cycle (histograms allocated once), for
//! the log at exit and for `cargo xtask bench robot`.

pub use softjig_shared::time::Histogram;

/// The bridge's timing per controller cycle.
#[derive(Debug, Clone, Default)]
pub struct CycleStats {
    /// A data package received → the input package written: what the bridge adds.
    pub turnaround: Histogram,
    /// trajgen's publish stamp of the setpoint sent → the input package written: the
    /// turnaround plus the wait for the next controller cycle (up to one period: the stream is
    /// decimated to the controller's rate).
    pub setpoint_age: Histogram,
    /// |interval between data packages − the controller's period|.
    pub period_error: Histogram,
    last_rx_ns: Option<u64>,
}

impl CycleStats {
    /// A package received at `rx_ns` (its interval against `period_ns`).
    pub fn received(&mut self, rx_ns: u64, period_ns: u64) {
        if let Some(last) = self.last_rx_ns {
            self.period_error
                .record(rx_ns.saturating_sub(last).abs_diff(period_ns));
        }
        self.last_rx_ns = Some(rx_ns);
    }

    /// The input package written at `tx_ns` for the package received at `rx_ns`, carrying a
    /// setpoint stamped `setpoint_ns` (when one arrived since the last cycle).
    pub fn sent(&mut self, rx_ns: u64, tx_ns: u64, setpoint_ns: Option<u64>) {
        self.turnaround.record(tx_ns.saturating_sub(rx_ns));
        if let Some(s) = setpoint_ns {
            self.setpoint_age.record(tx_ns.saturating_sub(s));
        }
    }

    /// One line for the log.
    pub fn summary(&self) -> String {
        format!(
            "{} packages; turnaround p50 {:.0} µs p99 {:.0} µs max {:.0} µs; setpoint age p50 {:.0} µs p99 {:.0} µs; package period error p99 {:.0} µs max {:.0} µs",
            self.turnaround.count(),
            self.turnaround.quantile_us(0.5),
            self.turnaround.quantile_us(0.99),
            self.turnaround.max_us(),
            self.setpoint_age.quantile_us(0.5),
            self.setpoint_age.quantile_us(0.99),
            self.period_error.quantile_us(0.99),
            self.period_error.max_us(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_come_from_the_bins() {
        let mut h = Histogram::default();
        assert_eq!(h.quantile_us(0.99), 0.0);
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.quantile_us(0.5), 50.0);
        assert_eq!(h.quantile_us(0.99), 99.0);
        assert!((h.max_us() - 99.5).abs() < 1e-9);
        h.record(1_000_000_000);
        assert_eq!(h.max_us(), 1_000_000.0, "beyond the bins: kept in max");
        let mut s = CycleStats::default();
        s.received(1_000_000, 2_000_000);
        s.received(3_100_000, 2_000_000);
        assert_eq!(s.period_error.quantile_us(1.0), 101.0);
        s.sent(3_100_000, 3_150_000, Some(2_000_000));
        assert_eq!(s.turnaround.quantile_us(1.0), 51.0);
        assert_eq!(s.setpoint_age.quantile_us(1.0), 1151.0);
    }
}

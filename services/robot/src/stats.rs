//! The bridge's cycle timing, kept without allocating per cycle: histograms of 1 µs bins up to
//! 20 ms (allocated once), for the log at exit and for `cargo xtask bench robot`.

/// A histogram of durations in 1 µs bins; longer ones land in the last bin and in `max`.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_ns: u64,
}

const BINS: usize = 20_001;

impl Default for Histogram {
    fn default() -> Self {
        Self {
            bins: vec![0; BINS],
            count: 0,
            max_ns: 0,
        }
    }
}

impl Histogram {
    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        let bin = ((ns / 1000) as usize).min(BINS - 1);
        self.bins[bin] = self.bins[bin].saturating_add(1);
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Durations recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile (0..=1), µs (the upper edge of its bin); 0 when empty.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let want = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, n) in self.bins.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= want {
                return (i + 1) as f64;
            }
        }
        self.max_ns as f64 * 1e-3
    }

    /// The longest, µs.
    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 * 1e-3
    }
}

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

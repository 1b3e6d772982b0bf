//! Which point clouds a bag keeps ([`CloudPolicy`]): by default only the frames a grade can
//! have used, plus one a second.

pub use softjig_shared::bag::CloudPolicy;

/// The decision per cloud, with what it needs to remember.
#[derive(Debug, Clone)]
pub struct CloudFilter {
    policy: CloudPolicy,
    /// Grade requests seen and not yet answered: (id, its stamp, the clouds kept for it).
    pending: Vec<(u64, u64, u32)>,
    /// When the next cloud is due at the policy's rate: a schedule, not "a period after the
    /// last one", so that a 30 Hz stream thinned to 10 Hz keeps every third frame.
    next_due_ns: Option<u64>,
}

/// Clouds [`CloudPolicy::Graded`] keeps for each grade request, of those stamped at or after
/// it: the grader grades the first such cloud it takes, which on a loaded host, its buffer
/// overflowing, can be the second or third.
pub const CLOUDS_PER_REQUEST: u32 = 3;
/// The background rate of [`CloudPolicy::Graded`], Hz.
const GRADED_BACKGROUND_HZ: f64 = 1.0;

impl CloudFilter {
    /// A filter for `policy`.
    pub fn new(policy: CloudPolicy) -> Self {
        Self {
            policy,
            pending: Vec::new(),
            next_due_ns: None,
        }
    }

    /// A grade request went out, stamped `stamp_ns` (its `stamp_ns`).
    pub fn requested(&mut self, request_id: u64, stamp_ns: u64) {
        if !self.pending.iter().any(|(r, ..)| *r == request_id) {
            self.pending.push((request_id, stamp_ns, 0));
        }
    }

    /// A grade (or sighting) answered `request_id`.
    pub fn answered(&mut self, request_id: u64) {
        self.pending.retain(|(r, ..)| *r != request_id);
    }

    /// Whether to keep the cloud received at `now_ns`, stamped `stamp_ns` (its header's).
    pub fn keep(&mut self, now_ns: u64, stamp_ns: u64) -> bool {
        let rate = match self.policy {
            CloudPolicy::All => return true,
            CloudPolicy::Off => return false,
            CloudPolicy::Rate(hz) => hz,
            CloudPolicy::Graded => GRADED_BACKGROUND_HZ,
        };
        let period = (1e9 / rate) as u64;
        let due = self.next_due_ns.is_none_or(|t| now_ns >= t);
        if due {
            // On schedule; after a gap (no clouds for a while) the schedule restarts from now.
            let next = self.next_due_ns.map_or(now_ns, |t| t + period);
            self.next_due_ns = Some(if next <= now_ns {
                now_ns + period
            } else {
                next
            });
        }
        // The grader grades the first cloud it takes stamped after the request: one of the
        // first few.
        let after = |asked: u64| asked <= stamp_ns;
        let for_grade = self.policy == CloudPolicy::Graded
            && (self.pending.iter())
                .any(|(_, asked, kept)| after(*asked) && *kept < CLOUDS_PER_REQUEST);
        if due || for_grade {
            for (_, _, kept) in self.pending.iter_mut().filter(|(_, a, _)| after(*a)) {
                *kept += 1;
            }
        }
        due || for_grade
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graded_keeps_every_cloud_while_a_grade_is_pending_and_one_a_second_otherwise() {
        let mut f = CloudFilter::new(CloudPolicy::Graded);
        let ms = 1_000_000u64;
        // A cloud received at t, stamped 10 ms before.
        let keep = |f: &mut CloudFilter, t: u64| f.keep(t, t - 10 * ms);
        assert!(keep(&mut f, 20 * ms));
        assert!(!keep(&mut f, 33 * ms));
        f.requested(7, 60 * ms);
        // Received after the request, stamped before it: not one the grader can grade.
        assert!(!keep(&mut f, 66 * ms), "a frame from before the ask");
        assert!(keep(&mut f, 99 * ms) && keep(&mut f, 132 * ms) && keep(&mut f, 165 * ms));
        assert!(!keep(&mut f, 198 * ms), "three clouds per request");
        f.requested(8, 200 * ms);
        assert!(keep(&mut f, 231 * ms));
        f.answered(8);
        f.answered(7);
        assert!(!keep(&mut f, 264 * ms));
        assert!(keep(&mut f, 1_100 * ms), "the background second");
    }

    #[test]
    fn a_rate_thins_and_all_and_off_mean_what_they_say() {
        let mut f = CloudFilter::new("10".parse().expect("rate"));
        let kept = (0..30).filter(|i| f.keep(i * 33_333_333, 0)).count();
        assert_eq!(kept, 10, "30 Hz thinned to 10 Hz over one second");
        let mut all = CloudFilter::new(CloudPolicy::All);
        assert!((0..5).all(|i| all.keep(i, i)));
        let mut off = CloudFilter::new(CloudPolicy::Off);
        assert!((0..5).all(|i| !off.keep(i * 1_000_000_000, 0)));
    }
}

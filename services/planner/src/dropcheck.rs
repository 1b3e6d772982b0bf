//! The drop check's order of work: which simulated drop each core runs next, so that both
//! cores stay busy and the answer is the one the check defines sequentially.
//!
//! **The check** (see [`crate::plan`]): the eligible depths, best first, each dropped
//! `trials` times: trial 0 from the exact DDP, and only when it lands the others, with the
//! release uncertainty; a depth's count is 0 when trial 0 misses, else the landings. The check
//! stops at the first depth where every drop lands; D* is the first depth with the most.
//!
//! **Scheduling.** Run one after the other, a trial 0 leaves the second core idle, and so does
//! the last odd trial; run in pairs, the shorter drop of a pair waits for the longer (a drop
//! that rolls away runs 4 s of simulated time, one that seats under 1 s). So each core takes
//! its next drop from [`Schedule::take`] the moment its last one ends: first the drops the
//! sequential check certainly runs next, then the trial 0 of the depths after it, then the
//! other trials of those whose trial 0 landed, which the check needs if the current depth falls
//! short. The drops are seeded by (depth, trial), so the order they run in changes nothing:
//! the counts and D* are those of the sequential check. Once [`Schedule::reported`] has the
//! answer, the drops still running are not needed and are stopped.

use nalgebra::{UnitQuaternion, Vector3};
use softjig_model::drop::DropState;

/// How far the pose may wander and still be at rest ([`PoseRest`]), m and rad ...
const REST_M: f64 = 0.1e-3;
const REST_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;
/// ... for this long, s (the drop model's own rest holds its speeds low as long).
const REST_S: f64 = 0.2;

/// The check's end of a drop: once the part has touched, a pose that stays within 0.1 mm and
/// 0.1° of where it was for 0.2 s is at rest, where the check judges it.
///
/// Why: the drop model ends a drop once the part's speeds have stayed under 2 mm/s and
/// 0.02 rad/s for 0.2 s, and a part seated on the membrane's springs rings above those speeds
/// long after its pose is decided (micrometres at tens of hertz). A pose still for 0.2 s within
/// 0.1 mm and 0.1° is stricter on a part that creeps (0.5 mm/s, not 2) and ends the ringing.
/// The drops end sooner and land where they did: with it, every catalog and o2ac plan is byte
/// for byte what it was (docs/planner.md).
#[derive(Debug, Default)]
pub struct PoseRest {
    /// Where the pose has stayed since when: time, COM, rotation.
    anchor: Option<(f64, Vector3<f64>, UnitQuaternion<f64>)>,
    /// Reached.
    pub at_rest: bool,
}

impl PoseRest {
    /// The drop's state after a step: whether the part is now at rest.
    pub fn reached(&mut self, s: &DropState) -> bool {
        match self.anchor {
            None if !s.touching => {} // still falling
            Some((t0, c0, q0))
                if (s.com - c0).norm() <= REST_M && s.rotation.angle_to(&q0) <= REST_RAD =>
            {
                self.at_rest |= s.t - t0 >= REST_S;
            }
            _ => self.anchor = Some((s.t, s.com, s.rotation)),
        }
        self.at_rest
    }
}

/// Outcomes per depth (in the check's order) and trial: None = not run yet.
pub type Outcomes = Vec<Vec<Option<bool>>>;

/// A depth's count once it is decided: 0 when trial 0 missed, else the landings once every
/// trial has run.
pub fn count(trials: &[Option<bool>]) -> Option<u32> {
    match trials.first() {
        None => Some(0),
        Some(Some(false)) => Some(0),
        _ if trials.iter().all(Option::is_some) => {
            Some(trials.iter().filter(|t| **t == Some(true)).count() as u32)
        }
        _ => None,
    }
}

/// The depths whose counts the sequential check reports, with those counts, when it is
/// finished; None while it needs more drops.
pub fn reported(outcomes: &Outcomes) -> Option<Vec<u32>> {
    let mut out = Vec::new();
    for trials in outcomes {
        let n = count(trials)?;
        out.push(n);
        if n as usize == trials.len() {
            break;
        }
    }
    Some(out)
}

/// The drops of one check: those run, with their outcomes, and those running.
#[derive(Debug, Clone)]
pub struct Schedule {
    outcomes: Outcomes,
    running: Vec<Vec<bool>>,
}

impl Schedule {
    /// `depths` depths of `trials` drops each, none run.
    pub fn new(depths: usize, trials: usize) -> Self {
        Self {
            outcomes: vec![vec![None; trials]; depths],
            running: vec![vec![false; trials]; depths],
        }
    }

    /// The drop (depth index, trial) to run next, now marked running; None when every drop
    /// worth starting has been started (the caller waits for a running one, or is done).
    pub fn take(&mut self) -> Option<(usize, usize)> {
        // None once the check has its answer: no depth is undecided then.
        let current = first_undecided(&self.outcomes)?;
        let free = |c: usize, t: usize| self.outcomes[c][t].is_none() && !self.running[c][t];
        // Trial 0 first; a depth's others once it landed (run earlier, they may be wasted).
        let runnable = |c: usize| -> Option<usize> {
            match self.outcomes[c].first()? {
                None => free(c, 0).then_some(0),
                Some(true) => (1..self.outcomes[c].len()).find(|&t| free(c, t)),
                Some(false) => None,
            }
        };
        let later = || current + 1..self.outcomes.len();
        let pick = runnable(current)
            .map(|t| (current, t))
            .or_else(|| (later().find(|&c| free(c, 0))).map(|c| (c, 0)))
            .or_else(|| later().find_map(|c| runnable(c).map(|t| (c, t))));
        if let Some((c, t)) = pick {
            self.running[c][t] = true;
        }
        pick
    }

    /// The outcome of drop (`c`, `t`), taken before.
    pub fn record(&mut self, c: usize, t: usize, landed: bool) {
        self.running[c][t] = false;
        self.outcomes[c][t] = Some(landed);
    }

    /// Whether any drop taken is still running.
    pub fn busy(&self) -> bool {
        self.running.iter().flatten().any(|r| *r)
    }

    /// The check's counts ([`reported`]), once it has them.
    pub fn reported(&self) -> Option<Vec<u32>> {
        reported(&self.outcomes)
    }
}

/// The first depth the sequential check would still work on.
fn first_undecided(outcomes: &Outcomes) -> Option<usize> {
    for (c, trials) in outcomes.iter().enumerate() {
        match count(trials) {
            None => return Some(c),
            Some(n) if n as usize == trials.len() => return None,
            Some(_) => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::rng::Rng;

    /// The check run one depth at a time, as it is defined: the counts reported and the drops
    /// run.
    fn sequential(truth: &[Vec<bool>]) -> (Vec<u32>, Vec<(usize, usize)>) {
        let (mut counts, mut runs) = (Vec::new(), Vec::new());
        for (c, trials) in truth.iter().enumerate() {
            runs.push((c, 0));
            let n = if trials[0] {
                runs.extend((1..trials.len()).map(|t| (c, t)));
                trials.iter().filter(|t| **t).count() as u32
            } else {
                0
            };
            counts.push(n);
            if n as usize == trials.len() {
                break;
            }
        }
        (counts, runs)
    }

    /// The check on `cores` cores, each taking its next drop when its last one ends, drop
    /// (c, t) lasting `time[c][t]`; the drops still running when it is answered are stopped.
    /// Its counts, the drops it took in order, and when it was answered.
    fn pulled(
        truth: &[Vec<bool>],
        time: &[Vec<f64>],
        cores: usize,
    ) -> (Vec<u32>, Vec<(usize, usize)>, f64) {
        let mut s = Schedule::new(truth.len(), truth[0].len());
        let (mut now, mut taken) = (0.0, Vec::new());
        let mut running: Vec<(f64, usize, usize)> = Vec::new();
        loop {
            while running.len() < cores
                && let Some((c, t)) = s.take()
            {
                taken.push((c, t));
                running.push((now + time[c][t], c, t));
            }
            if let Some(counts) = s.reported() {
                return (counts, taken, now);
            }
            assert!(s.busy() && !running.is_empty(), "nothing to run: {truth:?}");
            running.sort_by(|a, b| b.0.total_cmp(&a.0));
            let (end, c, t) = running.pop().unwrap();
            now = end;
            s.record(c, t, truth[c][t]);
        }
    }

    /// The check in rounds of `cores` drops taken together, each round as long as its longest
    /// drop (how it ran before).
    fn in_rounds(truth: &[Vec<bool>], time: &[Vec<f64>], cores: usize) -> f64 {
        let mut s = Schedule::new(truth.len(), truth[0].len());
        let mut now = 0.0;
        while s.reported().is_none() {
            let round: Vec<(usize, usize)> = std::iter::from_fn(|| s.take()).take(cores).collect();
            now += round.iter().map(|&(c, t)| time[c][t]).fold(0.0, f64::max);
            for (c, t) in round {
                s.record(c, t, truth[c][t]);
            }
        }
        now
    }

    #[test]
    fn drops_pulled_by_two_cores_report_what_the_sequential_check_does_sooner() {
        let mut rng = Rng::new(9);
        let (mut pulled_two, mut rounds_two, mut one) = (0.0, 0.0, 0.0);
        for _ in 0..2000 {
            let depths = 1 + (rng.uniform() * 6.0) as usize;
            let trials = 1 + (rng.uniform() * 4.0) as usize;
            let p = rng.uniform();
            let truth: Vec<Vec<bool>> = (0..depths)
                .map(|_| (0..trials).map(|_| rng.uniform() < p).collect())
                .collect();
            // A drop lasts 0.3 to 4 s, as a seated one and one that rolls away do.
            let time: Vec<Vec<f64>> = (0..depths)
                .map(|_| (0..trials).map(|_| 0.3 + 3.7 * rng.uniform()).collect())
                .collect();
            let (counts, runs) = sequential(&truth);
            let (alone, taken, t1) = pulled(&truth, &time, 1);
            assert_eq!(alone, counts, "{truth:?}");
            assert_eq!(
                taken, runs,
                "one core: exactly the sequential drops, in order"
            );
            let (two, taken, t2) = pulled(&truth, &time, 2);
            assert_eq!(two, counts, "{truth:?}");
            let mut unique = taken.clone();
            unique.sort();
            unique.dedup();
            assert_eq!(unique.len(), taken.len(), "a drop runs once: {taken:?}");
            assert!(t2 <= t1 + 1e-9, "never slower than one core: {truth:?}");
            (pulled_two, rounds_two, one) = (
                pulled_two + t2,
                rounds_two + in_rounds(&truth, &time, 2),
                one + t1,
            );
        }
        println!("pulled {pulled_two:.0} s, in rounds {rounds_two:.0} s, on one core {one:.0} s");
        assert!(
            pulled_two < rounds_two * 0.9 && rounds_two < one,
            "pulled {pulled_two:.0} s, in rounds {rounds_two:.0} s, on one core {one:.0} s"
        );
    }

    /// The state at `t` of a part at `com`, turned `angle` about z, moving at `v`.
    fn state(t: f64, com: Vector3<f64>, angle: f64, v: f64, touching: bool) -> DropState {
        DropState {
            t,
            com,
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, angle),
            velocity: Vector3::new(v, 0.0, 0.0),
            angular_velocity: Vector3::zeros(),
            touching,
        }
    }

    /// When, stepping `path(t)` (COM, angle, speed) every 0.2 ms for 2 s, the part is at rest.
    fn rests_at(path: impl Fn(f64) -> (Vector3<f64>, f64, f64), touch_at: f64) -> Option<f64> {
        let mut rest = PoseRest::default();
        (1..=10_000).map(|i| i as f64 * 2e-4).find(|&t| {
            let (com, angle, v) = path(t);
            rest.reached(&state(t, com, angle, v, t >= touch_at))
        })
    }

    #[test]
    fn a_ringing_part_is_at_rest_and_a_creeping_or_tipping_one_is_not() {
        // Seated, ringing at 60 Hz with 10 µm: 3.8 mm/s, above the model's 2 mm/s.
        let ring = |t: f64| {
            let w = std::f64::consts::TAU * 60.0;
            (Vector3::new(1e-5 * (w * t).sin(), 0.0, 0.0), 0.0, 1e-5 * w)
        };
        let at = rests_at(ring, 0.3).expect("ringing in place is rest");
        assert!(
            (0.5..0.5 + 1e-3).contains(&at),
            "0.2 s after its impact: {at}"
        );
        // Falling (not touching) is never rest, however still.
        assert_eq!(rests_at(|_| (Vector3::zeros(), 0.0, 0.0), 10.0), None);
        // Creeping at 1 mm/s (under the model's 2 mm/s) or turning 1°/s is not.
        assert_eq!(
            rests_at(|t| (Vector3::new(1e-3 * t, 0.0, 0.0), 0.0, 1e-3), 0.0),
            None
        );
        let tipping = |t: f64| (Vector3::zeros(), t.to_radians(), 0.0);
        assert_eq!(rests_at(tipping, 0.0), None);
        // A part that slides 5 mm at 5 mm/s and stops rests 0.2 s after it came within 0.1 mm
        // of where it stopped (0.02 s before it stopped).
        let slide = |t: f64| (Vector3::new(5e-3 * t.min(1.0), 0.0, 0.0), 0.0, 0.0);
        let at = rests_at(slide, 0.0).expect("stopped");
        assert!((1.18..=1.2 + 1e-3).contains(&at), "{at}");
    }

    #[test]
    fn a_missed_exact_drop_decides_its_depth_at_once() {
        assert_eq!(count(&[Some(false), None, None]), Some(0));
        assert_eq!(count(&[Some(true), None, Some(true)]), None);
        assert_eq!(count(&[Some(true), Some(false), Some(true)]), Some(2));
        let mut s = Schedule::new(3, 2);
        assert_eq!(s.take(), Some((0, 0)));
        assert_eq!(s.take(), Some((1, 0)), "the next depth's exact drop, ahead");
        s.record(0, 0, false);
        assert_eq!(
            s.take(),
            Some((2, 0)),
            "depth 0 is decided: nothing more of it"
        );
        s.record(1, 0, true);
        assert_eq!(s.take(), Some((1, 1)));
        assert_eq!(s.take(), None, "all started");
        assert!(s.busy());
    }
}

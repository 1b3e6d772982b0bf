//! The drop check's order of work: which simulated drops to run next, so that both cores are
//! busy and the answer is the one the check defines sequentially.
//!
//! **The check** (see [`crate::plan`]): the eligible depths, best first, each dropped
//! `trials` times: trial 0 from the exact DDP, and only when it lands the others, with the
//! release uncertainty; a depth's count is 0 when trial 0 misses, else the landings. The check
//! stops at the first depth where every drop lands; D* is the first depth with the most.
//!
//! **Scheduling.** Run one after the other, a trial 0 leaves the second core idle, and so does
//! the last odd trial. [`next`] hands out the drops the sequential check certainly runs next
//! and fills the remaining slots with the trial 0 of the depths after it, which the check
//! needs if the current depth falls short. The drops are seeded by (depth, trial), so the
//! order they run in changes nothing: the counts and D* are those of the sequential check,
//! a speculative drop that turns out unneeded is simply not reported.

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

/// Up to `slots` drops (depth index, trial) to run next: first those of the first undecided
/// depth, then the trial 0 of the undecided depths after it. Empty once the check is finished.
pub fn next(outcomes: &Outcomes, slots: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let Some(current) = first_undecided(outcomes) else {
        return out;
    };
    let unrun = |c: usize| {
        let trials = &outcomes[c];
        // Trial 0 first: the others run only after it landed.
        match trials.first() {
            Some(None) => vec![0],
            _ => (0..trials.len()).filter(|&t| trials[t].is_none()).collect(),
        }
    };
    out.extend(unrun(current).into_iter().map(|t| (current, t)));
    let later = (current + 1..outcomes.len()).filter(|&c| outcomes[c].first() == Some(&None));
    out.extend(later.map(|c| (c, 0)));
    out.truncate(slots.max(1));
    out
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

    /// The check run one depth at a time, as it is defined: (counts reported, drops run,
    /// rounds on two cores when only a depth's trials after trial 0 share them).
    fn sequential(truth: &[Vec<bool>]) -> (Vec<u32>, usize, usize) {
        let (mut counts, mut runs, mut paired) = (Vec::new(), 0, 0);
        for trials in truth {
            runs += 1;
            paired += 1;
            let n = if trials[0] {
                runs += trials.len() - 1;
                paired += (trials.len() - 1).div_ceil(2);
                trials.iter().filter(|t| **t).count() as u32
            } else {
                0
            };
            counts.push(n);
            if n as usize == trials.len() {
                break;
            }
        }
        (counts, runs, paired)
    }

    #[test]
    fn scheduled_drops_report_what_the_sequential_check_does_in_fewer_rounds() {
        let mut rng = Rng::new(9);
        let (mut rounds_paired, mut rounds_two) = (0, 0);
        for _ in 0..2000 {
            let depths = 1 + (rng.uniform() * 6.0) as usize;
            let trials = 1 + (rng.uniform() * 4.0) as usize;
            let p = rng.uniform();
            let truth: Vec<Vec<bool>> = (0..depths)
                .map(|_| (0..trials).map(|_| rng.uniform() < p).collect())
                .collect();
            let (counts, runs, paired) = sequential(&truth);
            for slots in [1, 2] {
                let mut outcomes: Outcomes = vec![vec![None; trials]; depths];
                let mut rounds = 0;
                loop {
                    let batch = next(&outcomes, slots);
                    if batch.is_empty() {
                        break;
                    }
                    assert!(batch.len() <= slots);
                    for (c, t) in batch {
                        assert!(outcomes[c][t].is_none(), "a drop runs once");
                        outcomes[c][t] = Some(truth[c][t]);
                    }
                    rounds += 1;
                }
                assert_eq!(reported(&outcomes), Some(counts.clone()), "{truth:?}");
                if slots == 1 {
                    assert_eq!(rounds, runs, "one slot: exactly the sequential drops");
                } else {
                    assert!(rounds <= paired, "never slower: {truth:?}");
                    (rounds_two, rounds_paired) = (rounds_two + rounds, rounds_paired + paired);
                }
            }
        }
        assert!(
            rounds_two * 10 < rounds_paired * 9,
            "{rounds_two} vs {rounds_paired}"
        );
    }

    #[test]
    fn a_missed_exact_drop_decides_its_depth_at_once() {
        assert_eq!(count(&[Some(false), None, None]), Some(0));
        assert_eq!(count(&[Some(true), None, Some(true)]), None);
        assert_eq!(count(&[Some(true), Some(false), Some(true)]), Some(2));
        let outcomes = vec![vec![Some(false), None], vec![None, None], vec![None, None]];
        assert_eq!(next(&outcomes, 2), vec![(1, 0), (2, 0)]);
    }
}

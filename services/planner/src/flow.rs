//! The depth scan's work on both cores as its dependencies allow.
//!
//! The shallow seats are chains: each promising orientation is seated depth by depth, deepest
//! first, every seat warm-started from the one before, so a chain runs one step at a time. The
//! choice at a depth waits only for the chains' seats at that depth and deeper. Run as stages,
//! the four chains leave a core idle while the longest finishes, and the choices wait for all
//! of them; here a free core takes the next step of a chain not running (the one with the most
//! steps left first), or else a choice whose seats are all there. Each step and each choice is
//! the same computation whatever the order, so the results are those of the stages.

use std::sync::{Condvar, Mutex};

/// The work the scan hands out, for [`run`].
struct State<W> {
    /// Each chain's state after its last step (None while a step runs).
    chains: Vec<Option<W>>,
    /// Steps done per chain ...
    done: Vec<usize>,
    /// ... of how many.
    len: Vec<usize>,
    /// The tasks started.
    started: Vec<bool>,
}

enum Job<W> {
    Step(usize, usize, W),
    Task(usize),
}

impl<W> State<W> {
    /// The next job, or Err(true) when everything has been started, Err(false) when what is
    /// left waits for a step that runs.
    fn take(&mut self, needs: &[Vec<usize>]) -> Result<Job<W>, bool> {
        let free = (0..self.chains.len())
            .filter(|&i| self.done[i] < self.len[i] && self.chains[i].is_some())
            .max_by_key(|&i| (self.len[i] - self.done[i], std::cmp::Reverse(i)));
        if let Some(i) = free
            && let Some(w) = self.chains[i].take()
        {
            return Ok(Job::Step(i, self.done[i], w));
        }
        let ready = |k: usize| needs[k].iter().zip(&self.done).all(|(n, d)| n <= d);
        if let Some(k) = (0..needs.len()).find(|&k| !self.started[k] && ready(k)) {
            self.started[k] = true;
            return Ok(Job::Task(k));
        }
        let finished = self.done.iter().zip(&self.len).all(|(d, l)| d >= l);
        Err(finished && self.started.iter().all(|s| *s))
    }
}

/// Runs chains of steps and tasks that wait for them on `threads` (1 or 2) threads.
/// Chain `i` starts from `chains[i].0` and has `chains[i].1` steps, step `j` being
/// `step(i, j, state)` → the state for step `j + 1`. Task `k` is `task(k)`, run once the first
/// `needs[k][i]` steps of every chain `i` are done (each at most the chain's length).
pub fn run<W: Send>(
    threads: usize,
    chains: Vec<(W, usize)>,
    needs: &[Vec<usize>],
    step: impl Fn(usize, usize, W) -> W + Sync,
    task: impl Fn(usize) + Sync,
) {
    let len: Vec<usize> = chains.iter().map(|c| c.1).collect();
    let state = Mutex::new(State {
        done: vec![0; chains.len()],
        chains: chains.into_iter().map(|c| Some(c.0)).collect(),
        len,
        started: vec![false; needs.len()],
    });
    let changed = Condvar::new();
    let worker = || {
        let Ok(mut s) = state.lock() else { return };
        loop {
            let job = match s.take(needs) {
                Ok(job) => job,
                Err(true) => return,
                Err(false) => match changed.wait(s) {
                    Ok(g) => {
                        s = g;
                        continue;
                    }
                    Err(_) => return,
                },
            };
            drop(s);
            let finished = match job {
                Job::Step(i, j, w) => Some((i, step(i, j, w))),
                Job::Task(k) => {
                    task(k);
                    None
                }
            };
            let Ok(g) = state.lock() else { return };
            s = g;
            if let Some((i, w)) = finished {
                s.done[i] += 1;
                s.chains[i] = Some(w);
            }
            changed.notify_all();
        }
    };
    if threads < 2 {
        worker();
    } else {
        std::thread::scope(|scope| {
            scope.spawn(worker);
            worker();
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::rng::Rng;

    #[test]
    fn every_step_runs_once_in_order_and_every_task_after_what_it_needs() {
        let mut rng = Rng::new(4);
        for _ in 0..200 {
            let n = 1 + (rng.uniform() * 5.0) as usize;
            let lens: Vec<usize> = (0..n).map(|_| (rng.uniform() * 8.0) as usize).collect();
            let needs: Vec<Vec<usize>> = (0..(rng.uniform() * 10.0) as usize)
                .map(|_| {
                    lens.iter()
                        .map(|&l| (rng.uniform() * (l + 1) as f64) as usize)
                        .collect()
                })
                .collect();
            for threads in [1, 2] {
                let log = Mutex::new(Vec::new());
                let chains = lens.iter().map(|&l| (0usize, l)).collect();
                run(
                    threads,
                    chains,
                    &needs,
                    |i, j, w| {
                        assert_eq!(w, j, "chain {i}: its steps in order, each from the last");
                        log.lock().unwrap().push((Some(i), j));
                        w + 1
                    },
                    |k| log.lock().unwrap().push((None, k)),
                );
                let log = log.into_inner().unwrap();
                for (i, &l) in lens.iter().enumerate() {
                    let steps: Vec<usize> = (log.iter())
                        .filter(|(c, _)| *c == Some(i))
                        .map(|(_, j)| *j)
                        .collect();
                    assert_eq!(steps, (0..l).collect::<Vec<_>>());
                }
                for (k, need) in needs.iter().enumerate() {
                    let at = (log.iter().position(|e| *e == (None, k)))
                        .unwrap_or_else(|| panic!("task {k} ran"));
                    assert_eq!(log.iter().filter(|e| **e == (None, k)).count(), 1);
                    for (i, &n) in need.iter().enumerate() {
                        let before = log[..at].iter().filter(|(c, _)| *c == Some(i)).count();
                        assert!(before >= n, "task {k} after {n} steps of chain {i}");
                    }
                }
            }
        }
    }
}

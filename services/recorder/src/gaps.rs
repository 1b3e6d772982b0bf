//! Samples the recorder never saw, found from the publishers' own numbering.
//!
//! A stream topic drops its oldest sample when a subscriber's buffer is full, and iceoryx2 does
//! not tell the subscriber. Messages that carry a `seq` counting up per publisher (setpoints,
//! heartbeats, clouds) show each loss as a gap: the recorder counts those as `missed`, so a bag
//! that lacks a sample says so.

/// The last `seq` seen from each publisher of one topic.
#[derive(Debug)]
pub struct Gaps {
    /// (publisher id, last seq); as many as the topic allows publishers, allocated once.
    last: Vec<(u128, u64)>,
    capacity: usize,
}

impl Gaps {
    /// For a topic with at most `publishers` publishers at once.
    pub fn new(publishers: usize) -> Self {
        let capacity = publishers.max(1);
        Self {
            last: Vec::with_capacity(capacity),
            capacity,
        }
    }

    /// Takes `seq` from `publisher`; returns how many numbers were skipped since its last one.
    /// A number at or below the last one (a publisher that started over) skips none.
    pub fn seen(&mut self, publisher: u128, seq: u64) -> u64 {
        if let Some(entry) = self.last.iter_mut().find(|(p, _)| *p == publisher) {
            let skipped = seq.saturating_sub(entry.1.saturating_add(1));
            entry.1 = seq;
            return skipped;
        }
        // A new publisher (or one more than the table allows at once, after some left):
        // the oldest entry makes room, without allocating.
        if self.last.len() == self.capacity {
            self.last.remove(0);
        }
        self.last.push((publisher, seq));
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_counts_the_numbers_skipped_per_publisher() {
        let mut g = Gaps::new(2);
        assert_eq!(g.seen(1, 0), 0, "a publisher's first sample skips nothing");
        assert_eq!(g.seen(1, 1), 0);
        assert_eq!(g.seen(2, 40), 0, "another publisher has its own numbering");
        assert_eq!(g.seen(1, 4), 2, "2 and 3 lost");
        assert_eq!(g.seen(2, 41), 0);
        assert_eq!(g.seen(2, 45), 3);
    }

    #[test]
    fn a_restart_or_a_repeat_is_not_a_loss() {
        let mut g = Gaps::new(1);
        g.seen(7, 100);
        assert_eq!(g.seen(7, 100), 0);
        assert_eq!(g.seen(7, 0), 0, "numbering from 0 again");
        assert_eq!(g.seen(7, 1), 0);
        assert_eq!(g.seen(7, u64::MAX), u64::MAX - 2);
    }

    #[test]
    fn more_publishers_than_room_forget_the_oldest_without_growing() {
        let mut g = Gaps::new(2);
        g.seen(1, 5);
        g.seen(2, 5);
        g.seen(3, 5);
        assert_eq!(g.last.capacity(), 2);
        assert_eq!(
            g.seen(1, 9),
            0,
            "publisher 1 was forgotten: its next sample is a first"
        );
        assert_eq!(g.seen(3, 7), 1);
    }
}

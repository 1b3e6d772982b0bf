//! Progress of long offline work (a campaign, a plan, a mesh import) on a terminal: one line on
//! stderr, redrawn in place. Piped or logged, nothing is drawn — a log would hold every redraw —
//! and the work's own output is unchanged either way.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A progress line for one piece of work. Shared between threads (`&Progress` is `Sync`).
#[derive(Debug)]
pub struct Progress {
    /// Drawn at all (stderr is a terminal).
    tty: bool,
    /// What the work is, e.g. "part a".
    what: String,
    started: Instant,
    /// The last redraw (at most ten a second).
    drawn: Mutex<Option<Instant>>,
}

impl Progress {
    /// A line for `what`, drawn only when stderr is a terminal.
    pub fn new(what: impl Into<String>) -> Self {
        Self::with_terminal(what, std::io::stderr().is_terminal())
    }

    /// A line that is drawn (`tty`) or not, whatever stderr is.
    pub fn with_terminal(what: impl Into<String>, tty: bool) -> Self {
        Self {
            tty,
            what: what.into(),
            started: Instant::now(),
            drawn: Mutex::new(None),
        }
    }

    /// Whether anything is drawn.
    pub fn is_drawn(&self) -> bool {
        self.tty
    }

    /// The line for `done` of `total` steps of `stage`.
    pub fn line(&self, stage: &str, done: usize, total: usize) -> String {
        let width = 30;
        let filled = (done.min(total) * width)
            .checked_div(total)
            .unwrap_or(width);
        format!(
            "{} [{}{}] {done}/{total} {stage} ({:.1} s)",
            self.what,
            "#".repeat(filled),
            ".".repeat(width - filled),
            self.started.elapsed().as_secs_f64()
        )
    }

    /// Shows `done` of `total` steps of `stage` (at most ten redraws a second; the last step
    /// always).
    pub fn update(&self, stage: &str, done: usize, total: usize) {
        if !self.tty {
            return;
        }
        let Ok(mut drawn) = self.drawn.lock() else {
            return;
        };
        if done < total && drawn.is_some_and(|t| t.elapsed() < Duration::from_millis(100)) {
            return;
        }
        *drawn = Some(Instant::now());
        // \x1b[2K clears the line: a shorter line must not leave the longer one's tail.
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r\x1b[2K{}", self.line(stage, done, total));
        let _ = err.flush();
    }

    /// Ends the line (the next output starts on a fresh one).
    pub fn finish(&self) {
        if self.tty && self.drawn.lock().is_ok_and(|d| d.is_some()) {
            eprintln!();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_fills_with_the_steps_and_a_pipe_draws_nothing() {
        let p = Progress::with_terminal("part a", false);
        assert!(!p.is_drawn());
        p.update("depths", 3, 23); // nothing to see, nothing to fail
        let line = p.line("depths", 15, 30);
        assert!(
            line.starts_with("part a [###############...............] 15/30 depths ("),
            "{line}"
        );
        assert!(
            p.line("x", 9, 0)
                .contains("[##############################] 9/0")
        );
    }
}

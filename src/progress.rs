//! Progress on stderr for long work (indicatif), silenced by `--quiet`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar on stderr, or nothing when quiet. Cheap to clone and to update from many threads.
#[derive(Debug, Clone)]
pub struct Progress {
    bar: ProgressBar,
    quiet: bool,
}

impl Progress {
    /// A bar of `total` steps labelled `message`; hidden if `quiet`.
    pub fn new(total: u64, message: &str, quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template(
                    "{msg:>12} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})",
                )
                .expect("a valid template"),
            );
            bar
        };
        bar.set_message(message.to_string());
        Self { bar, quiet }
    }

    /// A progress that shows nothing.
    pub fn hidden() -> Self {
        Self::new(0, "", true)
    }

    /// Start again at 0 of `total` steps with a new label (the elapsed time and the estimate restart).
    pub fn restart(&self, total: u64, message: &str) {
        self.bar.reset();
        self.bar.set_length(total);
        self.bar.set_message(message.to_string());
    }

    /// Advance by `n` steps. Nothing when quiet: a hidden bar still reads the clock and updates an
    /// atomic shared by every thread at each step, and the sample-set builders step once per pixel
    /// (measured: 2% of a Levenberg-Marquardt fit at R = 1 mm, where the fit's bar is hidden).
    #[inline]
    pub fn inc(&self, n: u64) {
        if !self.quiet {
            self.bar.inc(n);
        }
    }

    /// Print a line to stderr (above the bar, if one is drawn), unless quiet.
    pub fn println(&self, line: &str) {
        if !self.quiet {
            self.bar.suspend(|| eprintln!("{line}"));
        }
    }

    /// Finish and clear the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

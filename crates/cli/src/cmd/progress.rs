//! Progress bars on stderr for the commands that take a while (`study`, `train`, `demo`,
//! `run` replaying at full speed).
//!
//! The library reports steps through [`wristemg_pipeline::Progress`]; this draws them with
//! indicatif, with the time left, only when stderr is a terminal (indicatif's stderr target
//! draws nothing otherwise, so a pipe or a file gets no bar characters) and never with
//! `--quiet`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use wristemg_pipeline::Progress;

/// The `--quiet` flag, shared by the commands with a progress bar.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct QuietArg {
    /// Draw no progress bar (none is drawn either when stderr is not a terminal).
    #[arg(long, short)]
    pub quiet: bool,
}

/// A progress bar on stderr, one per computation the library begins.
#[derive(Debug)]
pub struct Bar {
    enabled: bool,
    unit: &'static str,
    bar: Mutex<Option<ProgressBar>>,
}

impl Bar {
    /// A bar that draws when stderr is a terminal and `quiet` is off.
    pub fn new(quiet: QuietArg) -> Self {
        Self::counting(quiet, "fits")
    }

    /// The same, counting `unit` (e.g. "samples" for a replay) instead of model fits.
    pub fn counting(quiet: QuietArg, unit: &'static str) -> Self {
        Self {
            enabled: !quiet.quiet && std::io::stderr().is_terminal(),
            unit,
            bar: Mutex::new(None),
        }
    }

    /// True when the bar draws (stderr is a terminal and `--quiet` is off).
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Clears the bar from the terminal (before the command prints its results).
    pub fn finish(&self) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
            b.finish_and_clear();
        }
    }
}

impl Progress for Bar {
    fn begin(&self, what: &str, total: u64) {
        if !self.enabled {
            return;
        }
        let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template(&format!(
                "{{msg:<20}} [{{bar:40}}] {{pos}}/{{len}} {}, {{elapsed}} elapsed, about {{eta}} left",
                self.unit
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_message(what.to_string());
        let mut slot = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = slot.replace(b) {
            old.finish_and_clear();
        }
    }

    fn advance(&self, steps: u64) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            b.inc(steps);
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.finish();
    }
}

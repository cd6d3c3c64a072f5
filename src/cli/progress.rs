//! Progress bars on stderr for a person at a terminal (chains synthesized, grasps validated,
//! with rate and time left); nothing at all when stderr is not a terminal, so logs and pipes
//! stay clean.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// One bar per phase (`synthesize`, `validate`, ...): a phase's first update starts its bar
/// and ends the one before. Updates may come from any thread.
pub struct PhaseProgress {
    visible: bool,
    current: Mutex<Option<(String, ProgressBar)>>,
}

impl PhaseProgress {
    /// Bars drawn on stderr if it is a terminal, else none.
    pub fn on_stderr() -> Self {
        Self {
            visible: std::io::stderr().is_terminal(),
            current: Mutex::new(None),
        }
    }

    /// `done` of `total` (chains, grasps, cases) in `phase`.
    pub fn update(&self, phase: &str, done: usize, total: usize) {
        if !self.visible {
            return;
        }
        let mut current = self.current.lock().unwrap_or_else(|e| e.into_inner());
        if current.as_ref().is_none_or(|(name, _)| name != phase) {
            if let Some((_, bar)) = current.take() {
                bar.finish();
            }
            *current = Some((phase.to_string(), new_bar(phase, total)));
        }
        if let Some((_, bar)) = current.as_ref() {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            if done >= total {
                bar.finish();
            }
        }
    }
}

impl Drop for PhaseProgress {
    fn drop(&mut self) {
        let current = self.current.get_mut().unwrap_or_else(|e| e.into_inner());
        if let Some((_, bar)) = current.take() {
            bar.finish();
        }
    }
}

fn new_bar(phase: &str, total: usize) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} ({rate}, {eta} left)")
            .expect("the template is valid")
            .with_key(
                "rate",
                |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.1}/s", state.per_sec());
                },
            )
            .progress_chars("=> "),
    );
    bar.set_prefix(phase.to_string());
    bar
}

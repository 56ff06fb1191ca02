//! Progress bars for the core's progress callbacks.

use crate::dr::Progress;
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::RwLock;

/// A spinner with the elapsed time for a step that reports no progress of its own (level
/// maps, an HNSW build); hidden when stderr is not a terminal. Stop it with `finish`.
pub fn spinner(message: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner().with_message(message.to_string());
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg:40} [{elapsed_precise}]")
            .expect("valid template"),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

/// One bar per stage on stderr; finished stages stay on screen with their time. Hidden when
/// stderr is not a terminal.
#[derive(Default)]
pub struct Bars {
    bar: RwLock<Option<ProgressBar>>,
}

impl Progress for Bars {
    fn stage(&self, name: &str, total: u64) {
        let bar = ProgressBar::new(total).with_message(name.to_string());
        bar.set_style(
            ProgressStyle::with_template(
                "{msg:40} {bar:30} {pos:>9}/{len:9} [{elapsed_precise} eta {eta}]",
            )
            .expect("valid template"),
        );
        if let Some(old) = self.bar.write().expect("bar lock").replace(bar) {
            old.finish();
        }
    }

    fn advance(&self, units: u64) {
        if let Some(bar) = self.bar.read().expect("bar lock").as_ref() {
            bar.inc(units);
        }
    }

    fn message(&self, text: &str) {
        if let Some(bar) = self.bar.read().expect("bar lock").as_ref() {
            bar.set_message(text.to_string());
        }
    }

    fn finish(&self) {
        if let Some(bar) = self.bar.write().expect("bar lock").take() {
            let len = bar.length().unwrap_or(0);
            bar.set_position(len);
            bar.finish();
        }
    }
}

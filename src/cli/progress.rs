//! Progress bars for the core's progress callbacks.

use crate::dr::Progress;
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::RwLock;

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

    fn note(&self, text: &str) {
        match self.bar.read().expect("bar lock").as_ref() {
            Some(bar) => bar.suspend(|| eprintln!("{text}")),
            None => eprintln!("{text}"),
        }
        pause_if_asked(text);
    }
}

/// Names an environment variable for the resume tests: when a note contains its value, the
/// process stops there (sleeps) so that the test can kill it at a known point of a build.
pub const PAUSE_AFTER_NOTE: &str = "HSNE_VOLUME_PAUSE_AFTER_NOTE";

fn pause_if_asked(text: &str) {
    let Some(wanted) = std::env::var_os(PAUSE_AFTER_NOTE) else {
        return;
    };
    if !wanted.is_empty() && text.contains(&*wanted.to_string_lossy()) {
        eprintln!("paused after this note ({PAUSE_AFTER_NOTE}); waiting to be killed");
        loop {
            std::thread::sleep(std::time::Duration::from_secs(3600));
        }
    }
}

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
    }
}

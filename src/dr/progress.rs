//! Progress reporting as callbacks, so the core never prints (the CLI draws bars).

/// Receives the progress of long computations. Implementations must be cheap and thread-safe:
/// `advance` is called from worker threads.
pub trait Progress: Sync {
    /// A new stage with `total` units of work begins.
    fn stage(&self, _name: &str, _total: u64) {}
    /// `units` more units are done.
    fn advance(&self, _units: u64) {}
    /// Extra information about the current stage (e.g. a KL divergence).
    fn message(&self, _text: &str) {}
    /// The current stage is complete.
    fn finish(&self) {}
    /// Something the person should read even without a bar: a damaged cache file being
    /// rebuilt, a hierarchy that stopped early. Dropped unless the receiver shows it.
    fn note(&self, _text: &str) {}
}

/// Reports nothing.
pub struct NoProgress;

impl Progress for NoProgress {}

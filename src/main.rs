//! The `hsne-volume` binary: see `hsne-volume --help`.

// Counts heap bytes so `bench` can report each stage's peak memory exactly.
#[global_allocator]
static ALLOCATOR: hsne_volume::report::memory::CountingAllocator =
    hsne_volume::report::memory::CountingAllocator;

fn main() -> std::process::ExitCode {
    match hsne_volume::cli::run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

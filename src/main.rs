//! The `hsne-volume` binary: see `hsne-volume --help`.

// Counts heap bytes once `bench` starts measuring, so it can report each stage's peak memory
// exactly; everything else only pays a relaxed load per allocation.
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

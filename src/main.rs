//! The `hsne-volume` binary: see `hsne-volume --help`.

fn main() -> std::process::ExitCode {
    match hsne_volume::cli::run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

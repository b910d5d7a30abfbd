//! `piezostep`: thin binary over the library (see `piezostep --help`).

use clap::Parser;

fn main() {
    // Exit quietly when stdout is closed early (`piezostep inspect … | head`)
    // instead of panicking on the broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = piezostep::cli::Cli::parse();
    if let Err(failure) = piezostep::cli::run(cli) {
        eprintln!("error: {}", failure.message);
        std::process::exit(failure.code);
    }
}

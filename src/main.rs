//! `piezostep`: thin binary over the library (see `piezostep --help`).

use clap::Parser;

fn main() {
    let cli = piezostep::cli::Cli::parse();
    if let Err(failure) = piezostep::cli::run(cli) {
        eprintln!("error: {}", failure.message);
        std::process::exit(failure.code);
    }
}

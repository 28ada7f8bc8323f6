//! The `dmfb` binary: parses the command line and maps failures to exit codes.

use clap::Parser;

fn main() {
    let cli = dmfb::cli::Cli::parse();
    if let Err(f) = dmfb::cli::run(cli) {
        eprintln!("dmfb: {}", f.message);
        std::process::exit(f.code);
    }
}

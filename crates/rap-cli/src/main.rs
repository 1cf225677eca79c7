//! The `rap` binary.

fn main() {
    std::process::exit(rap_cli::run());
}

//! The `sssfit` command line; see `sssfit --help`.

fn main() -> std::process::ExitCode {
    sssfit::cli::main()
}

//! `trainer`: dataset recording and collection runs, and the learning commands (π_priori,
//! labels, reward model, tuning, evaluation, the whole pipeline, sweeps, the sketch page).
//! The command line lives in `cli/`; the library does the work.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}

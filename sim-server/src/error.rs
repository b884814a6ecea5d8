//! The one error type of the simulator library: every variant names what went wrong and,
//! where a user can act, how to fix it.

use std::path::PathBuf;

/// Errors of the simulator library.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A parameter or input file could not be read.
    #[error("cannot read {path}: {source}. Check the path (parameter files ship in sim-server/data/params; pass --params-dir to use another copy)")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// A CSV file is malformed.
    #[error("{path}, line {line}: {message}")]
    Csv {
        /// File that failed.
        path: PathBuf,
        /// 1-based line number in the file (the header is line 1).
        line: u64,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A patient name that is not one of the 30 virtual patients.
    #[error("unknown patient '{name}': expected one of adolescent#001..#010, adult#001..#010, child#001..#010 (or 'all'; '_' may replace '#')")]
    UnknownPatient {
        /// The name as given.
        name: String,
    },
    /// A named device (sensor, pump) missing from its parameter table.
    #[error("unknown {kind} '{name}': the parameter table has {available}")]
    UnknownDevice {
        /// "sensor" or "pump".
        kind: &'static str,
        /// The name as given.
        name: String,
        /// Names present in the table.
        available: String,
    },
    /// An input value that cannot be simulated (NaN, negative, out of range).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The shared-memory service of a run failed (iceoryx2 node, service, loan, send), or a
    /// peer process did not subscribe in time.
    #[error("IPC: {0}")]
    Ipc(String),
    /// A configuration value out of its allowed range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The integrator could not complete a minute.
    #[error("integrator failed at minute {minute} for {patient}: {reason}")]
    Integrator {
        /// Patient name.
        patient: String,
        /// Model minute at which it failed.
        minute: u64,
        /// Reason (step-count limit, step size underflow).
        reason: String,
    },
    /// Writing an output failed.
    #[error(
        "cannot write {path}: {source}. Check that the folder exists and is writable, and that the disk has space"
    )]
    Write {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
}

/// Result alias of the simulator library.
pub type Result<T> = std::result::Result<T, SimError>;

//! ipc-types: the `#[repr(C)]`, zero-copy message types and service names shared by the
//! sim-server, controller and trainer processes.
//!
//! Not built yet: the messages (observation, dose and transition batches) arrive with the
//! IPC service (issue "Zero-copy simulation service"). Nothing here pretends to work.

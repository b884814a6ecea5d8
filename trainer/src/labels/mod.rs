//! Preference labels: the simulated patient's preference functions and label faults
//! (SPEC §4), simulated labelling of a dataset, and the labels file that both the
//! simulated labeller and the sketch tool write and the reward model reads.

pub mod file;
pub mod preferences;
pub mod simulate;

pub use file::{join_to_rows, read_labels, write_labels, LabelRow, LabelsError};
pub use preferences::{LabelFaults, Preference};
pub use simulate::{label, LabelConfig, Labels};

//! Where transitions come from and how they are read: the dataset folder format, the
//! demonstrator's data generated in process, the recorder and the three-process collection
//! run, and the Nightscout importer (a patient's own records).

pub mod collect;
pub mod dataset;
pub mod demonstrator;
pub mod nightscout;
pub mod record;

pub use dataset::{load_data, load_patient, load_sidecar, DatasetError, PatientData, Transitions};

//! Where transitions come from and how they are read: the dataset folder format, the
//! demonstrator's data generated in process, the recorder and the three-process collection
//! run, the Nightscout importer and the dataset built from a patient's own records
//! (entries, treatments, profile).

pub mod collect;
pub mod dataset;
pub mod demonstrator;
pub mod nightscout;
pub mod own_records;
pub mod profile;
pub mod record;

pub use dataset::{load_data, load_patient, load_sidecar, DatasetError, PatientData, Transitions};

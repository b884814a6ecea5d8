//! `trainer sketch`: the reward-sketching tool (paper §"Reward Sketching for Preference
//! Labelling", SPEC §6), a front end of its own beside the learning chain. A local web page
//! shows a glucose history (CGM with carbs, basal and bolus insulin, `series`) above a
//! reward lane where the user draws a curve in [−1, 1]; every change is sent to the server
//! (`server`), which keeps the labels in memory and rewrites the labels file atomically
//! after each one (`store`), so a closed tab or a killed server loses at most the stroke in
//! flight. The labels file is the one `trainer label` writes and `train-reward` reads.

pub mod http;
pub mod series;
pub mod server;
pub mod store;

use std::path::Path;

use crate::data::demonstrator::generate_demonstrator_data;

pub use series::Series;
pub use server::{bind, serve, serve_linked, Access, SliderLink};
pub use store::LabelStore;

/// The demo: three weeks of the PID demonstrator on this patient.
pub const DEMO_PATIENT: &str = "adult#003";
/// The demo's length: 21 days of 3-minute steps.
pub const DEMO_SAMPLES: u64 = 21 * 480;

/// Generates the demo (three weeks of the PID demonstrator on [`DEMO_PATIENT`], seed 0)
/// into `dir`, the same bytes every time.
pub fn write_demo(dir: &Path) -> anyhow::Result<()> {
    let catalog = sim_server::Catalog::embedded();
    Ok(generate_demonstrator_data(&catalog, DEMO_PATIENT, DEMO_SAMPLES, 0, sim_server::SimConfig::default(), dir)?)
}

/// A three-sample series for the sketch's unit tests.
#[cfg(test)]
pub(crate) mod tests_support {
    use super::Series;

    pub(crate) fn series() -> Series {
        Series {
            patient: "p".into(),
            source: "test".into(),
            minute: vec![0.0, 3.0, 6.0],
            cgm_mg_dl: vec![Some(100.0), None, Some(120.0)],
            basal_u_per_h: vec![Some(1.0); 3],
            bolus_u: vec![0.0; 3],
            carbs_g: vec![0.0; 3],
            episode: vec![0; 3],
            step: vec![0, 1, 2],
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::series;
    use super::*;

    #[test]
    fn changes_are_checked_saved_and_read_back() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("sub/labels.csv");
        let s = series();
        let mut store = LabelStore::open(&path, &s).expect("open");
        assert!(store.apply(&s, 0, &[Some(0.5), None, Some(-1.0)]).is_ok());
        assert!(store.apply(&s, 2, &[Some(0.5), Some(0.5)]).expect_err("past the end").contains("outside the history"));
        assert!(store.apply(&s, 0, &[Some(1.5)]).expect_err("range").contains("outside [-1, 1]"));
        assert!(store.apply(&s, 1, &[Some(0.1)]).expect_err("gap").contains("CGM gap"));
        store.save(&s).expect("save");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "patient,episode,step,reward\np,0,0,0.5\np,0,2,-1\n");
        let back = LabelStore::open(&path, &s).expect("reopen");
        assert_eq!(back.values(), &[Some(0.5), None, Some(-1.0)]);
        // another patient's file, or another dataset's, is refused
        let other = Series { patient: "q".into(), ..series() };
        let e = format!("{:#}", LabelStore::open(&path, &other).expect_err("patient"));
        assert!(e.contains("labels for patient 'p'") && e.contains("--labels"), "{e}");
        let shorter = Series { step: vec![5, 6, 7], ..series() };
        let e = format!("{:#}", LabelStore::open(&path, &shorter).expect_err("dataset"));
        assert!(e.contains("line 2") && e.contains("another dataset"), "{e}");
    }

    #[test]
    fn imported_records_keep_their_utc_times() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("labels.csv");
        let s = Series { start_utc_ms: Some(1_709_287_200_000), ..series() };
        let mut store = LabelStore::open(&path, &s).expect("open");
        store.apply(&s, 2, &[Some(0.25)]).expect("apply");
        store.save(&s).expect("save");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, "patient,episode,step,time,reward\np,0,2,2024-03-01T10:06:00Z,0.25\n");
        assert_eq!(LabelStore::open(&path, &s).expect("reopen").count(), 1);
        let shifted = Series { start_utc_ms: Some(1_709_287_200_000 + 86_400_000), ..series() };
        assert!(format!("{:#}", LabelStore::open(&path, &shifted).expect_err("other import"))
            .contains("another dataset or import"));
    }
}

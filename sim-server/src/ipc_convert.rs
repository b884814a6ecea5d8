//! Conversions between the engine's observations and transitions and their shared-memory
//! records (`ipc-types`). Values are copied bit for bit, so a dataset recorded through IPC
//! is byte-identical to one written in-process.

use ipc_types::{
    ObservationRecord, TransitionRecord, TRANSITION_DOSE_FALLBACK, TRANSITION_TERMINATED, TRANSITION_TRUNCATED,
};

use crate::controller::Observation;
use crate::dataset::Row;
use crate::virtual_patient::Transition;

/// An observation as its record.
pub fn observation_record(o: &Observation) -> ObservationRecord {
    ObservationRecord {
        slot: o.slot,
        flags: u32::from(o.flags),
        episode: o.episode,
        step: o.step,
        minute: o.minute,
        cgm_mg_dl: o.cgm_mg_dl,
        state: o.state,
    }
}

/// A record as an observation.
pub fn observation_from_record(r: &ObservationRecord) -> Observation {
    Observation {
        slot: r.slot,
        episode: r.episode,
        step: r.step,
        minute: r.minute,
        state: r.state,
        cgm_mg_dl: r.cgm_mg_dl,
        flags: (r.flags & 0xff) as u8,
    }
}

/// A transition as its record.
pub fn transition_record(t: &Transition) -> TransitionRecord {
    let flags = if t.terminated { TRANSITION_TERMINATED } else { 0 }
        | if t.truncated { TRANSITION_TRUNCATED } else { 0 }
        | if t.dose_fallback { TRANSITION_DOSE_FALLBACK } else { 0 };
    TransitionRecord {
        slot: t.slot,
        episode: t.episode,
        step: t.step,
        flags,
        state: t.state,
        action_u_per_min: t.action_u_per_min,
        reward: t.reward,
        next_state: t.next_state,
        bg_mg_dl: t.bg_mg_dl,
        cgm_mg_dl: t.cgm_mg_dl,
        carbs_g: t.carbs_g,
        insulin_u: t.insulin_u,
        bolus_u: t.bolus_u,
    }
}

/// A record as a dataset row, borrowed in place (no copy of its features).
pub fn row_of_record(r: &TransitionRecord) -> Row<'_> {
    Row {
        episode: r.episode,
        step: r.step,
        state: &r.state,
        action_u_per_min: r.action_u_per_min,
        reward: r.reward,
        next_state: &r.next_state,
        terminated: r.flags & TRANSITION_TERMINATED != 0,
        truncated: r.flags & TRANSITION_TRUNCATED != 0,
        raw: [r.bg_mg_dl, r.cgm_mg_dl, r.carbs_g, r.insulin_u, r.bolus_u],
    }
}

/// A record as a transition: only the test that the record loses nothing needs it (the
/// recorder formats records in place, `row_of_record`).
#[cfg(test)]
fn transition_from_record(r: &TransitionRecord) -> Transition {
    Transition {
        slot: r.slot,
        episode: r.episode,
        step: r.step,
        state: r.state,
        action_u_per_min: r.action_u_per_min,
        reward: r.reward,
        next_state: r.next_state,
        terminated: r.flags & TRANSITION_TERMINATED != 0,
        truncated: r.flags & TRANSITION_TRUNCATED != 0,
        bg_mg_dl: r.bg_mg_dl,
        cgm_mg_dl: r.cgm_mg_dl,
        carbs_g: r.carbs_g,
        insulin_u: r.insulin_u,
        bolus_u: r.bolus_u,
        dose_fallback: r.flags & TRANSITION_DOSE_FALLBACK != 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Catalog, Cohort, SimConfig};

    #[test]
    fn round_trips_are_exact() {
        let catalog = Catalog::embedded();
        let patients = catalog.select("adult#003").expect("p");
        let mut cohort = Cohort::new(&catalog, SimConfig::default(), &patients, 1, 3).expect("cohort");
        let o = cohort.observations()[0];
        assert_eq!(observation_from_record(&observation_record(&o)), o);
        let t = cohort.step(&[f64::NAN]).expect("step")[0];
        assert_eq!(transition_from_record(&transition_record(&t)), t);
    }

    #[test]
    fn a_record_formats_as_its_transition() {
        use crate::cohort::TransitionSink;
        use crate::dataset::CsvTransitionWriter;
        let catalog = Catalog::embedded();
        let patients = catalog.select("adult#003").expect("p");
        let mut cohort = Cohort::new(&catalog, SimConfig::default(), &patients, 1, 3).expect("cohort");
        let dir = tempfile::tempdir().expect("tmp");
        let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
        let mut wa = CsvTransitionWriter::create_streaming(&a, "adult#003").expect("a");
        let mut wb = CsvTransitionWriter::create_streaming(&b, "adult#003").expect("b");
        for dose in [0.01, f64::NAN, 0.03] {
            let mut t = cohort.step(&[dose]).expect("step")[0];
            t.truncated = dose == 0.03;
            wa.record(&t).expect("row");
            wb.write_row(row_of_record(&transition_record(&t))).expect("row");
        }
        wa.finish().expect("a");
        wb.finish().expect("b");
        let (a, b) = (std::fs::read_to_string(a).expect("a"), std::fs::read_to_string(b).expect("b"));
        assert_eq!(a.lines().count(), 4);
        assert_eq!(a, b);
    }
}

//! The one check every receiver makes of a batch before it reads a record: the sender's
//! message version, a known kind, a slice of exactly the cohort's size (in the header and
//! in the payload), and slots 0, 1, 2, … in order. Whether the tick is the one expected
//! is the receiver's own rule (a simulator ignores a late dose batch, a recorder a repeated
//! one), so it stays with the receiver.

use crate::{BatchHeader, BatchKind, DoseRecord, ObservationRecord, TransitionRecord, MESSAGE_VERSION};

/// A record of a batch: it names its cohort slot.
pub trait Slotted {
    /// The record's cohort slot.
    fn slot(&self) -> u32;
}

impl Slotted for ObservationRecord {
    fn slot(&self) -> u32 {
        self.slot
    }
}

impl Slotted for DoseRecord {
    fn slot(&self) -> u32 {
        self.slot
    }
}

impl Slotted for TransitionRecord {
    fn slot(&self) -> u32 {
        self.slot
    }
}

/// A batch that passed the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Batch {
    /// A tick's records: exactly one per slot, in slot order.
    Data {
        /// The tick.
        tick: u64,
    },
    /// The sender's run is over (its payload is not read).
    EndOfRun {
        /// Ticks the sender published.
        tick: u64,
        /// The sender's cohort size.
        cohort_size: u32,
    },
}

/// Why a batch was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// The sender speaks another message version.
    #[error("message version {found}, this build speaks {MESSAGE_VERSION}: run matching paint-rs builds")]
    Version {
        /// The sender's version.
        found: u32,
    },
    /// The kind is neither data nor end of run.
    #[error("unknown batch kind {found} (0 = data, 1 = end of run): the sender does not speak this protocol")]
    Kind {
        /// The kind found.
        found: u32,
    },
    /// The header's cohort size or the payload's length is not the receiver's cohort.
    #[error("the sender's cohort has {header} patients ({rows} records) but this receiver's config has {expected}: start every process with the same --config")]
    CohortSize {
        /// The header's cohort size.
        header: u32,
        /// Records in the payload.
        rows: usize,
        /// The receiver's cohort size.
        expected: usize,
    },
    /// A record is not at its slot's position.
    #[error("tick {tick} holds slot {slot} at position {position}: the sender's records are out of order")]
    SlotOrder {
        /// The batch's tick.
        tick: u64,
        /// Position in the payload.
        position: usize,
        /// Slot of the record there.
        slot: u32,
    },
}

/// Checks `header` and `rows` against a receiver whose cohort has `cohort_size` slots.
pub fn check_batch<R: Slotted>(header: &BatchHeader, rows: &[R], cohort_size: usize) -> Result<Batch, BatchError> {
    if header.version != MESSAGE_VERSION {
        return Err(BatchError::Version { found: header.version });
    }
    if header.kind == BatchKind::EndOfRun as u32 {
        return Ok(Batch::EndOfRun { tick: header.tick, cohort_size: header.cohort_size });
    }
    if header.kind != BatchKind::Data as u32 {
        return Err(BatchError::Kind { found: header.kind });
    }
    if header.cohort_size as usize != cohort_size || rows.len() != cohort_size {
        return Err(BatchError::CohortSize { header: header.cohort_size, rows: rows.len(), expected: cohort_size });
    }
    if let Some((position, r)) = rows.iter().enumerate().find(|(i, r)| r.slot() as usize != *i) {
        return Err(BatchError::SlotOrder { tick: header.tick, position, slot: r.slot() });
    }
    Ok(Batch::Data { tick: header.tick })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(kind: u32, cohort_size: u32) -> BatchHeader {
        BatchHeader { version: MESSAGE_VERSION, kind, tick: 7, cohort_size, reserved: 0 }
    }

    fn doses(slots: &[u32]) -> Vec<DoseRecord> {
        slots.iter().map(|&slot| DoseRecord { slot, reserved: 0, basal_u_per_min: 0.01 }).collect()
    }

    #[test]
    fn a_well_formed_batch_passes() {
        assert_eq!(check_batch(&header(0, 3), &doses(&[0, 1, 2]), 3), Ok(Batch::Data { tick: 7 }));
        assert_eq!(
            check_batch::<DoseRecord>(&header(1, 3), &[], 3),
            Ok(Batch::EndOfRun { tick: 7, cohort_size: 3 }),
            "an end of run is not read past its header"
        );
    }

    #[test]
    fn each_refusal_names_its_cause() {
        let mut h = header(0, 3);
        h.version = MESSAGE_VERSION + 1;
        let e = check_batch(&h, &doses(&[0, 1, 2]), 3).expect_err("version");
        assert!(e.to_string().contains(&format!("message version {}", MESSAGE_VERSION + 1)), "{e}");
        let e = check_batch(&header(9, 3), &doses(&[0, 1, 2]), 3).expect_err("kind");
        assert_eq!(e, BatchError::Kind { found: 9 });
        let e = check_batch(&header(0, 3), &doses(&[0, 1]), 3).expect_err("short payload");
        assert!(e.to_string().contains("cohort has 3 patients (2 records) but this receiver's config has 3"), "{e}");
        let e = check_batch(&header(0, 2), &doses(&[0, 1]), 3).expect_err("other cohort");
        assert!(matches!(e, BatchError::CohortSize { header: 2, rows: 2, expected: 3 }), "{e}");
        let e = check_batch(&header(0, 3), &doses(&[0, 2, 1]), 3).expect_err("order");
        assert_eq!(e, BatchError::SlotOrder { tick: 7, position: 1, slot: 2 });
    }
}

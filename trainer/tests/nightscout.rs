//! The Nightscout importer on small exports written for the purpose
//! (`tests/fixtures/nightscout/`): mg/dL and mmol/L readings, a sensor gap, a reading
//! uploaded twice, records newest first (as Nightscout exports them), a calibration record,
//! treatments with a duplicate, a temp basal and a timezone offset, and a malformed record.

use std::path::{Path, PathBuf};

use trainer::data::nightscout::{import, Units, MG_DL_PER_MMOL_L};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nightscout").join(name)
}

#[test]
fn mg_dl_export_with_gap_duplicates_and_treatments() {
    let g = import(&fixture("entries-mgdl.json"), Some(&fixture("treatments.json")), Units::Auto).expect("import");
    assert_eq!(g.start_ms, 1_709_287_200_000, "2024-03-01T10:00:00Z");
    assert_eq!(g.len(), 61, "10:00 … 13:00 every 3 minutes");
    let r = &g.report;
    assert_eq!((r.units, r.readings, r.duplicate_readings, r.skipped_entries), ("mg/dL", 29, 1, 1));
    assert!(r.out_of_order > 0, "the export is newest first");
    // readings every 5 min from 100 mg/dL rising 2 per reading: grid time 10:03 is 100 + 2·3/5
    assert_eq!(g.cgm_mg_dl[0], Some(100.0));
    assert!((g.cgm_mg_dl[1].expect("10:03") - 101.2).abs() < 1e-4);
    // the 45-minute gap (11:15 → 12:00) is kept: grid times 11:18 … 11:57 have no CGM
    assert_eq!(g.cgm_mg_dl[25], Some(130.0));
    assert!(g.cgm_mg_dl[26..40].iter().all(Option::is_none));
    assert_eq!(g.cgm_mg_dl[40], Some(148.0));
    assert_eq!(r.gap_steps, 14);
    // treatments: one copy of the duplicated meal bolus, the correction at 12:30+01:00 = 11:30Z
    assert_eq!((g.bolus_u[10], g.carbs_g[10]), (5.0, 50.0));
    assert_eq!(g.bolus_u[30], 1.5);
    assert_eq!(g.bolus_u.iter().sum::<f64>(), 6.5);
    assert_eq!((r.treatments, r.duplicate_treatments, r.skipped_treatments), (3, 1, 1));
    assert_eq!(g.basal_u_per_h[19], None);
    assert!(g.basal_u_per_h[20..30].iter().all(|&b| b == Some(0.6)), "temp basal 11:00 for 30 min");
    assert_eq!(g.basal_u_per_h[30], None);
}

#[test]
fn mmol_export_is_converted() {
    let g = import(&fixture("entries-mmol.json"), None, Units::Auto).expect("import");
    assert_eq!(g.report.units, "mmol/L");
    let first = g.cgm_mg_dl[0].expect("first");
    assert!((first - 5.5 * MG_DL_PER_MMOL_L).abs() < 1e-3, "{first}");
    assert!(g.cgm_mg_dl.iter().all(|c| c.is_some_and(|v| (90.0..130.0).contains(&v))));
    let forced = import(&fixture("entries-mmol.json"), None, Units::MgDl).expect_err("mg/dL forced");
    assert!(format!("{forced:#}").contains("--units mmol/l"));
}

#[test]
fn a_malformed_record_is_named() {
    let e = format!("{:#}", import(&fixture("entries-malformed.json"), None, Units::Auto).expect_err("malformed"));
    assert!(
        e.contains("entries-malformed.json: record 1") && e.contains("\"broken\"") && e.contains("not a number"),
        "{e}"
    );
    let e = format!("{:#}", import(&fixture("missing.json"), None, Units::Auto).expect_err("missing"));
    assert!(e.contains("missing.json"), "{e}");
}

//! Metrics against an independent implementation: iglu-python 0.4.3 on the same trace
//! (`fixtures/metrics_iglu.json`, produced once by `benches/scripts/metrics_fixture.py`).

use std::path::Path;

use sim_server::glucose_trace::read_glucose_trace;
use sim_server::metrics::glycemic_metrics;

#[test]
fn agrees_with_iglu_python() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let trace = read_glucose_trace(&dir.join("metrics_trace.csv"), None).expect("trace");
    assert_eq!(trace.column, "cgm_mg_dl");
    let m = glycemic_metrics(&trace.values_mg_dl).expect("metrics");
    let text = std::fs::read_to_string(dir.join("metrics_iglu.json")).expect("fixture");
    let iglu: serde_json::Value = serde_json::from_str(&text).expect("json");
    let f = |k: &str| iglu[k].as_f64().unwrap_or_else(|| panic!("{k}"));
    assert_eq!(m.n as f64, f("n"));
    let close = |ours: f64, theirs: f64, what: &str| {
        assert!((ours - theirs).abs() <= 1e-9 * theirs.abs().max(1.0), "{what}: ours {ours}, iglu {theirs}");
    };
    close(m.tir_70_180_pct, f("in_range_70_180"), "TIR");
    close(m.tbr_below_54_pct, f("below_54"), "TBR<54");
    close(m.tbr_below_70_pct, f("below_70"), "TBR<70");
    close(m.tar_above_180_pct, f("above_180"), "TAR>180");
    close(m.tar_above_250_pct, f("above_250"), "TAR>250");
    close(m.mean_mg_dl, f("mean_glu"), "mean");
    close(m.gmi_pct, f("gmi"), "GMI");
    // iglu's SD and CV use the sample SD; ours is the population SD (SPEC §3).
    let n = m.n as f64;
    close(m.sd_mg_dl * (n / (n - 1.0)).sqrt(), f("sd_glu_sample"), "SD");
    close(m.cov_pct * (n / (n - 1.0)).sqrt(), f("cv_glu_sample"), "CoV");
    // iglu writes LBGI as 22.77·mean(min(0, f)²) with f without the 1.509 factor; 22.77
    // is 10·1.509² rounded, so agreement is to that rounding (1e-4 relative).
    for (ours, theirs, what) in [(m.lbgi, f("lbgi"), "LBGI"), (m.hbgi, f("hbgi"), "HBGI")] {
        assert!((ours - theirs).abs() <= 1e-4 * theirs, "{what}: ours {ours}, iglu {theirs}");
    }
}

//! The fuzz targets' CI run: a bounded number of seeded cases per target (seconds each);
//! every input parses or is refused with an error naming its file — no panic, no hang
//! (the watchdog aborts), no allocation past the address-space cap.

#[test]
fn every_parser_of_outside_input_survives_seeded_mutations() {
    let cases: u64 = std::env::var("PAINT_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(1500);
    benches::fuzz::cap_address_space(16 << 30);
    let mut failures = Vec::new();
    for target in benches::fuzz::targets() {
        let r = benches::fuzz::campaign(&target, cases, 20_261_216);
        eprintln!(
            "{}: {} cases, {} parsed, {} refused, slowest {:.1} ms",
            target.name,
            r.cases,
            r.parsed,
            r.refused,
            r.slowest.as_secs_f64() * 1e3
        );
        assert!(r.parsed > 0, "{}: not even its seeds parse — the seeds are stale", target.name);
        assert!(r.refused > 0, "{}: nothing was refused — the mutations do not reach the parser", target.name);
        for (input, what) in r.failures.iter().take(3) {
            failures.push(format!("{}: {what}\n  input: {:?}", target.name, String::from_utf8_lossy(input)));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

//! A long fuzz campaign: `fuzz [--cases N] [--seed S] [--target NAME]` runs N seeded cases
//! of each target (default 100,000), prints each target's figures, writes any failing
//! input under the temp folder and exits 1 if there was one.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let number = |flag: &str, default: u64| {
        value(flag).map_or(default, |v| {
            v.parse().unwrap_or_else(|_| {
                eprintln!("fuzz: {flag} {v:?} is not a whole number");
                std::process::exit(2)
            })
        })
    };
    let (cases, seed, only) = (number("--cases", 100_000), number("--seed", 1), value("--target"));
    benches::fuzz::cap_address_space(16 << 30);
    let targets = benches::fuzz::targets();
    if let Some(name) = &only {
        if !targets.iter().any(|t| t.name == name) {
            let names: Vec<&str> = targets.iter().map(|t| t.name).collect();
            eprintln!("fuzz: no target {name}; the targets: {}", names.join(", "));
            std::process::exit(2);
        }
    }
    let mut failed = false;
    println!("target,cases,parsed,refused,failures,slowest_ms,wall_s");
    for target in targets.iter().filter(|t| only.as_deref().is_none_or(|n| n == t.name)) {
        let started = std::time::Instant::now();
        let r = benches::fuzz::campaign(target, cases, seed);
        println!(
            "{},{},{},{},{},{:.1},{:.1}",
            target.name,
            r.cases,
            r.parsed,
            r.refused,
            r.failures.len(),
            r.slowest.as_secs_f64() * 1e3,
            started.elapsed().as_secs_f64()
        );
        for (k, (input, what)) in r.failures.iter().enumerate().take(5) {
            let path = std::env::temp_dir().join(format!("fuzz-{}-{k}.bin", target.name));
            let _ = std::fs::write(&path, input);
            eprintln!("fuzz: {}: {what} (input in {})", target.name, path.display());
        }
        failed |= !r.failures.is_empty();
    }
    std::process::exit(i32::from(failed));
}

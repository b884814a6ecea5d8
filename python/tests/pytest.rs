//! Runs the Python package's pytest suite (`python/tests/test_envs.py`) as part of `cargo
//! test --workspace`: a virtualenv under the target directory with pinned gymnasium, numpy,
//! pytest and maturin, the package built into it by `maturin develop --release` (into a
//! target directory of its own: the outer `cargo test` holds the workspace's), then pytest.
//!
//! Without Python, pip's registry or a venv module the test says SKIPPED, unless
//! `PAINT_PYTHON_TESTS=require` (as `.ci/run` sets), where that is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

const PINNED: [&str; 4] = ["maturin==1.7.4", "gymnasium==1.2.2", "numpy==2.2.6", "pytest==8.3.5"];

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"))
}

fn run(what: &str, c: &mut Command) -> Result<String, String> {
    let o = c.output().map_err(|e| format!("{what}: cannot start: {e}"))?;
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    if o.status.success() {
        Ok(text)
    } else {
        Err(format!("{what} failed ({}):\n{text}", o.status))
    }
}

/// The virtualenv with the pinned tools, made once per target directory.
fn venv() -> Result<PathBuf, String> {
    let dir = target_dir().join("paint-py-venv");
    let python = dir.join("bin/python");
    let stamp = dir.join("pinned.txt");
    if std::fs::read_to_string(&stamp).ok().as_deref() != Some(PINNED.join("\n").as_str()) {
        run("python3 -m venv", Command::new("python3").args(["-m", "venv", "--clear"]).arg(&dir))?;
        run("pip install", Command::new(&python).args(["-m", "pip", "install", "-q"]).args(PINNED))?;
        std::fs::write(&stamp, PINNED.join("\n")).map_err(|e| format!("{}: {e}", stamp.display()))?;
    }
    Ok(python)
}

#[test]
fn the_python_package_passes_its_pytest_suite() {
    let required = std::env::var("PAINT_PYTHON_TESTS").is_ok_and(|v| v == "require");
    let python = match venv() {
        Ok(p) => p,
        Err(e) if !required => {
            eprintln!("SKIPPED: the Python tools could not be installed ({e}); PAINT_PYTHON_TESTS=require makes this a failure");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = python.parent().expect("venv bin");
    run(
        "maturin develop",
        Command::new(bin.join("maturin"))
            .args(["develop", "--release", "--quiet"])
            .current_dir(crate_dir)
            .env("VIRTUAL_ENV", bin.parent().expect("venv"))
            .env("CARGO_TARGET_DIR", target_dir().join("paint-py-build")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let out = run(
        "pytest",
        Command::new(&python).args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"]).current_dir(crate_dir),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.contains("passed") && !out.contains("failed"), "{out}");
    eprintln!("{}", out.lines().last().unwrap_or_default());
}

//! The `controller` command's errors as a user meets them (this test also makes cargo
//! build the binary the trainer's three-process tests launch).

use std::process::Command;

fn controller(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_controller")).args(args).output().expect("run controller")
}

#[test]
fn unknown_policies_and_missing_checkpoints_are_clear_errors() {
    let o = controller(&["serve", "--policy", "td3"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("use pid, basal or checkpoint:DIR"));
    let o = controller(&["serve", "--policy", "checkpoint:/nowhere"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("/nowhere") && e.contains("not a checkpoint folder"), "{e}");
    let o = controller(&["serve", "--config", "/nonexistent/run.toml"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("/nonexistent/run.toml"));
}

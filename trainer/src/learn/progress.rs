//! Progress of the training stages on stderr: a bar over a stage's epochs (drawn only on
//! a terminal) with one line per epoch printed through it so they do not tear the bar.

use crate::learn::td3bc::EpochLog;

/// A progress bar over a stage's epochs.
pub fn epoch_bar(stage: &str, epochs: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(epochs as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{prefix} {bar:30} epoch {pos}/{len}, ETA {eta}") {
        bar.set_style(style);
    }
    bar.set_prefix(stage.to_string());
    bar
}

/// Prints `line` above `bar` (or plainly when the bar is hidden) and advances the bar.
pub fn epoch_line(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
    bar.inc(1);
}

/// Prints one TD3+BC epoch's line (and advances the stage's bar).
pub fn log_epoch(stage: &str, epochs: usize) -> impl FnMut(&EpochLog) {
    let stage = stage.to_string();
    let bar = epoch_bar(&stage, epochs);
    move |l: &EpochLog| {
        let line = format!(
            "{stage} epoch {}/{epochs}: critic loss {:.5}, actor loss {:.4}, mean |Q| {:.3}, {:.1} s",
            l.epoch, l.critic_loss, l.actor_loss, l.mean_abs_q, l.wall_s
        );
        epoch_line(&bar, line);
        if l.epoch == epochs {
            bar.finish_and_clear();
        }
    }
}

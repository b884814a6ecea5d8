//! What the three binaries say on stderr, by level (`tracing`): progress and summaries at
//! `info` (shown by default), problems that the run survives at `warn` (prefixed
//! `warning:`), detail at `debug`. `-q` keeps warnings only, `-v` adds debug and `-vv`
//! trace; `RUST_LOG` (for example `RUST_LOG=warn` or `RUST_LOG=trainer=debug`), when set,
//! decides instead. Progress bars and the final `error:` line of a failed command are not
//! log events and always show. A library used without [`Verbosity::init`] (the Python
//! door) stays silent.

use std::fmt;

use clap::Args;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::EnvFilter;

/// The `-q` / `-v` flags every binary takes (global: before or after the subcommand).
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct Verbosity {
    /// Say only warnings and errors (RUST_LOG, when set, decides instead).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
    /// Say more: -v debug, -vv trace (RUST_LOG, when set, decides instead).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

impl Verbosity {
    /// The level the flags ask for.
    pub fn level(&self) -> Level {
        match (self.quiet, self.verbose) {
            (true, _) => Level::WARN,
            (false, 0) => Level::INFO,
            (false, 1) => Level::DEBUG,
            (false, _) => Level::TRACE,
        }
    }

    /// Installs the stderr logger for this process: `RUST_LOG`'s directives when it is set
    /// (a directive it cannot read is skipped), else the flags' level. A second call keeps
    /// the first logger.
    pub fn init(&self) {
        let filter = match std::env::var("RUST_LOG") {
            Ok(directives) if !directives.trim().is_empty() => EnvFilter::builder().parse_lossy(directives),
            _ => EnvFilter::new(self.level().as_str().to_ascii_lowercase()),
        };
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .event_format(Plain)
            .try_init();
    }
}

/// One line per event: the message as it was written, after `warning: ` / `error: ` /
/// `debug: ` / `trace: ` for the levels other than info (no time stamp, no module path).
struct Plain;

/// The prefix of an event at `level`.
fn prefix(level: Level) -> &'static str {
    match level {
        Level::ERROR => "error: ",
        Level::WARN => "warning: ",
        Level::INFO => "",
        Level::DEBUG => "debug: ",
        Level::TRACE => "trace: ",
    }
}

impl<S, N> FormatEvent<S, N> for Plain
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(&self, ctx: &FmtContext<'_, S, N>, mut writer: Writer<'_>, event: &Event<'_>) -> fmt::Result {
        writer.write_str(prefix(*event.metadata().level()))?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        verbosity: Verbosity,
    }

    #[test]
    fn the_flags_choose_the_level_and_quiet_excludes_verbose() {
        let level = |args: &[&str]| Cli::try_parse_from(args).map(|c| c.verbosity.level());
        assert_eq!(level(&["x"]).ok(), Some(Level::INFO));
        assert_eq!(level(&["x", "-q"]).ok(), Some(Level::WARN));
        assert_eq!(level(&["x", "-v"]).ok(), Some(Level::DEBUG));
        assert_eq!(level(&["x", "-vv"]).ok(), Some(Level::TRACE));
        assert!(level(&["x", "-q", "-v"]).is_err(), "-q and -v contradict each other");
        assert_eq!((prefix(Level::WARN), prefix(Level::INFO)), ("warning: ", ""));
    }
}

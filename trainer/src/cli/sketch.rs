//! `trainer sketch`: opens the sketch page on a dataset, a Nightscout import or the demo.

use std::path::PathBuf;

use anyhow::Result;

use crate::cli::args::SketchArgs;

pub fn sketch(a: SketchArgs) -> Result<()> {
    use std::io::Write;
    use trainer::sketch::{bind, serve_linked, write_demo, Access, LabelStore, Series, SliderLink};
    let (series, default_labels) = match (&a.data, &a.nightscout) {
        (Some(dir), _) => {
            let mut series = Series::from_dataset(dir, a.patient.as_deref())?;
            if let Some(c) = &a.checkpoint {
                series.suggest(dir, c)?;
            }
            (series, PathBuf::from("sketch-labels.csv"))
        }
        (None, Some(entries)) => {
            let import = trainer::data::nightscout::import(entries, a.treatments.as_deref(), a.units)?;
            let r = &import.report;
            tracing::info!(
                "sketch: imported {} readings ({}; {} duplicates, {} out of order, {} non-CGM entries skipped), {} treatments ({} duplicates, {} skipped) onto {} steps of 3 min, {} of them gaps",
                r.readings, r.units, r.duplicate_readings, r.out_of_order, r.skipped_entries, r.treatments,
                r.duplicate_treatments, r.skipped_treatments, import.len(), r.gap_steps
            );
            let name = a.patient.clone().unwrap_or_else(|| "me".into());
            let source = format!("{name} ({} steps from {})", import.len(), entries.display());
            (Series::from_import(&import, &name, source), PathBuf::from("sketch-labels.csv"))
        }
        (None, None) => {
            let dir = a.demo_dir.join("data");
            tracing::info!(
                "sketch: generating the demo, {} days of {} under the PID demonstrator, into {}",
                trainer::sketch::DEMO_SAMPLES / 480,
                trainer::sketch::DEMO_PATIENT,
                dir.display()
            );
            write_demo(&dir)?;
            (Series::from_dataset(&dir, None)?, a.demo_dir.join("labels.csv"))
        }
    };
    let slider = match &a.controller_config {
        None => None,
        Some(config) => {
            let (run, _) = sim_server::run_config::ServeConfig::load_with_catalog(Some(config))?;
            let max_lambda = match &a.checkpoint {
                Some(c) => controller::checkpoint::Checkpoint::load(c)?
                    .meta
                    .slider
                    .and_then(|s| s.safe_lambda_max)
                    .unwrap_or(0.0),
                None => 0.0,
            };
            tracing::info!(
                "sketch: the page's λ slider moves the controller of run '{}' (0 … {max_lambda})",
                run.run.name
            );
            Some(SliderLink { run: run.run.name, max_lambda })
        }
    };
    let labels_path = a.labels.unwrap_or(default_labels);
    let mut store = LabelStore::open(&labels_path, &series)?;
    let listener = bind(a.bind, a.port)?;
    let access = Access::new(listener.local_addr()?)?;
    println!(
        "sketch: open {} to label {}; {} labels so far, saved to {} as you draw (Ctrl+C stops)",
        access.url(),
        series.source,
        store.count(),
        labels_path.display()
    );
    if let Some(hint) = &series.train_hint {
        println!("sketch: then train the reward model: {}", hint.replace("LABELS", &labels_path.display().to_string()));
    }
    std::io::stdout().flush()?;
    if !a.bind.is_loopback() {
        tracing::warn!(
            "sketch: listening on {} over plain HTTP: the token in the address and every record travel in clear text, so anyone on the network path can read them and, with the token, change the labels; keep --bind on loopback and reach it through an SSH tunnel instead",
            a.bind
        );
    }
    serve_linked(listener, &access, &series, &mut store, slider)
}

//! The labels being drawn: one optional reward per sample of the series, kept in memory
//! and rewritten to the labels file (atomically) after every change.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::labels::{read_labels, write_labels, LabelRow};
use crate::sketch::series::Series;

/// The labels being drawn, one optional reward per sample, and the file they live in.
#[derive(Debug)]
pub struct LabelStore {
    path: PathBuf,
    values: Vec<Option<f32>>,
}

impl LabelStore {
    /// Opens `path` for `series`: an existing file is read back (and must belong to this
    /// patient and these samples); a missing one starts empty.
    pub fn open(path: &Path, series: &Series) -> anyhow::Result<Self> {
        let mut values = vec![None; series.len()];
        if path.exists() {
            let index: HashMap<(u32, u32), usize> =
                series.episode.iter().zip(&series.step).enumerate().map(|(i, (&e, &s))| ((e, s), i)).collect();
            for (row, l) in read_labels(path, false)?.into_iter().enumerate() {
                let line = row + 2;
                if l.patient != series.patient {
                    bail!(
                        "{}, line {line}: labels for patient '{}', but this is {}'s history; pass another --labels file",
                        path.display(),
                        l.patient,
                        series.patient
                    );
                }
                let i = index.get(&(l.episode, l.step)).copied().filter(|&i| l.time == series.utc(i));
                let Some(i) = i else {
                    bail!(
                        "{}, line {line}: episode {} step {} is not a sample of {}; the labels belong to another dataset or import; pass another --labels file",
                        path.display(),
                        l.episode,
                        l.step,
                        series.source
                    );
                };
                if series.cgm_mg_dl[i].is_none() {
                    bail!("{}, line {line}: a label in a CGM gap; labels need a glucose reading", path.display());
                }
                values[i] = Some(l.reward);
            }
        } else if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        Ok(Self { path: path.to_path_buf(), values })
    }

    /// Labelled samples.
    pub fn count(&self) -> usize {
        self.values.iter().filter(|v| v.is_some()).count()
    }

    /// The label of each sample.
    pub fn values(&self) -> &[Option<f32>] {
        &self.values
    }

    /// Sets samples `start…` (`None` erases); checks everything before changing anything.
    pub fn apply(&mut self, series: &Series, start: usize, values: &[Option<f32>]) -> Result<(), String> {
        let end = start.checked_add(values.len()).filter(|&e| e <= self.values.len()).ok_or_else(|| {
            format!(
                "samples {start}..{} are outside the history of {} samples",
                start + values.len(),
                self.values.len()
            )
        })?;
        for (k, v) in values.iter().enumerate() {
            if let Some(v) = v {
                if !v.is_finite() || !(-1.0..=1.0).contains(v) {
                    return Err(format!("sample {}: reward {v} is outside [-1, 1]", start + k));
                }
                if series.cgm_mg_dl[start + k].is_none() {
                    return Err(format!("sample {}: a CGM gap cannot be labelled", start + k));
                }
            }
        }
        self.values[start..end].copy_from_slice(values);
        Ok(())
    }

    /// Writes the labels file atomically: `patient,episode,step,reward` for datasets,
    /// `patient,episode,step,time,reward` (UTC) for imported records; unlabelled samples absent.
    pub fn save(&self, series: &Series) -> anyhow::Result<()> {
        let rows: Vec<LabelRow> = self
            .values
            .iter()
            .enumerate()
            .filter_map(|(i, v)| {
                v.map(|reward| LabelRow {
                    patient: series.patient.clone(),
                    episode: series.episode[i],
                    step: series.step[i],
                    time: series.utc(i),
                    reward,
                })
            })
            .collect();
        Ok(write_labels(&self.path, series.start_utc_ms.is_some(), &rows)?)
    }

    /// The labels file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

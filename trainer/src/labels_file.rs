//! The labels file: one row per labelled sample (`patient,episode,step,reward`), the
//! unlabelled samples absent. Written by `trainer label` (simulated feedback) and, later,
//! by the sketch tool; read back with every value checked, errors naming the file and line.

use std::path::Path;

use anyhow::{bail, Context};

use sim_server::dataset::write_atomically;

use crate::dataset::Transitions;
use crate::labelling::Labels;

/// One label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// Patient name.
    pub patient: String,
    /// Episode.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// Reward label in [−1, 1] (label noise may push simulated labels beyond).
    pub reward: f32,
}

/// Writes `labels` of `t` to `path` atomically.
pub fn write_labels(path: &Path, t: &Transitions, labels: &Labels) -> anyhow::Result<()> {
    let mut text = String::from("patient,episode,step,reward\n");
    for (&r, &v) in labels.rows.iter().zip(&labels.values) {
        text.push_str(&format!("{},{},{},{}\n", t.patient, t.episode[r], t.step[r], v));
    }
    Ok(write_atomically(path, text.as_bytes())?)
}

/// Reads a labels file; `allow_outside_unit` accepts values beyond [−1, 1] (simulated
/// label noise), otherwise they are an error.
pub fn read_labels(path: &Path, allow_outside_unit: bool) -> anyhow::Result<Vec<LabelRow>> {
    let mut rdr = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    let headers = rdr.headers().with_context(|| format!("reading the header of {}", path.display()))?.clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).with_context(|| {
            format!("{}: missing column '{name}'; a labels file has patient,episode,step,reward", path.display())
        })
    };
    let (cp, ce, cs, cr) = (col("patient")?, col("episode")?, col("step")?, col("reward")?);
    let mut out = Vec::new();
    for (i, record) in rdr.records().enumerate() {
        let record = record.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        let line = record.position().map_or(i as u64 + 2, |p| p.line());
        let field = |c: usize| record.get(c).unwrap_or("").trim();
        let int = |c: usize, what: &str| -> anyhow::Result<u32> {
            field(c).parse().with_context(|| {
                format!("{}, line {line}: {what} '{}' is not a whole number", path.display(), field(c))
            })
        };
        let reward: f32 = field(cr)
            .parse()
            .with_context(|| format!("{}, line {line}: reward '{}' is not a number", path.display(), field(cr)))?;
        if !reward.is_finite() || (!allow_outside_unit && !(-1.0..=1.0).contains(&reward)) {
            bail!("{}, line {line}: reward {reward} is outside [-1, 1]; labels must lie in [-1, 1]", path.display());
        }
        out.push(LabelRow {
            patient: field(cp).to_owned(),
            episode: int(ce, "episode")?,
            step: int(cs, "step")?,
            reward,
        });
    }
    if out.is_empty() {
        bail!("{}: no labels after the header", path.display());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut t = Transitions { patient: "adult#003".into(), ..Default::default() };
        t.episode = vec![0, 0, 1];
        t.step = vec![0, 1, 0];
        let labels = Labels { rows: vec![0, 2], values: vec![-1.0, 0.5] };
        let path = dir.path().join("labels.csv");
        write_labels(&path, &t, &labels).expect("write");
        let back = read_labels(&path, false).expect("read");
        assert_eq!(back[1], LabelRow { patient: "adult#003".into(), episode: 1, step: 0, reward: 0.5 });
        std::fs::write(&path, "patient,episode,step,reward\nadult#003,0,0,1.5\n").expect("write");
        let e = format!("{:#}", read_labels(&path, false).expect_err("outside"));
        assert!(e.contains("labels.csv, line 2") && e.contains("outside [-1, 1]"), "{e}");
        assert!(read_labels(&path, true).is_ok());
        std::fs::write(&path, "patient,episode,reward\nadult#003,0,1\n").expect("write");
        assert!(format!("{:#}", read_labels(&path, false).expect_err("column")).contains("missing column 'step'"));
    }
}

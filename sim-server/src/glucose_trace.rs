//! Reading a glucose trace from any CSV: a simulator dataset, a replay output or a
//! patient's own CGM export. The file and an optional column name come in; the readings
//! in mg/dL (blank cells skipped and counted) go out.

use std::path::Path;

use serde::Serialize;

use crate::error::{Result, SimError};

/// Column names tried, in order, when none is given.
pub const DEFAULT_COLUMNS: [&str; 8] =
    ["cgm_mg_dl", "CGM", "Gsub_mg_dL", "bg_mg_dl", "glucose_mg_dl", "glucose", "sgv", "Glucose Value (mg/dL)"];

/// Readings taken from one column.
#[derive(Debug, Clone, Serialize)]
pub struct GlucoseTrace {
    /// The column used.
    pub column: String,
    /// The readings, mg/dL.
    #[serde(skip)]
    pub values_mg_dl: Vec<f64>,
    /// Rows whose cell was blank.
    pub blank_rows: u64,
    /// Cells reading "Low"/"High" (CGM exports outside the sensor range), taken as 40/400.
    pub out_of_range_text_rows: u64,
}

/// Reads `column` (or the first of `DEFAULT_COLUMNS` present) of `path`.
pub fn read_glucose_trace(path: &Path, column: Option<&str>) -> Result<GlucoseTrace> {
    let file = std::fs::File::open(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
    let mut rdr = csv::ReaderBuilder::new().flexible(true).from_reader(file);
    let headers = rdr.headers().map_err(|e| crate::params::csv_error(path, &e))?.clone();
    let find = |name: &str| headers.iter().position(|h| h.trim() == name);
    let (col, name) = match column {
        Some(name) => (find(name), name.to_owned()),
        None => DEFAULT_COLUMNS
            .iter()
            .find_map(|n| find(n).map(|c| (Some(c), (*n).to_owned())))
            .unwrap_or((None, String::new())),
    };
    let col = col.ok_or_else(|| SimError::Csv {
        path: path.to_path_buf(),
        line: 1,
        message: format!(
            "no glucose column {}; the header has: {}. Pass --column NAME",
            if name.is_empty() { format!("(tried {})", DEFAULT_COLUMNS.join(", ")) } else { format!("'{name}'") },
            headers.iter().collect::<Vec<_>>().join(", ")
        ),
    })?;
    let mut trace = GlucoseTrace { column: name, values_mg_dl: Vec::new(), blank_rows: 0, out_of_range_text_rows: 0 };
    for record in rdr.records() {
        let record = record.map_err(|e| crate::params::csv_error(path, &e))?;
        let line = record.position().map_or(0, |p| p.line());
        let text = record.get(col).unwrap_or("").trim();
        let value = match text {
            "" => {
                trace.blank_rows += 1;
                continue;
            }
            "Low" | "LOW" => Some(40.0),
            "High" | "HIGH" => Some(400.0),
            _ => None,
        };
        if let Some(v) = value {
            trace.out_of_range_text_rows += 1;
            trace.values_mg_dl.push(v);
            continue;
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => trace.values_mg_dl.push(v),
            _ => {
                return Err(SimError::Csv {
                    path: path.to_path_buf(),
                    line,
                    message: format!("column '{}' holds '{text}', not a positive glucose value in mg/dL", trace.column),
                })
            }
        }
    }
    if trace.values_mg_dl.is_empty() {
        return Err(SimError::Csv {
            path: path.to_path_buf(),
            line: 1,
            message: format!("column '{}' holds no readings", trace.column),
        });
    }
    Ok(trace)
}

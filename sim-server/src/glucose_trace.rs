//! Reading a glucose trace from any CSV: a simulator dataset, a replay output or a
//! patient's own CGM export. The file and an optional column name come in; the readings
//! in mg/dL (blank cells skipped and counted) go out.

use std::path::Path;

use serde::Serialize;

use crate::csv_format::column_position;
use crate::error::{Result, SimError};

/// Column names tried, in order, when none is given.
pub const DEFAULT_COLUMNS: [&str; 8] =
    ["cgm_mg_dl", "CGM", "Gsub_mg_dL", "bg_mg_dl", "glucose_mg_dl", "glucose", "sgv", "Glucose Value (mg/dL)"];

/// A trace whose readings never exceed this is in mmol/L (33.3 mmol/L = 600 mg/dL, above
/// every CGM's range), not mg/dL, whose readings of a day never all stay this low.
const MMOL_HIGHEST: f64 = 35.0;
/// No glucose reading is higher, mg/dL (the highest a person has survived is about 2,700).
const MAX_GLUCOSE_MG_DL: f64 = 3000.0;
/// Readings needed before the units are judged (three hours of 5-minute readings).
const MMOL_MIN_READINGS: usize = 36;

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

/// The glucose column of `headers`: `column` where given, else the first of
/// [`DEFAULT_COLUMNS`] present; its position and name.
fn glucose_column(path: &Path, headers: &csv::StringRecord, column: Option<&str>) -> Result<(usize, String)> {
    let find = |name: &str| {
        column_position(headers, name).map_err(|message| SimError::Csv { path: path.to_path_buf(), line: 1, message })
    };
    let (col, name) = match column {
        Some(name) => (find(name)?, name.to_owned()),
        None => {
            let mut found = (None, String::new());
            for n in DEFAULT_COLUMNS {
                if let Some(c) = find(n)? {
                    found = (Some(c), n.to_owned());
                    break;
                }
            }
            found
        }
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
    Ok((col, name))
}

/// Reads `column` (or the first of `DEFAULT_COLUMNS` present) of `path`.
pub fn read_glucose_trace(path: &Path, column: Option<&str>) -> Result<GlucoseTrace> {
    let file = std::fs::File::open(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
    let mut rdr = csv::ReaderBuilder::new().flexible(true).from_reader(file);
    let headers = rdr.headers().map_err(|e| crate::params::csv_error(path, &e))?.clone();
    let (col, name) = glucose_column(path, &headers, column)?;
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
            Ok(v) if v.is_finite() && v > 0.0 && v <= MAX_GLUCOSE_MG_DL => trace.values_mg_dl.push(v),
            _ => {
                return Err(SimError::Csv {
                    path: path.to_path_buf(),
                    line,
                    message: format!(
                        "column '{}' holds '{text}', not a glucose value in mg/dL within its physical range (0, {MAX_GLUCOSE_MG_DL}]",
                        trace.column
                    ),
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
    let highest = trace.values_mg_dl.iter().copied().fold(0.0, f64::max);
    if trace.values_mg_dl.len() >= MMOL_MIN_READINGS && highest <= MMOL_HIGHEST {
        return Err(SimError::Csv {
            path: path.to_path_buf(),
            line: 1,
            message: format!(
                "column '{}' reads at most {highest} over {} readings: that is mmol/L, not mg/dL (a CGM reads 40-400 mg/dL); multiply by 18.016 or export in mg/dL",
                trace.column,
                trace.values_mg_dl.len()
            ),
        });
    }
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace_of(text: &str, column: Option<&str>) -> Result<GlucoseTrace> {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("cgm.csv");
        std::fs::write(&path, text).expect("write");
        read_glucose_trace(&path, column)
    }

    #[test]
    fn readings_come_from_the_first_known_column() {
        let t = trace_of("time,sgv,CGM\n0,,110\n1,Low,120\n2,130,125\n", None).expect("trace");
        assert_eq!(
            (t.column.as_str(), t.values_mg_dl, t.blank_rows, t.out_of_range_text_rows),
            ("CGM", vec![110.0, 120.0, 125.0], 0, 0)
        );
        let t = trace_of("time,sgv\n0,\n1,Low\n2,130\n", Some("sgv")).expect("trace");
        assert_eq!((t.values_mg_dl, t.blank_rows, t.out_of_range_text_rows), (vec![40.0, 130.0], 1, 1));
    }

    #[test]
    fn a_trace_in_mmol_or_with_a_repeated_column_is_refused() {
        let mmol: String = std::iter::once("glucose\n".to_owned())
            .chain((0..40).map(|i| format!("{}\n", 5.0 + 0.1 * f64::from(i))))
            .collect();
        let e = trace_of(&mmol, None).expect_err("mmol").to_string();
        assert!(e.contains("cgm.csv") && e.contains("mmol/L") && e.contains("18.016"), "{e}");
        assert!(trace_of(&mmol[..40], None).is_ok(), "too few readings to judge the units");
        let e = trace_of("CGM,x,CGM\n100,1,100\n", None).expect_err("twice").to_string();
        assert!(e.contains("'CGM' appears twice"), "{e}");
        let e = trace_of("CGM\n-3\n", None).expect_err("negative").to_string();
        assert!(e.contains("line 2") && e.contains("not a glucose value"), "{e}");
        let e = trace_of("CGM\n120\n40000\n", None).expect_err("above any glucose").to_string();
        assert!(e.contains("line 3") && e.contains("physical range"), "{e}");
    }
}

//! Replay of a per-minute input script on the bare patient model (no sensor, pump or
//! controller), the path the fidelity contract is checked on. A CSV with the columns
//! `minute,CHO_input_g,insulin_U_per_min` comes in; one row per minute with the 13 states
//! and Gsub goes out.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use crate::csv_format::{push_f64, required_column};
use crate::error::{Result, SimError};
use crate::params::{PatientParams, N_STATES};
use crate::patient::{Integrator, PatientModel, STATE_NAMES};

/// One minute of inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinuteInput {
    /// Minute index (0, 1, 2, …).
    pub minute: u64,
    /// Carbohydrate announced in this minute, g.
    pub cho_input_g: f64,
    /// Insulin delivered in this minute, U/min.
    pub insulin_u_per_min: f64,
}

/// One minute of output: the state after the minute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinuteRecord {
    /// Minute index of the step start.
    pub minute: u64,
    /// The 13 states after the step.
    pub state: [f64; N_STATES],
    /// Gsub after the step, mg/dL.
    pub gsub_mg_dl: f64,
}

/// Reads an input script. Extra columns are ignored; minutes must be 0, 1, 2, … in order.
pub fn read_inputs(path: &Path) -> Result<Vec<MinuteInput>> {
    let file = std::fs::File::open(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
    parse_inputs(path, file)
}

/// A minute's carbohydrate, g: no meal is larger.
const MAX_CARBS_G_PER_MIN: f64 = 1000.0;
/// An insulin rate, U/min: a whole bolus's range in one minute.
const MAX_INSULIN_U_PER_MIN: f64 = 100.0;

/// Parses an input script from any reader; `path` names it in errors.
pub fn parse_inputs<R: std::io::Read>(path: &Path, reader: R) -> Result<Vec<MinuteInput>> {
    let mut rdr = csv::ReaderBuilder::new().from_reader(reader);
    let headers = rdr.headers().map_err(|e| crate::params::csv_error(path, &e))?.clone();
    let col = |name: &str| {
        required_column(path, &headers, name, "the header must contain minute,CHO_input_g,insulin_U_per_min")
    };
    let (c_min, c_cho, c_ins) = (col("minute")?, col("CHO_input_g")?, col("insulin_U_per_min")?);
    let mut inputs = Vec::new();
    for record in rdr.records() {
        let record = record.map_err(|e| crate::params::csv_error(path, &e))?;
        let line = record.position().map_or(0, |p| p.line());
        let bad = |message: String| SimError::Csv { path: path.to_path_buf(), line, message };
        // `high`: the physical bound of the column (a minute's carbohydrate, an insulin rate)
        let number = |c: usize, name: &str, high: f64| -> Result<f64> {
            let text = record.get(c).unwrap_or("").trim();
            let v: f64 = text.parse().map_err(|_| bad(format!("{name} = '{text}' is not a number")))?;
            if !v.is_finite() || v < 0.0 {
                return Err(bad(format!("{name} = {text}: inputs must be finite and >= 0")));
            }
            if v > high {
                return Err(bad(format!("{name} = {text}: above its physical range [0, {high}]; fix the script")));
            }
            Ok(v)
        };
        let minute = number(c_min, "minute", f64::MAX)?;
        let expected = inputs.len() as u64;
        if minute.fract() != 0.0 || minute as u64 != expected {
            return Err(bad(format!(
                "minute = {minute}, expected {expected}: rows must be consecutive minutes from 0"
            )));
        }
        inputs.push(MinuteInput {
            minute: expected,
            cho_input_g: number(c_cho, "CHO_input_g", MAX_CARBS_G_PER_MIN)?,
            insulin_u_per_min: number(c_ins, "insulin_U_per_min", MAX_INSULIN_U_PER_MIN)?,
        });
    }
    if inputs.is_empty() {
        return Err(SimError::Csv {
            path: path.to_path_buf(),
            line: 1,
            message: "no input rows after the header".into(),
        });
    }
    Ok(inputs)
}

/// Runs the bare model from its initial state over `inputs`.
pub fn replay(params: Arc<PatientParams>, integrator: Integrator, inputs: &[MinuteInput]) -> Result<Vec<MinuteRecord>> {
    let mut model = PatientModel::new(params, integrator);
    inputs
        .iter()
        .map(|input| {
            model.step_minute(input.cho_input_g, input.insulin_u_per_min)?;
            Ok(MinuteRecord { minute: input.minute, state: *model.state(), gsub_mg_dl: model.gsub_mg_dl() })
        })
        .collect()
}

/// Writes records as CSV: `minute`, the 13 state columns, `Gsub_mg_dL`.
pub fn write_records<W: Write>(out: &mut W, records: &[MinuteRecord]) -> std::io::Result<()> {
    let mut line = String::with_capacity(512);
    line.push_str("minute,");
    line.push_str(&STATE_NAMES.join(","));
    line.push_str(",Gsub_mg_dL\n");
    out.write_all(line.as_bytes())?;
    for r in records {
        line.clear();
        line.push_str(&r.minute.to_string());
        for x in r.state {
            line.push(',');
            push_f64(&mut line, x);
        }
        line.push(',');
        push_f64(&mut line, r.gsub_mg_dl);
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<MinuteInput>> {
        parse_inputs(Path::new("inputs.csv"), text.as_bytes())
    }

    #[test]
    fn parses_and_ignores_extra_columns() {
        let v = parse("minute,t_end,CHO_input_g,insulin_U_per_min\n0,1,5,0.02\n1,2,0,0.02\n").expect("ok");
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].cho_input_g, 5.0);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,0,0.02\n1,0\n").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("truncated"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,0,NaN\n").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("finite"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,-1,0.02\n").unwrap_err().to_string();
        assert!(e.contains(">= 0"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,0,0.02\n1,0,250\n").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("insulin_U_per_min = 250") && e.contains("physical range"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,5000,0.02\n").unwrap_err().to_string();
        assert!(e.contains("CHO_input_g = 5000") && e.contains("physical range"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n0,0,0.02\n2,0,0.02\n").unwrap_err().to_string();
        assert!(e.contains("expected 1"), "{e}");
        let e = parse("minute,carbs\n0,0\n").unwrap_err().to_string();
        assert!(e.contains("missing column 'CHO_input_g'"), "{e}");
        let e = parse("minute,CHO_input_g,insulin_U_per_min\n").unwrap_err().to_string();
        assert!(e.contains("no input rows"), "{e}");
    }
}

//! Number formatting shared by every CSV this crate writes: shortest round-trip decimals
//! (what Python's `repr` prints), so files are exact, compact and byte-stable; and the
//! column lookup every CSV reader of the project shares, which refuses a repeated column
//! instead of silently reading its first copy.

use std::path::Path;

use crate::error::{Result, SimError};

/// The position of column `name` in `headers` (names compared trimmed): `Ok(None)` when
/// absent; an error message naming the column when the header holds it more than once.
pub fn column_position(headers: &csv::StringRecord, name: &str) -> std::result::Result<Option<usize>, String> {
    let mut found = headers.iter().enumerate().filter(|(_, h)| h.trim() == name).map(|(i, _)| i);
    let first = found.next();
    match found.next() {
        Some(second) => Err(format!(
            "column '{name}' appears twice in the header (fields {} and {}): keep one",
            first.map_or(0, |f| f + 1),
            second + 1
        )),
        None => Ok(first),
    }
}

/// The position of column `name`, which a `kind` file needs: a missing or repeated column
/// is an error at line 1 of `path` that lists what the header holds.
pub fn required_column(path: &Path, headers: &csv::StringRecord, name: &str, kind: &str) -> Result<usize> {
    let bad = |message: String| SimError::Csv { path: path.to_path_buf(), line: 1, message };
    column_position(headers, name).map_err(bad)?.ok_or_else(|| {
        bad(format!(
            "missing column '{name}'; {kind} (the header has: {})",
            headers.iter().collect::<Vec<_>>().join(",")
        ))
    })
}

/// Appends `value` as the shortest decimal that parses back to the same `f64`.
pub fn push_f64(out: &mut String, value: f64) {
    if value.is_finite() {
        let mut buf = ryu::Buffer::new();
        out.push_str(buf.format_finite(value));
    } else if value.is_nan() {
        out.push_str("NaN");
    } else if value > 0.0 {
        out.push_str("inf");
    } else {
        out.push_str("-inf");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_found_by_name_once() {
        let h = csv::StringRecord::from(vec!["minute", " carbs_g", "x"]);
        assert_eq!(column_position(&h, "carbs_g"), Ok(Some(1)));
        assert_eq!(column_position(&h, "y"), Ok(None));
        let twice = csv::StringRecord::from(vec!["minute", "carbs_g", "minute"]);
        let e = column_position(&twice, "minute").expect_err("twice");
        assert!(e.contains("'minute' appears twice") && e.contains("fields 1 and 3"), "{e}");
        let e = required_column(Path::new("m.csv"), &h, "grams", "a meal script needs minute,carbs_g")
            .expect_err("missing")
            .to_string();
        assert!(e.contains("m.csv") && e.contains("missing column 'grams'") && e.contains("minute, carbs_g,x"), "{e}");
    }

    #[test]
    fn round_trips() {
        for v in [0.0, 1.0, 273.07644, 7.622943872645312e-13, -0.1, 1e300, 0.023755205833326954] {
            let mut s = String::new();
            push_f64(&mut s, v);
            assert_eq!(s.parse::<f64>().ok(), Some(v), "{s}");
        }
        let mut s = String::new();
        push_f64(&mut s, f64::NAN);
        assert_eq!(s, "NaN");
    }
}

//! Number formatting shared by every CSV this crate writes: shortest round-trip decimals
//! (what Python's `repr` prints), so files are exact, compact and byte-stable.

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

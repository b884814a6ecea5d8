//! The insulin pump of simglucose (PORTING.md §8): quantisation in pmol/min (simglucose's
//! unit quirk, effectively no rounding) and clipping to the pump's limits in U/min.

use crate::params::PumpParams;

/// An insulin pump.
#[derive(Debug, Clone)]
pub struct Pump {
    params: PumpParams,
}

impl Pump {
    /// A pump with the given parameters.
    pub fn new(params: PumpParams) -> Self {
        Self { params }
    }

    /// The basal rate the pump delivers for a commanded rate, U/min.
    pub fn basal_u_per_min(&self, commanded_u_per_min: f64) -> f64 {
        let p = &self.params;
        quantise(commanded_u_per_min, p.inc_basal_pmol_per_min).min(p.max_basal_u_per_min).max(p.min_basal_u_per_min)
    }

    /// The bolus rate the pump delivers for a commanded rate, U/min.
    pub fn bolus_u_per_min(&self, commanded_u_per_min: f64) -> f64 {
        let p = &self.params;
        quantise(commanded_u_per_min, p.inc_bolus_pmol_per_min).min(p.max_bolus_u_per_min).max(p.min_bolus_u_per_min)
    }

    /// The pump's largest basal rate, U/min.
    pub fn max_basal_u_per_min(&self) -> f64 {
        self.params.max_basal_u_per_min
    }
}

/// `np.round(a·6000/inc)·inc/6000` with numpy's round-half-to-even; an increment of 0 (a
/// pump with `quantise = false`) keeps the rate.
fn quantise(u_per_min: f64, inc_pmol_per_min: f64) -> f64 {
    if inc_pmol_per_min <= 0.0 {
        return u_per_min;
    }
    let v = u_per_min * 6000.0;
    let v = (v / inc_pmol_per_min).round_ties_even() * inc_pmol_per_min;
    v / 6000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;

    #[test]
    fn insulet_limits_and_quantum() {
        let pump = Pump::new(Catalog::embedded().pump("Insulet").expect("insulet"));
        assert_eq!(pump.basal_u_per_min(-1.0), 0.0);
        assert_eq!(pump.basal_u_per_min(45.0), 30.0);
        let q = 0.05 / 6000.0;
        let got = pump.basal_u_per_min(0.02);
        assert!((got - 0.02).abs() <= q / 2.0 + 1e-18);
        // half-way values round to even multiples of the quantum (numpy's np.round)
        assert_eq!(quantise(2.5, 6000.0), 2.0);
        assert_eq!(quantise(3.5, 6000.0), 4.0);
        assert_eq!(pump.bolus_u_per_min(31.0), 30.0);
        // without quantisation the rate is kept, the limits still hold
        let mut exact = Catalog::embedded().pump("Insulet").expect("insulet");
        (exact.inc_basal_pmol_per_min, exact.inc_bolus_pmol_per_min) = (0.0, 0.0);
        let exact = Pump::new(exact);
        assert_eq!(exact.basal_u_per_min(0.023755205833326954), 0.023755205833326954);
        assert_eq!(exact.bolus_u_per_min(31.0), 30.0);
    }
}

//! Safety limits on every dose: finite and within [0, the patient's maximum basal]. A dose
//! that fails is replaced by the patient's scheduled basal and counted; the controller
//! fails safe.

/// Per-slot limits.
#[derive(Debug, Clone)]
pub struct SafetyLimits {
    scheduled_u_per_min: Vec<f64>,
    max_u_per_min: Vec<f64>,
    /// Doses replaced so far.
    pub replaced: u64,
}

impl SafetyLimits {
    /// Limits for slots with these scheduled basals and maxima, U/min.
    pub fn new(scheduled_u_per_min: Vec<f64>, max_u_per_min: Vec<f64>) -> Self {
        assert_eq!(scheduled_u_per_min.len(), max_u_per_min.len());
        Self { scheduled_u_per_min, max_u_per_min, replaced: 0 }
    }

    /// Replaces every unsafe dose in place; returns how many were replaced.
    pub fn apply(&mut self, doses: &mut [f64]) -> usize {
        let mut n = 0;
        for ((d, &basal), &max) in doses.iter_mut().zip(&self.scheduled_u_per_min).zip(&self.max_u_per_min) {
            if !(d.is_finite() && (0.0..=max).contains(d)) {
                *d = basal;
                n += 1;
            }
        }
        self.replaced += n as u64;
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsafe_doses_become_the_scheduled_basal() {
        let mut s = SafetyLimits::new(vec![0.02; 5], vec![0.18; 5]);
        let mut d = [0.05, f64::NAN, -0.01, 0.5, f64::INFINITY];
        assert_eq!(s.apply(&mut d), 4);
        assert_eq!(d, [0.05, 0.02, 0.02, 0.02, 0.02]);
        assert_eq!(s.replaced, 4);
    }
}

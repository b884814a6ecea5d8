//! The CGM sensor of simglucose (PORTING.md §7): Johnson SU noise from a 15-minute AR(1)
//! process (PACF 0.7) interpolated by a not-a-knot cubic spline onto the sensor's sample
//! grid in 150-minute chunks, added to Gsub and clipped to the sensor's range. A reading
//! comes out once per sample; the noise is seeded per episode.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::params::SensorParams;

/// Minutes between the knots of the noise process.
const KNOT_SPACING_MIN: f64 = 15.0;
/// Knots per chunk, including the one carried over from the previous chunk.
const KNOTS: usize = 11;
/// Minutes covered by one chunk.
const CHUNK_MIN: f64 = 150.0;

/// The noise generator: one value per sensor sample.
#[derive(Debug, Clone)]
pub struct CgmNoise {
    params: SensorParams,
    rng: ChaCha8Rng,
    /// Spline weights: sample i of a chunk = Σ_j weights[i][j] · knot_j.
    weights: Vec<[f64; KNOTS]>,
    chunk: Vec<f64>,
    next: usize,
    last_eps: f64,
    last_e: f64,
}

impl CgmNoise {
    /// A generator drawing from `rng`.
    pub fn new(params: SensorParams, mut rng: ChaCha8Rng) -> Self {
        let e0: f64 = rng.sample(StandardNormal);
        let last_eps = johnson_su(&params, e0);
        let weights = spline_weights(params.sample_time_min);
        Self { params, rng, weights, chunk: Vec::new(), next: 0, last_eps, last_e: e0 }
    }

    /// The next noise value, mg/dL.
    pub fn next_value(&mut self) -> f64 {
        if self.next == self.chunk.len() {
            self.refill();
        }
        let v = self.chunk[self.next];
        self.next += 1;
        v
    }

    fn refill(&mut self) {
        let mut knots = [0.0; KNOTS];
        knots[0] = self.last_eps;
        for k in knots.iter_mut().skip(1) {
            let z: f64 = self.rng.sample(StandardNormal);
            // simglucose: e_k = PACF·(e_{k−1} + randn): the factor applies to the sum.
            self.last_e = self.params.pacf * (self.last_e + z);
            *k = johnson_su(&self.params, self.last_e);
        }
        self.last_eps = knots[KNOTS - 1];
        self.chunk = self.weights.iter().map(|w| w.iter().zip(&knots).map(|(a, b)| a * b).sum()).collect();
        self.next = 0;
    }
}

fn johnson_su(p: &SensorParams, e: f64) -> f64 {
    p.xi + p.lambda * ((e - p.gamma) / p.delta).sinh()
}

/// Weights of the not-a-knot cubic spline through knots at 0, 15, …, 150 min, evaluated at
/// st, 2st, …, floor(150/st)·st (the first point, t = 0, is dropped as simglucose does).
fn spline_weights(sample_time_min: f64) -> Vec<[f64; KNOTS]> {
    let n_samples = (CHUNK_MIN / sample_time_min).floor() as usize;
    let times: Vec<f64> = (1..=n_samples).map(|i| i as f64 * sample_time_min).collect();
    let mut weights = vec![[0.0; KNOTS]; n_samples];
    for j in 0..KNOTS {
        let mut unit = [0.0; KNOTS];
        unit[j] = 1.0;
        let slopes = not_a_knot_slopes(&unit);
        for (i, &t) in times.iter().enumerate() {
            weights[i][j] = hermite(&unit, &slopes, t);
        }
    }
    weights
}

/// First derivatives at the knots of the not-a-knot spline (scipy's CubicSpline system).
fn not_a_knot_slopes(y: &[f64; KNOTS]) -> [f64; KNOTS] {
    let h = KNOT_SPACING_MIN;
    let n = KNOTS;
    let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut rhs = nalgebra::DVector::<f64>::zeros(n);
    let slope = |i: usize| (y[i + 1] - y[i]) / h;
    for i in 1..n - 1 {
        a[(i, i - 1)] = h;
        a[(i, i)] = 4.0 * h;
        a[(i, i + 1)] = h;
        rhs[i] = 3.0 * (h * slope(i - 1) + h * slope(i));
    }
    // Not-a-knot: the third derivative is continuous at the second and last-but-one knots.
    let d = 2.0 * h;
    a[(0, 0)] = h;
    a[(0, 1)] = d;
    rhs[0] = ((h + 2.0 * d) * h * slope(0) + h * h * slope(1)) / d;
    a[(n - 1, n - 2)] = d;
    a[(n - 1, n - 1)] = h;
    rhs[n - 1] = (h * h * slope(n - 3) + (2.0 * d + h) * h * slope(n - 2)) / d;
    let s = a.lu().solve(&rhs).expect("the not-a-knot system is non-singular");
    let mut out = [0.0; KNOTS];
    out.copy_from_slice(s.as_slice());
    out
}

fn hermite(y: &[f64; KNOTS], s: &[f64; KNOTS], t: f64) -> f64 {
    let h = KNOT_SPACING_MIN;
    let i = ((t / h).floor() as usize).min(KNOTS - 2);
    let u = (t - i as f64 * h) / h;
    let (h00, h10, h01, h11) = (
        2.0 * u * u * u - 3.0 * u * u + 1.0,
        u * u * u - 2.0 * u * u + u,
        -2.0 * u * u * u + 3.0 * u * u,
        u * u * u - u * u,
    );
    h00 * y[i] + h10 * h * s[i] + h01 * y[i + 1] + h11 * h * s[i + 1]
}

/// A CGM: noise (or none) added to Gsub, minus any artefact, clipped to the sensor range.
#[derive(Debug, Clone)]
pub struct CgmSensor {
    params: SensorParams,
    noise: Option<CgmNoise>,
}

impl CgmSensor {
    /// A sensor; `rng` is `None` for a noise-free sensor.
    pub fn new(params: SensorParams, rng: Option<ChaCha8Rng>) -> Self {
        let noise = rng.map(|r| CgmNoise::new(params.clone(), r));
        Self { params, noise }
    }

    /// Sample time, minutes.
    pub fn sample_time_min(&self) -> f64 {
        self.params.sample_time_min
    }

    /// One reading of true glucose `gsub_mg_dl`, lowered by `artefact_mg_dl`, mg/dL.
    pub fn measure(&mut self, gsub_mg_dl: f64, artefact_mg_dl: f64) -> f64 {
        let noise = self.noise.as_mut().map_or(0.0, CgmNoise::next_value);
        (gsub_mg_dl + noise - artefact_mg_dl).clamp(self.params.min_mg_dl, self.params.max_mg_dl)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;
    use rand::SeedableRng;

    #[test]
    fn spline_reproduces_a_cubic_exactly() {
        // Not-a-knot splines are exact for cubic polynomials.
        let f = |t: f64| 0.001 * t * t * t - 0.2 * t * t + 3.0 * t - 7.0;
        let mut y = [0.0; KNOTS];
        for (j, v) in y.iter_mut().enumerate() {
            *v = f(j as f64 * KNOT_SPACING_MIN);
        }
        let w = spline_weights(3.0);
        assert_eq!(w.len(), 50);
        for (i, row) in w.iter().enumerate() {
            let t = (i + 1) as f64 * 3.0;
            let v: f64 = row.iter().zip(&y).map(|(a, b)| a * b).sum();
            assert!((v - f(t)).abs() < 1e-9 * (1.0 + f(t).abs()), "t={t}: {v} vs {}", f(t));
        }
    }

    #[test]
    fn dexcom_noise_has_simglucose_statistics() {
        // simglucose 0.2.11's own CGMNoise (Dexcom, seeds 0–19, 5,000 samples each,
        // measured here): mean 0.50 mg/dL, sd 11.38 mg/dL, lag-1 autocorrelation 0.983.
        // (PORTING.md §7 quotes sd ≈ 9 and mean ≈ −1; the long run above does not agree.)
        // Theory for this process: mean = xi + λ·sinh(−γ/δ)·e^{σ²/(2δ²)} ≈ 0.72 mg/dL.
        let params = Catalog::embedded().sensor("Dexcom").expect("dexcom");
        let mut noise = CgmNoise::new(params, ChaCha8Rng::seed_from_u64(1));
        let v: Vec<f64> = (0..200_000).map(|_| noise.next_value()).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        let lag1 = v.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / (v.len() - 1) as f64 / (sd * sd);
        assert!((-0.3..1.7).contains(&mean), "mean {mean}");
        assert!((10.0..12.8).contains(&sd), "sd {sd}");
        assert!(lag1 > 0.97, "lag-1 autocorrelation {lag1}");
    }

    #[test]
    fn readings_are_clipped() {
        let params = Catalog::embedded().sensor("Dexcom").expect("dexcom");
        let mut s = CgmSensor::new(params, None);
        assert_eq!(s.measure(20.0, 0.0), 39.0);
        assert_eq!(s.measure(900.0, 0.0), 600.0);
        assert_eq!(s.measure(120.0, 25.0), 95.0);
    }
}

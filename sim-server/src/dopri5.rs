//! scipy's DOPRI5 (Hairer's `dopri5`, C port in `scipy/integrate/src/dop.c`) with the
//! settings simglucose uses, written in the same operation order so the numbers agree to
//! the last bits that `tanh` allows (PORTING.md §4b). One call integrates from `x` to
//! `xend` as a fresh run: the initial step is re-estimated (HINIT) every call.

use crate::params::N_STATES;

/// A 13-state vector.
pub type State = [f64; N_STATES];

/// Solver settings; `Default` is scipy's default as simglucose runs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dopri5Settings {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Maximum number of steps per call.
    pub nmax: u32,
    /// Safety factor of the step-size control.
    pub safe: f64,
    /// Lower bound of the step-size ratio hnew/h.
    pub fac1: f64,
    /// Upper bound of the step-size ratio hnew/h.
    pub fac2: f64,
    /// Lund stabilisation exponent (scipy passes 0, which dop.c maps to 0.04).
    pub beta: f64,
}

impl Default for Dopri5Settings {
    fn default() -> Self {
        Self { rtol: 1e-6, atol: 1e-12, nmax: 500, safe: 0.9, fac1: 0.2, fac2: 10.0, beta: 0.04 }
    }
}

/// Why an integration call failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dopri5Failure {
    /// More than `nmax` steps were needed (dop.c idid = −2).
    TooManySteps,
    /// The step size became too small (dop.c idid = −3).
    StepTooSmall,
}

/// Counters of one call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Dopri5Stats {
    /// Right-hand-side evaluations.
    pub evaluations: u32,
    /// Accepted steps.
    pub accepted: u32,
    /// Rejected steps.
    pub rejected: u32,
}

const UROUND: f64 = 2.220446049250313e-16;
const A21: f64 = 0.2;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// Integrates the autonomous system `rhs(y, dy)` from `x` to `xend` (> `x`), replacing `y`.
pub fn integrate<F>(
    settings: &Dopri5Settings,
    mut rhs: F,
    y: &mut State,
    x: f64,
    xend: f64,
) -> Result<Dopri5Stats, Dopri5Failure>
where
    F: FnMut(&State, &mut State),
{
    let s = settings;
    let n = N_STATES as f64;
    let hmax = xend - x;
    let expo1 = 0.2 - s.beta * 0.75;
    let facc1 = 1.0 / s.fac1;
    let facc2 = 1.0 / s.fac2;
    let mut stats = Dopri5Stats::default();
    let mut eval = |y: &State, dy: &mut State, stats: &mut Dopri5Stats| {
        stats.evaluations += 1;
        rhs(y, dy);
    };

    let mut k1 = [0.0; N_STATES];
    let mut k2 = [0.0; N_STATES];
    let mut k3 = [0.0; N_STATES];
    let mut k4 = [0.0; N_STATES];
    let mut k5 = [0.0; N_STATES];
    let mut k6 = [0.0; N_STATES];
    let mut yy1 = [0.0; N_STATES];
    let mut ysti = [0.0; N_STATES];
    eval(y, &mut k1, &mut stats);

    // HINIT (iord = 5): dop.c's initial step guess.
    let mut h = {
        let (mut dnf, mut dny) = (0.0, 0.0);
        for i in 0..N_STATES {
            let sk = s.atol + s.rtol * y[i].abs();
            let sqr = k1[i] / sk;
            dnf += sqr * sqr;
            let sqr = y[i] / sk;
            dny += sqr * sqr;
        }
        let mut h = if dnf <= 1.0e-10 || dny <= 1.0e-10 { 1.0e-6 } else { (dny / dnf).sqrt() * 0.01 };
        h = h.min(hmax);
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * k1[i];
        }
        eval(&yy1, &mut k2, &mut stats);
        let mut der2 = 0.0;
        for i in 0..N_STATES {
            let sk = s.atol + s.rtol * y[i].abs();
            let sqr = (k2[i] - k1[i]) / sk;
            der2 += sqr * sqr;
        }
        der2 = der2.sqrt() / h;
        let der12 = der2.abs().max(dnf.sqrt());
        let h1 = if der12 <= 1.0e-15 { (h.abs() * 1.0e-3).max(1.0e-6) } else { (0.01 / der12).powf(1.0 / 5.0) };
        (100.0 * h.abs()).min(h1.min(hmax))
    };

    let mut x = x;
    let mut facold: f64 = 1.0e-4;
    let mut reject = false;
    let mut last = false;
    let mut nstep = 0u32;
    loop {
        if nstep > s.nmax {
            return Err(Dopri5Failure::TooManySteps);
        }
        if 0.1 * h.abs() <= x.abs() * UROUND {
            return Err(Dopri5Failure::StepTooSmall);
        }
        if x + 1.01 * h - xend > 0.0 {
            h = xend - x;
            last = true;
        }
        nstep += 1;
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * A21 * k1[i];
        }
        eval(&yy1, &mut k2, &mut stats);
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]);
        }
        eval(&yy1, &mut k3, &mut stats);
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        }
        eval(&yy1, &mut k4, &mut stats);
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        }
        eval(&yy1, &mut k5, &mut stats);
        for i in 0..N_STATES {
            ysti[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        }
        eval(&ysti, &mut k6, &mut stats);
        for i in 0..N_STATES {
            yy1[i] = y[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]);
        }
        // k2 now holds k7 = f(y1) (first same as last).
        eval(&yy1, &mut k2, &mut stats);
        let mut err = 0.0;
        for i in 0..N_STATES {
            let e = (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k2[i]) * h;
            let sk = s.atol + s.rtol * y[i].abs().max(yy1[i].abs());
            let sqr = e / sk;
            err += sqr * sqr;
        }
        err = (err / n).sqrt();
        let fac11 = err.powf(expo1);
        // Lund stabilisation, then fac1 <= hnew/h <= fac2.
        let fac = fac11 / facold.powf(s.beta);
        let fac = facc2.max(facc1.min(fac / s.safe));
        let mut hnew = h / fac;
        if err <= 1.0 {
            facold = err.max(1.0e-4);
            stats.accepted += 1;
            k1 = k2;
            *y = yy1;
            x += h;
            if last {
                return Ok(stats);
            }
            if hnew.abs() > hmax {
                hnew = hmax;
            }
            if reject {
                hnew = hnew.abs().min(h.abs());
            }
            reject = false;
        } else {
            hnew = h / facc1.min(fac11 / s.safe);
            reject = true;
            if stats.accepted >= 1 {
                stats.rejected += 1;
            }
            last = false;
        }
        h = hnew;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_decay_meets_tolerance() {
        // dy/dt = -k y for every component; exact solution y0·e^{-k}.
        let mut y = [1.0; N_STATES];
        let rhs = |y: &State, dy: &mut State| {
            for i in 0..N_STATES {
                dy[i] = -(i as f64 + 1.0) * 0.1 * y[i];
            }
        };
        let stats = integrate(&Dopri5Settings::default(), rhs, &mut y, 0.0, 1.0).expect("ok");
        for (i, yi) in y.iter().enumerate() {
            let exact = (-(i as f64 + 1.0) * 0.1).exp();
            assert!((yi - exact).abs() < 1e-6 * exact, "{i}: {yi} vs {exact}");
        }
        assert!(stats.accepted >= 1);
        assert_eq!(stats.evaluations, 2 + 6 * (stats.accepted + stats.rejected));
    }

    #[test]
    fn too_many_steps_is_reported() {
        let settings = Dopri5Settings { nmax: 2, ..Default::default() };
        let mut y = [1.0; N_STATES];
        let rhs = |y: &State, dy: &mut State| {
            for i in 0..N_STATES {
                dy[i] = (50.0 * y[i]).sin() * 100.0;
            }
        };
        assert_eq!(integrate(&settings, rhs, &mut y, 0.0, 1.0), Err(Dopri5Failure::TooManySteps));
    }
}

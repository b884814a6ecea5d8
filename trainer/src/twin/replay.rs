//! The records replayed on a candidate twin: the basal, boluses and carbohydrate a dataset
//! records, given to the patient model step by step, and the simulated glucose compared
//! with the recorded CGM. Each episode (a stretch between gaps) is cut into windows of
//! `window_steps`; the replay runs through an episode without a break, and at each window's
//! start re-anchors the model's glucose to the recorded CGM (the plasma, tissue and
//! subcutaneous glucose scaled together), so one window's error does not carry into the
//! next and the days can be weighed and resampled one by one.

use std::ops::Range;
use std::sync::Arc;

use rayon::prelude::*;
use sim_server::risk::kovatchev_f;
use sim_server::{Integrator, PatientModel, PatientParams};

use crate::data::Transitions;

/// The sensor's reporting range, mg/dL: a replayed glucose is read as the CGM would.
const SENSOR_RANGE_MG_DL: (f64, f64) = (39.0, 400.0);

/// What a replay needs of the records, row by row.
#[derive(Debug, Clone)]
pub struct Replay {
    basal_u_per_min: Vec<f64>,
    bolus_u: Vec<f64>,
    carbs_g: Vec<f64>,
    cgm_before: Vec<f64>,
    cgm_after: Vec<f64>,
    /// The windows, in time order, with the episode each belongs to.
    windows: Vec<(usize, Range<usize>)>,
    /// Row ranges of the episodes.
    episodes: Vec<Range<usize>>,
}

/// One window's squared error.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WindowError {
    /// Σ (replayed − recorded CGM)², (mg/dL)².
    pub sse: f64,
    /// The same on Kovatchev's symmetrised scale (where a low weighs as much as the high
    /// of the same risk).
    pub sse_risk: f64,
    /// Readings compared.
    pub n: usize,
}

impl Replay {
    /// The replay of `t`, windows of `window_steps` (the last of an episode may be shorter;
    /// one shorter than a quarter window is joined to the one before it).
    pub fn new(t: &Transitions, window_steps: usize) -> Self {
        let mut episodes = Vec::new();
        let mut a = 0;
        for k in 1..=t.len() {
            if k == t.len() || t.episode[k] != t.episode[k - 1] {
                episodes.push(a..k);
                a = k;
            }
        }
        let mut windows = Vec::new();
        for (e, r) in episodes.iter().enumerate() {
            let mut s = r.start;
            while s < r.end {
                let mut end = (s + window_steps).min(r.end);
                if r.end - end < window_steps / 4 {
                    end = r.end;
                }
                windows.push((e, s..end));
                s = end;
            }
        }
        Self {
            basal_u_per_min: t.action.iter().map(|&v| f64::from(v)).collect(),
            bolus_u: t.bolus_u.iter().map(|&v| f64::from(v)).collect(),
            carbs_g: t.carbs_g.iter().map(|&v| f64::from(v)).collect(),
            cgm_before: t.state.iter().map(|s| f64::from(s[0])).collect(),
            cgm_after: t.cgm_mg_dl.iter().map(|&v| f64::from(v)).collect(),
            windows,
            episodes,
        }
    }

    /// Number of windows.
    pub fn windows(&self) -> usize {
        self.windows.len()
    }

    /// Readings in window `w`.
    pub fn window_len(&self, w: usize) -> usize {
        self.windows[w].1.len()
    }

    /// Carbohydrate recorded in the windows `ws`, g.
    pub fn carbs_in(&self, ws: impl Iterator<Item = usize>) -> f64 {
        ws.map(|w| self.windows[w].1.clone().map(|k| self.carbs_g[k]).sum::<f64>()).sum()
    }

    /// The squared error of every window flagged in `needed` (others 0); each episode is
    /// replayed up to its last needed window, episodes in parallel. `None` where the model
    /// cannot be integrated (a candidate far outside physiology).
    pub fn errors(&self, params: &Arc<PatientParams>, needed: &[bool]) -> Option<Vec<WindowError>> {
        let per_episode: Vec<Option<Vec<(usize, WindowError)>>> = (0..self.episodes.len())
            .into_par_iter()
            .map(|e| {
                let ws: Vec<usize> = (0..self.windows.len()).filter(|&w| self.windows[w].0 == e).collect();
                let Some(last) = ws.iter().rposition(|&w| needed[w]) else {
                    return Some(Vec::new());
                };
                let mut model = PatientModel::new(Arc::clone(params), Integrator::Exact);
                let mut out = Vec::new();
                for &w in &ws[..=last] {
                    let err = self.replay_window(&mut model, w, None)?;
                    if needed[w] {
                        out.push((w, err));
                    }
                }
                Some(out)
            })
            .collect();
        let mut errors = vec![WindowError::default(); self.windows.len()];
        for list in per_episode {
            for (w, err) in list? {
                errors[w] = err;
            }
        }
        Some(errors)
    }

    /// The replayed glucose of window `w` (continuing `model`) and its error; each step's
    /// glucose is pushed to `trace` when given.
    fn replay_window(
        &self,
        model: &mut PatientModel,
        w: usize,
        mut trace: Option<&mut Vec<f64>>,
    ) -> Option<WindowError> {
        let range = self.windows[w].1.clone();
        anchor(model, self.cgm_before[range.start]);
        let mut err = WindowError::default();
        for k in range {
            for minute in 0..sim_server::config::STEP_MINUTES {
                let (carbs, bolus) = if minute == 0 { (self.carbs_g[k], self.bolus_u[k]) } else { (0.0, 0.0) };
                model.step_minute(carbs, self.basal_u_per_min[k] + bolus).ok()?;
            }
            let g = model.gsub_mg_dl();
            if !g.is_finite() {
                return None;
            }
            if let Some(t) = trace.as_deref_mut() {
                t.push(g);
            }
            let g = g.clamp(SENSOR_RANGE_MG_DL.0, SENSOR_RANGE_MG_DL.1);
            err.sse += (g - self.cgm_after[k]).powi(2);
            err.sse_risk += (kovatchev_f(g) - kovatchev_f(self.cgm_after[k])).powi(2);
            err.n += 1;
        }
        Some(err)
    }

    /// Replayed and recorded CGM of window `w` on `params` (for figures and tests): the
    /// episode replayed from its start.
    pub fn trace(&self, params: &Arc<PatientParams>, w: usize) -> Option<(Vec<f64>, Vec<f64>)> {
        let e = self.windows[w].0;
        let mut model = PatientModel::new(Arc::clone(params), Integrator::Exact);
        for v in (0..w).filter(|&v| self.windows[v].0 == e) {
            self.replay_window(&mut model, v, None)?;
        }
        let mut sim = Vec::new();
        self.replay_window(&mut model, w, Some(&mut sim))?;
        Some((sim, self.cgm_after[self.windows[w].1.clone()].to_vec()))
    }
}

/// Scales the model's glucose (plasma, tissue, subcutaneous) so that its subcutaneous
/// glucose reads `cgm_mg_dl`.
fn anchor(model: &mut PatientModel, cgm_mg_dl: f64) {
    let g = model.gsub_mg_dl();
    if g > 0.0 && cgm_mg_dl.is_finite() && cgm_mg_dl > 0.0 {
        let r = cgm_mg_dl / g;
        let mut x = *model.state();
        for i in [3, 4, 12] {
            x[i] *= r;
        }
        model.set_state(x);
    }
}

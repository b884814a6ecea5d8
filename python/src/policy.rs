//! A checkpoint's actor from Python: `paint_rs.Policy(DIR)` gives the controller's doses
//! for a batch of states, by the controller's own forward pass (`controller::checkpoint`),
//! so Python and the controller service cannot disagree. A slider checkpoint starts at the
//! λ it was saved with, or at `lambda_`, and either must be in its safe range, as
//! `controller serve` requires.

use std::path::PathBuf;

use controller::checkpoint::{Checkpoint, CheckpointError};
use numpy::{AllowTypeChange, PyArray1, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use sim_server::controller::N_FEATURES;

/// A trained policy (a checkpoint folder of `trainer train-prior`, `trainer tune` or a
/// sweep): call it on states of shape (n, 21) (PAINT's features in raw units, as
/// `T1DEnv(observation="features")` observes) to get the basal doses in U/min, shape (n,);
/// a single state of shape (21,) gives one dose.
#[pyclass(module = "paint_rs._native", name = "Policy")]
pub struct Policy {
    checkpoint: Checkpoint,
    dir: PathBuf,
}

fn load_error(e: CheckpointError) -> PyErr {
    match e {
        CheckpointError::NotACheckpoint { .. } => PyFileNotFoundError::new_err(e.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

#[pymethods]
impl Policy {
    #[new]
    #[pyo3(signature = (path, lambda_ = None))]
    fn new(path: PathBuf, lambda_: Option<f64>) -> PyResult<Self> {
        let mut checkpoint = Checkpoint::load(&path).map_err(load_error)?;
        if checkpoint.meta.slider.is_some() {
            let lambda = lambda_.unwrap_or(checkpoint.meta.lambda);
            checkpoint.set_lambda(lambda).map_err(|e| {
                let how = if lambda_.is_some() { "lambda_" } else { "saved at" };
                PyValueError::new_err(format!("{}: {how} {e}; pass lambda_= in its safe range", path.display()))
            })?;
        } else if let Some(lambda) = lambda_ {
            let e = checkpoint.set_lambda(lambda).expect_err("a checkpoint without a slider refuses every λ");
            return Err(PyValueError::new_err(format!("{}: lambda_ = {lambda}: {e}", path.display())));
        }
        Ok(Self { checkpoint, dir: path })
    }

    /// The doses, U/min, for `states` ((n, 21) or (21,), any float dtype).
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        states: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let shape = states.shape().to_vec();
        let rows = match shape.as_slice() {
            [N_FEATURES] => 1,
            [n, N_FEATURES] => *n,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "states of shape {shape:?}: expected (n, {N_FEATURES}) or ({N_FEATURES},), PAINT's features in raw units (paint_rs.FEATURE_NAMES)"
                )))
            }
        };
        let values = states.as_array();
        let flat: Vec<f64> = values.iter().copied().collect();
        if let Some(bad) = flat.iter().position(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "states: row {} feature {} ({}) is {}, not a finite number; an insulin controller does not dose from it (the controller service gives the scheduled basal there)",
                bad / N_FEATURES,
                bad % N_FEATURES,
                sim_server::features::feature_names()[bad % N_FEATURES],
                flat[bad]
            )));
        }
        let doses: Vec<f64> = flat
            .chunks_exact(N_FEATURES)
            .map(|s| self.checkpoint.act_u_per_min(s.try_into().expect("rows of N_FEATURES")))
            .collect();
        if shape.len() == 1 {
            return Ok(doses[0].into_pyobject(py)?.into_any());
        }
        debug_assert_eq!(doses.len(), rows);
        Ok(PyArray1::from_vec(py, doses).into_any())
    }

    /// The λ served (a slider checkpoint), None otherwise; setting it is refused outside the
    /// safe range found in closed loop.
    #[getter(lambda_)]
    fn get_lambda(&self) -> Option<f64> {
        self.checkpoint.meta.slider.is_some().then_some(self.checkpoint.meta.lambda)
    }

    #[setter(lambda_)]
    fn set_lambda(&mut self, lambda: f64) -> PyResult<()> {
        self.checkpoint.set_lambda(lambda).map_err(|e| PyValueError::new_err(format!("{}: {e}", self.dir.display())))
    }

    /// The largest λ found safe in closed loop (a slider checkpoint whose range was checked).
    #[getter]
    fn safe_lambda_max(&self) -> Option<f64> {
        self.checkpoint.meta.slider.as_ref().and_then(|s| s.safe_lambda_max)
    }

    /// The patient the policy was trained for.
    #[getter]
    fn patient(&self) -> String {
        self.checkpoint.meta.patient.clone()
    }

    /// `prior` (π_priori) or `tuned`.
    #[getter]
    fn kind(&self) -> String {
        self.checkpoint.meta.kind.clone()
    }

    /// The action range (min, max), U/min.
    #[getter]
    fn action_range(&self) -> (f64, f64) {
        let a = self.checkpoint.meta.action;
        (a.min_u_per_min, a.max_u_per_min)
    }

    /// `checkpoint.json` as JSON text (`json.loads` it).
    #[getter]
    fn checkpoint_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.checkpoint.meta).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn __repr__(&self) -> String {
        let m = &self.checkpoint.meta;
        let lambda = self.get_lambda().map(|l| format!(", lambda_={l}")).unwrap_or_default();
        format!("Policy('{}', patient='{}', kind='{}'{lambda})", self.dir.display(), m.patient, m.kind)
    }
}

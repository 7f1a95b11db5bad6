//! `forearm_push._core.Planner`: the core planners, one decision or a batch in parallel.

use crate::config::PyConfig;
use crate::env::model;
use crate::errors::guard;
use forearm_push_core::planner::{
    MctsParams, PickOrder, Planner, PlannerError, PlannerKind, MAX_SIMULATIONS,
};
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rayon::prelude::*;

/// A planner: "greedy", "time_aware_greedy", "pick_place" (random order),
/// "pick_place_greedy", "random", "lookahead" (with depth and beam) or "mcts" (with
/// simulations, exploration and fpu_reduction).
#[pyclass(name = "Planner", module = "forearm_push._core")]
pub struct PyPlanner {
    /// One planner per worker thread; decisions are pure functions of (seed, observation), and
    /// each loads its observation afresh, so a panic leaves no state behind to poison.
    workers: Vec<Planner>,
}

fn to_py(e: PlannerError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// No valid action (the episode is over): any index will do, 0 is in every action space.
fn or_zero(a: Option<usize>) -> i64 {
    a.map_or(0, |a| a as i64)
}

#[pymethods]
impl PyPlanner {
    #[new]
    #[pyo3(signature = (
        config, kind, seed=0, depth=2, beam=4, simulations=None, exploration=None,
        fpu_reduction=None, rollout=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        config: PyRef<'_, PyConfig>,
        kind: &str,
        seed: u64,
        depth: usize,
        beam: usize,
        simulations: Option<i64>,
        exploration: Option<f64>,
        fpu_reduction: Option<f64>,
        rollout: Option<usize>,
    ) -> PyResult<PyPlanner> {
        let kind = match kind {
            "greedy" => PlannerKind::Greedy,
            "time_aware_greedy" => PlannerKind::TimeAwareGreedy,
            "pick_place" => PlannerKind::PickPlace(PickOrder::Random),
            "pick_place_greedy" => PlannerKind::PickPlace(PickOrder::Greedy),
            "random" => PlannerKind::Random,
            "lookahead" => PlannerKind::Lookahead { depth, beam },
            "mcts" => {
                let defaults = MctsParams::default();
                let simulations = match simulations {
                    None => defaults.simulations,
                    // Negative budgets get the core's message, not an overflow.
                    Some(s) => usize::try_from(s).map_err(|_| {
                        PyValueError::new_err(format!(
                            "mcts simulations = {s} is out of range: in [1, {MAX_SIMULATIONS}]"
                        ))
                    })?,
                };
                PlannerKind::Mcts(MctsParams {
                    simulations,
                    exploration: exploration.unwrap_or(defaults.exploration),
                    fpu_reduction: fpu_reduction.unwrap_or(defaults.fpu_reduction),
                    rollout: rollout.unwrap_or(defaults.rollout),
                })
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown planner {other:?}: one of greedy, time_aware_greedy, pick_place, \
                     pick_place_greedy, random, lookahead, mcts"
                )))
            }
        };
        guard(|| {
            let m = model(&config)?;
            let threads = rayon::current_num_threads().max(1);
            let workers = (0..threads)
                .map(|_| Planner::new(m.clone(), kind, seed).map_err(to_py))
                .collect::<PyResult<Vec<_>>>()?;
            Ok(PyPlanner { workers })
        })
    }

    /// Length of the state observations it decides on.
    #[getter]
    fn obs_len(&self) -> usize {
        self.workers[0].obs_len()
    }

    /// The action for one observation (0 when no action is valid).
    fn decide(&mut self, py: Python<'_>, obs: PyReadonlyArray1<'_, f32>) -> PyResult<i64> {
        let obs = obs.as_slice()?.to_vec();
        let planner = &mut self.workers[0];
        guard(|| {
            py.detach(|| planner.decide(&obs))
                .map(or_zero)
                .map_err(to_py)
        })
    }

    /// The actions for a batch of observations (B, obs_len), decided in parallel.
    fn decide_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let arr = obs.as_array();
        let rows: Vec<Vec<f32>> = arr.rows().into_iter().map(|r| r.to_vec()).collect();
        let workers = &mut self.workers;
        let chunk = rows.len().div_ceil(workers.len()).max(1);
        let out: Result<Vec<Vec<i64>>, PlannerError> = guard(|| {
            Ok(py.detach(|| {
                workers
                    .par_iter_mut()
                    .zip(rows.par_chunks(chunk))
                    .map(|(planner, rows)| {
                        rows.iter()
                            .map(|o| planner.decide(o).map(or_zero))
                            .collect()
                    })
                    .collect()
            }))
        })?;
        let flat: Vec<i64> = out.map_err(to_py)?.into_iter().flatten().collect();
        Ok(PyArray1::from_vec(py, flat))
    }
}

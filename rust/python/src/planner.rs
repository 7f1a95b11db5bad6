//! `forearm_push._core.Planner`: the core planners, one decision or a batch in parallel.

use crate::config::PyConfig;
use crate::env::{model, status_name, PyTaskState};
use crate::errors::{guard, ToPyErr};
use forearm_push_core::planner::{
    self, Evaluator, MctsParams, PickOrder, Planner, PlannerError, PlannerKind, MAX_OPTIMUM_NODES,
    MAX_SIMULATIONS,
};
use forearm_push_core::pool;
use forearm_push_core::task::Task;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

/// The first error a Python evaluator raised during a decision, to raise once it returns.
type Stash = Arc<Mutex<Option<PyErr>>>;

/// A batch's actions (B,) and the lookahead's costs of every action (B, actions).
type ActionsAndCosts<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>);

/// MCTS's priors and leaf values from a Python callable `evaluator(obs, valid) -> (priors,
/// value)`: `obs` the node's state observation (float32), `valid` its valid actions
/// (int64), `priors` one weight per valid action and `value` the seconds left, or None for
/// the pick&place estimate. Called with the GIL, so a batch's workers take turns.
struct PyEvaluator {
    callback: Py<PyAny>,
    error: Stash,
    obs: Vec<f32>,
}

impl PyEvaluator {
    fn call(&mut self, task: &Task, valid: &[usize], priors: &mut [f64]) -> PyResult<Option<f64>> {
        self.obs.resize(task.obs_len(), 0.0);
        task.write_obs(&mut self.obs);
        Python::attach(|py| {
            let obs = PyArray1::from_slice(py, &self.obs);
            let actions: Vec<i64> = valid.iter().map(|&a| a as i64).collect();
            let out = self
                .callback
                .call1(py, (obs, PyArray1::from_vec(py, actions)))?;
            let (weights, value): (Bound<'_, PyAny>, Option<f64>) =
                out.extract(py).map_err(|_| {
                    PyValueError::new_err(
                        "the MCTS evaluator must return (priors, value): one weight per valid \
                     action, and seconds left or None",
                    )
                })?;
            let weights: Vec<f64> =
                numpy::PyArrayLike1::<f64, numpy::AllowTypeChange>::extract(weights.as_borrowed())
                    .map(|a| a.as_array().to_vec())
                    .map_err(|_| {
                        PyValueError::new_err("the MCTS evaluator's priors are not numbers")
                    })?;
            if weights.len() != valid.len() {
                return Err(PyValueError::new_err(format!(
                    "the MCTS evaluator returned {} priors for {} valid actions",
                    weights.len(),
                    valid.len()
                )));
            }
            priors.copy_from_slice(&weights);
            Ok(value)
        })
    }
}

impl Evaluator for PyEvaluator {
    fn evaluate(&mut self, task: &Task, valid: &[usize], priors: &mut [f64]) -> Option<f64> {
        let failed = self
            .error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_some();
        if !failed {
            match self.call(task, valid, priors) {
                Ok(value) => return value,
                Err(e) => *self.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e),
            }
        }
        // After an error the decision is thrown away: finish it cheaply.
        priors.fill(1.0);
        None
    }
}

/// A planner: "greedy", "time_aware_greedy", "pick_place" (random order),
/// "pick_place_greedy", "random", "lookahead" (with depth and beam) or "mcts" (with
/// simulations, exploration, fpu_reduction, rollout and an optional Python evaluator).
#[pyclass(name = "Planner", module = "forearm_push._core")]
pub struct PyPlanner {
    /// One planner per worker thread; decisions are pure functions of (seed, observation), and
    /// each loads its observation afresh, so a panic leaves no state behind to poison.
    workers: Vec<Planner>,
    /// Per worker, the error its Python evaluator raised in the current call.
    errors: Vec<Stash>,
}

impl PyPlanner {
    /// The first evaluator error of the last call (clearing every stash), if any.
    fn take_error(&self) -> PyResult<()> {
        let mut first = None;
        for stash in &self.errors {
            let e = stash.lock().unwrap_or_else(|e| e.into_inner()).take();
            first = first.or(e);
        }
        first.map_or(Ok(()), Err)
    }

    /// `f` on each row of `obs`, the rows shared out among the workers in parallel (on the
    /// process's pool) with the GIL released; the first planner error raises ValueError.
    fn per_row<T: Send>(
        &mut self,
        py: Python<'_>,
        obs: PyReadonlyArray2<'_, f32>,
        f: impl Fn(&mut Planner, &[f32]) -> Result<T, PlannerError> + Sync,
    ) -> PyResult<Vec<T>> {
        let arr = obs.as_array();
        let rows: Vec<Vec<f32>> = arr.rows().into_iter().map(|r| r.to_vec()).collect();
        let workers = &mut self.workers;
        let chunk = rows.len().div_ceil(workers.len()).max(1);
        let out: PyResult<Result<Vec<Vec<T>>, PlannerError>> = guard(|| {
            Ok(py.detach(|| {
                pool::install(|| {
                    workers
                        .par_iter_mut()
                        .zip(rows.par_chunks(chunk))
                        .map(|(planner, rows)| rows.iter().map(|o| f(planner, o)).collect())
                        .collect()
                })
            }))
        });
        self.take_error()?;
        Ok(out?.map_err(to_py)?.into_iter().flatten().collect())
    }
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
        fpu_reduction=None, rollout=None, evaluator=None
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
        evaluator: Option<Py<PyAny>>,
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
        if evaluator.is_some() && !matches!(kind, PlannerKind::Mcts(_)) {
            return Err(PyValueError::new_err(format!(
                "only the mcts planner takes an evaluator, not {kind:?}"
            )));
        }
        let py = config.py();
        guard(|| {
            let m = model(&config)?;
            let threads = rayon::current_num_threads().max(1);
            let errors: Vec<Stash> = (0..threads).map(|_| Stash::default()).collect();
            let workers = errors
                .iter()
                .map(|error| {
                    let planner = match &evaluator {
                        None => Planner::new(m.clone(), kind, seed),
                        Some(callback) => {
                            let e = PyEvaluator {
                                callback: callback.clone_ref(py),
                                error: error.clone(),
                                obs: Vec::new(),
                            };
                            Planner::with_evaluator(m.clone(), kind, seed, Box::new(e))
                        }
                    };
                    planner.map_err(to_py)
                })
                .collect::<PyResult<Vec<_>>>()?;
            Ok(PyPlanner { workers, errors })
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
        let action = guard(|| {
            py.detach(|| planner.decide(&obs))
                .map(or_zero)
                .map_err(to_py)
        });
        self.take_error()?;
        action
    }

    /// The actions for a batch of observations (B, obs_len), decided in parallel.
    fn decide_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let actions = self.per_row(py, obs, |planner, o| planner.decide(o).map(or_zero))?;
        Ok(PyArray1::from_vec(py, actions))
    }

    /// The actions for a batch of observations (B, obs_len), decided in parallel, with the
    /// lookahead's estimated completion time (s) through each action: (B,) ints and (B,
    /// actions) floats, inf for invalid actions, least for the chosen one. Other planners
    /// raise ValueError.
    fn decide_batch_with_costs<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<ActionsAndCosts<'py>> {
        // Checked here too, so that an empty batch of another planner raises as well.
        let kind = self.workers[0].kind();
        if !matches!(kind, PlannerKind::Lookahead { .. }) {
            return Err(to_py(PlannerError::NoCosts(kind)));
        }
        let (b, n) = (obs.as_array().nrows(), self.workers[0].n_actions());
        let rows = self.per_row(py, obs, |planner, o| planner.decide_with_costs(o))?;
        let (actions, costs): (Vec<i64>, Vec<Vec<f64>>) =
            rows.into_iter().map(|(a, c)| (or_zero(a), c)).unzip();
        let costs = PyArray1::from_vec(py, costs.concat()).reshape([b, n])?;
        Ok((PyArray1::from_vec(py, actions), costs))
    }
}

/// The best plan of the episode in `state` (a snapshot of an env of `config`), by an
/// exhaustive search over its sequences of valid actions within `max_nodes` expanded nodes,
/// on the 2D model (the episode's own under `physics.execution = "2d"`; the place points
/// are the ones the episode's seed draws). A dict: 'plan' (action indices), 'cost' (s from
/// the state: time plus any failure penalty; inf if no plan was found), 'termination' of
/// the plan ("success", "fallen", "stuck" or None if no plan was found), 'lower_bound' (s:
/// no plan costs less), 'closed' (the search was exhaustive: 'cost' is the optimum) and
/// 'nodes'. A bad budget or an ended episode raises ValueError.
#[pyfunction]
#[pyo3(signature = (config, state, max_nodes=1_000_000))]
pub fn optimum<'py>(
    py: Python<'py>,
    config: PyRef<'py, PyConfig>,
    state: PyRef<'py, PyTaskState>,
    max_nodes: i64,
) -> PyResult<Bound<'py, PyDict>> {
    // Negative budgets get the core's message, not an overflow.
    let max_nodes = usize::try_from(max_nodes).map_err(|_| {
        PyValueError::new_err(format!(
            "max_nodes = {max_nodes} is out of range: in [1, {MAX_OPTIMUM_NODES}]"
        ))
    })?;
    guard(|| {
        let mut task = Task::planar(model(&config)?);
        task.set_state(state.state.clone())
            .map_err(ToPyErr::to_py)?;
        task.set_push_memo(true);
        let found = py
            .detach(|| planner::optimum(&mut task, max_nodes))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let out = PyDict::new(py);
        out.set_item("plan", found.plan)?;
        out.set_item("cost", found.cost)?;
        out.set_item("termination", status_name(found.status))?;
        out.set_item("lower_bound", found.lower_bound)?;
        out.set_item("closed", found.closed)?;
        out.set_item("nodes", found.nodes)?;
        Ok(out)
    })
}

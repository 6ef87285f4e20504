//! The Python module `chemoswim._chemoswim`: the batched never-reset environments (the swimmers'
//! and the upper level's), one configuration's kinematics and the trained policies, with
//! NumPy arrays in and out and the interpreter lock released while the swimmers step. The
//! gymnasium classes (`chemoswim.VecEnv`, `chemoswim.HighLevelVecEnv`) wrap these in Python.

use chemoswim::env::{EnvBackend, EnvSnapshot, Scenario, VecEnv};
use chemoswim::hierarchy::chemotaxis::{HighLevelConfig, HighLevelEnv, HighState};
use chemoswim::hierarchy::primitives::{default_primitives_of, load_primitives};
use chemoswim::rl::env::{ActionSpace, RlEnv};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// The object behind `lock`: Python may call from several threads, one at a time here.
fn locked<T>(lock: &Mutex<T>) -> PyResult<MutexGuard<'_, T>> {
    lock.lock().map_err(|_| PyRuntimeError::new_err("an earlier call panicked while stepping this environment"))
}

/// A chemoswim error as a Python `ValueError` with its message (which names the file and key).
fn err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `backend`: "cpu", "gpu" (the best adapter, a software one included; an error without any)
/// or "auto" (a hardware GPU when there is one, else the CPU).
fn backend(kind: &str, threads: usize) -> PyResult<EnvBackend> {
    use chemoswim::gpu::{AdapterChoice, GpuContext, Opened};
    let open = |choice| GpuContext::open(choice).map_err(|e| PyRuntimeError::new_err(e.to_string()));
    match kind {
        "cpu" => Ok(EnvBackend::Cpu { threads }),
        "gpu" => match open(AdapterChoice::Any)? {
            Opened::Device(ctx) => Ok(EnvBackend::Gpu(ctx, Default::default())),
            Opened::Missing(why) => Err(PyRuntimeError::new_err(format!("backend=\"gpu\": {why}"))),
        },
        "auto" => Ok(match open(AdapterChoice::Hardware)? {
            Opened::Device(ctx) => EnvBackend::Gpu(ctx, Default::default()),
            Opened::Missing(_) => EnvBackend::Cpu { threads },
        }),
        other => Err(PyValueError::new_err(format!("backend must be \"cpu\", \"gpu\" or \"auto\", not {other:?}"))),
    }
}

/// The scenario file at `path` with `num_envs` swimmers and `seed`.
fn scenario(path: &str, num_envs: usize, seed: u64) -> PyResult<Scenario> {
    if num_envs == 0 {
        return Err(PyValueError::new_err("num_envs must be at least 1"));
    }
    let (_, mut sc) = Scenario::read(std::path::Path::new(path)).map_err(err)?;
    sc.batch = num_envs;
    sc.seed = seed;
    sc.validate().map_err(|e| err(format!("{path}: {e}")))?;
    Ok(sc)
}

/// `[rows x cols]` values as a 2-D array.
fn matrix<'py, T: numpy::Element>(py: Python<'py>, values: Vec<T>, rows: usize) -> PyResult<Bound<'py, PyArray2<T>>> {
    let cols = values.len().checked_div(rows).unwrap_or(0);
    Ok(Array2::from_shape_vec((rows, cols), values).map_err(err)?.into_pyarray(py))
}

/// `actions` as the flat `[B x N]` rates of `env`, refused with its shape when it has another.
fn actions_of(env: &VecEnv, actions: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<f64>> {
    let (b, n) = (env.len(), env.swimmer().shape_len());
    if actions.shape() != [b, n] {
        return Err(PyValueError::new_err(format!("actions must have shape ({b}, {n}), not {:?}", actions.shape())));
    }
    Ok(actions.as_array().iter().copied().collect())
}

/// What a step returns to Python: observations, rewards, whether a segment ended, the info.
type StepResult<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>, bool, Bound<'py, PyDict>);

/// The swimmers of a scenario as one batch (the Rust `VecEnv`): continuous hinge rates in
/// `[-1, 1]` (units of Omega_hat), never reset by themselves.
#[pyclass(module = "chemoswim._chemoswim")]
struct LowLevelEnv {
    env: Mutex<VecEnv>,
    start: EnvSnapshot,
}

#[pymethods]
impl LowLevelEnv {
    #[new]
    #[pyo3(signature = (scenario, num_envs, backend="cpu", threads=1, seed=0))]
    fn new(scenario: &str, num_envs: usize, backend: &str, threads: usize, seed: u64) -> PyResult<Self> {
        let sc = self::scenario(scenario, num_envs, seed)?;
        let env = sc.build(&self::backend(backend, threads.max(1))?).map_err(|e| err(format!("{scenario}: {e}")))?;
        let start = env.snapshot();
        Ok(Self { env: Mutex::new(env), start })
    }

    /// Swimmers side by side.
    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(locked(&self.env)?.len())
    }

    /// Values per observation.
    #[getter]
    fn observation_len(&self) -> PyResult<usize> {
        Ok(locked(&self.env)?.observation_len())
    }

    /// Values per action (the hinges).
    #[getter]
    fn action_len(&self) -> PyResult<usize> {
        Ok(locked(&self.env)?.swimmer().shape_len())
    }

    /// `cpu (...)` or `gpu (adapter)`.
    #[getter]
    fn backend(&self) -> PyResult<String> {
        Ok(locked(&self.env)?.describe())
    }

    /// The observations now, `[num_envs, observation_len]` float32.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let env = locked(&self.env)?;
        matrix(py, env.observations(), env.len())
    }

    /// Every swimmer back at the scenario's start (its jitter drawn from the seed as at
    /// construction); returns the observations.
    fn reset<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        locked(&self.env)?.restore(&self.start).map_err(err)?;
        self.observe(py)
    }

    /// One step of every swimmer with `actions` `[num_envs, action_len]` (clipped to
    /// `[-1, 1]`), the interpreter lock released meanwhile. Returns `(observations, rewards,
    /// truncated, info)`: float32 `[B, obs]`, float32 `[B]`, whether a segment ended, and a dict
    /// of per-swimmer arrays (`centroid` `[B, 2]`, `centroid_velocity`, `heading`,
    /// `rotation_rate`, `pressure_difference`, `distance_to_target` (NaN without a target),
    /// `null`, `contact`, `frozen`) with `failures`, a list of `(index, reason)` of the
    /// swimmers that failed in this step (frozen from then on).
    fn step<'py>(&self, py: Python<'py>, actions: PyReadonlyArray2<'py, f64>) -> PyResult<StepResult<'py>> {
        let mut guard = locked(&self.env)?;
        let b = guard.len();
        let a = actions_of(&guard, &actions)?;
        let env: &mut VecEnv = &mut guard;
        let out = py.detach(|| env.step(&a)).map_err(err)?;
        let info = PyDict::new(py);
        let col = |f: &dyn Fn(&chemoswim::env::SwimmerInfo) -> f64| out.info.iter().map(f).collect::<Vec<f64>>();
        let flag = |f: &dyn Fn(&chemoswim::env::SwimmerInfo) -> bool| out.info.iter().map(f).collect::<Vec<bool>>();
        let pairs =
            |f: &dyn Fn(&chemoswim::env::SwimmerInfo) -> [f64; 2]| out.info.iter().flat_map(f).collect::<Vec<f64>>();
        info.set_item("centroid", matrix(py, pairs(&|i| i.centroid), b)?)?;
        info.set_item("centroid_velocity", matrix(py, pairs(&|i| i.centroid_velocity), b)?)?;
        info.set_item("heading", col(&|i| i.heading).into_pyarray(py))?;
        info.set_item("rotation_rate", col(&|i| i.rotation_rate).into_pyarray(py))?;
        info.set_item("pressure_difference", col(&|i| i.pressure_difference).into_pyarray(py))?;
        info.set_item("distance_to_target", col(&|i| i.distance_to_target.unwrap_or(f64::NAN)).into_pyarray(py))?;
        info.set_item("null", flag(&|i| i.null).into_pyarray(py))?;
        info.set_item("contact", flag(&|i| i.contact).into_pyarray(py))?;
        info.set_item("frozen", flag(&|i| i.frozen).into_pyarray(py))?;
        let failures: Vec<(usize, String)> = out.failures.iter().map(|f| (f.index, f.reason.clone())).collect();
        info.set_item("failures", failures)?;
        Ok((matrix(py, out.observations, b)?, out.rewards.into_pyarray(py), out.truncated, info))
    }

    /// Seconds that `steps` steps with the same `actions` take in Rust alone, without crossing
    /// into Python (the reference of the binding's overhead benchmark).
    fn time_rust_steps(&self, py: Python<'_>, actions: PyReadonlyArray2<'_, f64>, steps: usize) -> PyResult<f64> {
        let mut guard = locked(&self.env)?;
        let a = actions_of(&guard, &actions)?;
        let env: &mut VecEnv = &mut guard;
        py.detach(|| {
            let t0 = std::time::Instant::now();
            for _ in 0..steps {
                env.step(&a)?;
            }
            Ok::<f64, chemoswim::Error>(t0.elapsed().as_secs_f64())
        })
        .map_err(err)
    }

    /// The whole state (JSON text): what `restore` needs to continue exactly.
    fn snapshot(&self) -> PyResult<String> {
        serde_json::to_string(&locked(&self.env)?.snapshot()).map_err(err)
    }

    /// Continues from a `snapshot` of an environment of the same scenario and size.
    fn restore(&self, snapshot: &str) -> PyResult<()> {
        let snap: EnvSnapshot = serde_json::from_str(snapshot).map_err(|e| err(format!("snapshot: {e}")))?;
        locked(&self.env)?.restore(&snap).map_err(err)
    }
}

/// The upper level of a chemotaxis scenario (the Rust `HighLevelEnv`): a discrete choice per
/// swimmer and step, 0 / 1 / 2 = turn the current primitive right / keep it / turn it left,
/// each step `interval` low-level steps of the shipped (or given) primitives.
#[pyclass(module = "chemoswim._chemoswim")]
struct HighLevelEnvCore {
    env: Mutex<HighLevelEnv>,
    start: (EnvSnapshot, HighState),
}

#[pymethods]
impl HighLevelEnvCore {
    #[new]
    #[pyo3(signature = (scenario, num_envs, primitives=None, backend="cpu", threads=1, seed=0))]
    fn new(
        scenario: &str,
        num_envs: usize,
        primitives: Option<Vec<String>>,
        backend: &str,
        threads: usize,
        seed: u64,
    ) -> PyResult<Self> {
        let sc = self::scenario(scenario, num_envs, seed)?;
        let topology = sc.swimmer.topology;
        let dirs: Vec<PathBuf> = match primitives {
            Some(p) => p.into_iter().map(PathBuf::from).collect(),
            None => default_primitives_of(topology, sc.swimmer.extension.is_some()),
        };
        let prims = load_primitives(topology, &dirs).map_err(err)?;
        let low = sc.build(&self::backend(backend, threads.max(1))?).map_err(|e| err(format!("{scenario}: {e}")))?;
        let mut cfg = HighLevelConfig::paper(topology);
        cfg.seed = seed;
        let mut env = HighLevelEnv::new(low, prims, cfg).map_err(err)?;
        // A failed swimmer is frozen and named in the info; the others go on.
        env.tolerate_failures(true);
        let start = (env.inner().snapshot(), env.high_state());
        Ok(Self { env: Mutex::new(env), start })
    }

    /// Swimmers side by side.
    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(locked(&self.env)?.batch())
    }

    /// Values per observation.
    #[getter]
    fn observation_len(&self) -> PyResult<usize> {
        Ok(locked(&self.env)?.observation_len())
    }

    /// Choices per step (3).
    #[getter]
    fn choices(&self) -> PyResult<usize> {
        Ok(match locked(&self.env)?.action_space() {
            ActionSpace::Discrete { choices } => choices,
            ActionSpace::Continuous { dim } => dim,
        })
    }

    /// The observations now.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let env = locked(&self.env)?;
        matrix(py, env.observe(), env.batch())
    }

    /// Every swimmer back at the start; returns the observations.
    fn reset<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        locked(&self.env)?.restore_parts(&self.start.0, &self.start.1).map_err(err)?;
        self.observe(py)
    }

    /// One high-level step with `actions` (integers 0..3, one per swimmer), the interpreter
    /// lock released; returns `(observations, rewards, truncated, info)` with `centroid`,
    /// `distance_to_target`, `current` (each swimmer's primitive) and `failures`.
    fn step<'py>(&self, py: Python<'py>, actions: Vec<i64>) -> PyResult<StepResult<'py>> {
        let mut guard = locked(&self.env)?;
        let b = guard.batch();
        if actions.len() != b || actions.iter().any(|&a| !(0..3).contains(&a)) {
            return Err(PyValueError::new_err(format!("actions must be {b} integers in 0..3")));
        }
        let a: Vec<f32> = actions.iter().map(|&x| x as f32).collect();
        let env: &mut HighLevelEnv = &mut guard;
        let out = py.detach(|| env.step(&a)).map_err(err)?;
        let info = PyDict::new(py);
        let positions = guard.positions();
        info.set_item("centroid", matrix(py, positions.iter().flatten().copied().collect(), b)?)?;
        let d: Vec<f64> = (0..b)
            .map(|i| {
                let c = positions[i];
                guard.target(i).map_or(f64::NAN, |t| (c[0] - t[0]).hypot(c[1] - t[1]))
            })
            .collect();
        info.set_item("distance_to_target", d.into_pyarray(py))?;
        info.set_item("current", guard.current().to_vec().into_pyarray(py))?;
        let failures: Vec<(usize, String)> =
            guard.failures().iter().enumerate().filter_map(|(i, f)| f.clone().map(|r| (i, r))).collect();
        info.set_item("failures", failures)?;
        Ok((matrix(py, out.observations, b)?, out.rewards.into_pyarray(py), out.truncated, info))
    }
}

/// A trained policy folder (`policies/chain-forward`, a run's `policy/`).
#[pyclass(module = "chemoswim._chemoswim")]
struct Policy {
    policy: chemoswim::hierarchy::train::Policy,
}

#[pymethods]
impl Policy {
    /// Reads `dir` (`policy.json` and `model.bpk`; a corrupted or foreign folder is refused by
    /// name).
    #[staticmethod]
    fn load(dir: &str) -> PyResult<Self> {
        Ok(Self { policy: chemoswim::hierarchy::train::Policy::load(std::path::Path::new(dir)).map_err(err)? })
    }

    /// Values per observation.
    #[getter]
    fn observation_len(&self) -> usize {
        self.policy.meta.observation_len
    }

    /// The deterministic actions (the mean, or the most likely choice) for raw observations
    /// `[B, observation_len]`: float32 `[B, action_len]` (a discrete policy: `[B, 1]`).
    fn act<'py>(
        &self,
        py: Python<'py>,
        observations: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let [b, len] = [observations.shape()[0], observations.shape()[1]];
        if len != self.policy.meta.observation_len {
            return Err(PyValueError::new_err(format!(
                "observations have {len} values, the policy observes {}",
                self.policy.meta.observation_len
            )));
        }
        let obs: Vec<f32> = observations.as_array().iter().copied().collect();
        let policy = &self.policy;
        let actions = py.detach(|| policy.act(&obs, b));
        matrix(py, actions, b)
    }
}

/// One configuration's rigid motion, pressures and residuals, as `chemoswim kinematics`
/// reports them (a dict of its fields).
#[pyfunction]
#[pyo3(signature = (swimmer, hinges, theta=None, rates=None, heading=0.0))]
fn kinematics<'py>(
    py: Python<'py>,
    swimmer: &str,
    hinges: usize,
    theta: Option<Vec<f64>>,
    rates: Option<Vec<f64>>,
    heading: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let topology = match swimmer {
        "chain" => chemoswim::Topology::Chain,
        "ring" => chemoswim::Topology::Ring,
        other => return Err(PyValueError::new_err(format!("swimmer must be \"chain\" or \"ring\", not {other:?}"))),
    };
    let req = chemoswim::tools::kinematics::KinematicsRequest {
        topology,
        hinges,
        theta,
        rates,
        heading,
        discretization: Default::default(),
        bound: Default::default(),
        medium: Default::default(),
    };
    let report = py.detach(|| chemoswim::tools::kinematics::solve(&req)).map_err(err)?;
    let json = serde_json::to_string(&report).map_err(err)?;
    py.import("json")?.call_method1("loads", (json,))
}

#[pymodule]
fn _chemoswim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<LowLevelEnv>()?;
    m.add_class::<HighLevelEnvCore>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(kinematics, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

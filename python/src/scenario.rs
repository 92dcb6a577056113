//! `Scenario`: a validated scenario with the TOML it came from.
//!
//! A scenario is kept as its TOML table (what `to_toml` writes and
//! `replace` edits) and the folder that resolves a relative
//! `graph.edges_file`, beside the validated [`Scenario`] of the library.
//! Every constructor validates exactly as `rcons` does.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use robust_consensus::scenario::{PAPER_EXAMPLE, Scenario};
use robust_consensus::sweep::Axis;
use toml::Value;

use crate::errors;

/// A scenario: agents, graph, channels, protocol and simulation settings,
/// validated as ``rcons`` validates a scenario file.
///
/// Build one with :meth:`from_toml`, :meth:`from_file`, :meth:`paper` or
/// :meth:`from_dict` (the TOML keys as nested dicts); change numeric fields
/// with :meth:`replace` (the sweep's axis paths, e.g. ``"channel.variance"``
/// or ``"agent.A[1][2]"``, 1-based); write it back with :meth:`to_toml`.
#[pyclass(module = "robust_consensus", name = "Scenario", frozen)]
pub struct PyScenario {
    /// The TOML text (as given, or written from the table after a change).
    pub text: String,
    /// Resolves a relative `graph.edges_file`.
    pub base: PathBuf,
    /// The validated scenario.
    pub inner: Arc<Scenario>,
}

impl PyScenario {
    fn new(py: Python<'_>, text: String, base: PathBuf) -> PyResult<Self> {
        Self::validated(py, text, base, true)
    }

    /// `lines`: whether the text is the user's (a dict's TOML is not: its
    /// line numbers would mean nothing, and the errors name the field only).
    fn validated(py: Python<'_>, text: String, base: PathBuf, lines: bool) -> PyResult<Self> {
        let inner = Scenario::from_toml(&text, &base).map_err(|e| match &e {
            robust_consensus::scenario::ScenarioError::Invalid { field, problem, .. } if !lines => {
                errors::scenario_field(py, format!("{field}: {problem}"), Some(field.clone()), None)
            }
            _ => errors::scenario(py, &e),
        })?;
        Ok(PyScenario {
            text,
            base,
            inner: Arc::new(inner),
        })
    }

    fn table(&self, py: Python<'_>) -> PyResult<toml::Table> {
        toml::from_str(&self.text).map_err(|e| errors::scenario(py, &e.into()))
    }
}

#[pymethods]
impl PyScenario {
    /// Parses and validates scenario TOML; ``base_dir`` resolves a relative
    /// ``graph.edges_file`` (default: the current folder).
    #[staticmethod]
    #[pyo3(signature = (text, base_dir=None))]
    fn from_toml(py: Python<'_>, text: String, base_dir: Option<PathBuf>) -> PyResult<Self> {
        Self::new(py, text, base_dir.unwrap_or_else(|| PathBuf::from(".")))
    }

    /// Reads and validates a scenario file.
    #[staticmethod]
    fn from_file(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let (text, base) =
            robust_consensus::scenario::read_file(&path).map_err(|e| errors::scenario(py, &e))?;
        Self::new(py, text, base)
    }

    /// The paper's Section 6 example (``rcons example paper``).
    #[staticmethod]
    fn paper(py: Python<'_>) -> PyResult<Self> {
        Self::new(py, PAPER_EXAMPLE.to_string(), PathBuf::from("."))
    }

    /// A scenario from nested dicts with the TOML keys, e.g.
    /// ``{"agent": {"A": [[1, 1], [0, 1]], "B": [[0], [1]]}, "graph": {...}}``
    /// (NumPy arrays accepted as values).
    #[staticmethod]
    #[pyo3(signature = (d, base_dir=None))]
    fn from_dict(py: Python<'_>, d: &Bound<'_, PyAny>, base_dir: Option<PathBuf>) -> PyResult<Self> {
        let Value::Table(table) = to_toml(py, d, "")? else {
            return Err(errors::argument(py, "d", "must be a dict of sections"));
        };
        let text = toml::to_string(&table).map_err(|e| errors::argument(py, "d", e))?;
        Self::validated(py, text, base_dir.unwrap_or_else(|| PathBuf::from(".")), false)
    }

    /// The scenario as TOML text (the text it was read from, or the table
    /// after :meth:`replace`).
    fn to_toml(&self) -> String {
        self.text.clone()
    }

    /// The scenario as nested dicts (the TOML keys).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &Value::Table(self.table(py)?))
    }

    /// A copy with numeric fields changed, e.g.
    /// ``replace({"channel.variance": 2.0, "agent.A[1][2]": 0.5})``: the
    /// dotted paths of a sweep axis (indices from 1), validated as a sweep
    /// validates its points.
    fn replace(&self, py: Python<'_>, changes: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut table = self.table(py)?;
        for (k, v) in changes.iter() {
            let name: String = k
                .extract()
                .map_err(|_| errors::argument(py, "changes", "keys must be dotted field names (str)"))?;
            let value = to_toml(py, &v, &name)?;
            let axis = Axis::parse(&name, &Value::Array(vec![value]))
                .map_err(|e| errors::scenario_field(py, e.to_string(), Some(name.clone()), None))?;
            axis.set(&mut table, 0)
                .map_err(|e| errors::scenario_field(py, e.to_string(), Some(name.clone()), None))?;
        }
        let text = toml::to_string(&table).map_err(|e| errors::argument(py, "changes", e))?;
        Self::validated(py, text, self.base.clone(), false)
    }

    /// Number of agents ``N``.
    #[getter]
    fn agents(&self) -> usize {
        self.inner.graph.agents()
    }

    /// States per agent ``n``.
    #[getter]
    fn states(&self) -> usize {
        self.inner.agent.states()
    }

    /// Inputs per agent ``m``.
    #[getter]
    fn inputs(&self) -> usize {
        self.inner.agent.inputs()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario(agents={}, states={}, inputs={}, topology={:?})",
            self.inner.graph.agents(),
            self.inner.agent.states(),
            self.inner.agent.inputs(),
            self.inner.graph.topology().name()
        )
    }

    fn __str__(&self) -> String {
        self.text.clone()
    }
}

impl PyScenario {
    /// The folder of relative paths.
    pub fn base(&self) -> &Path {
        &self.base
    }
}

/// A Python value as TOML: dicts, lists and tuples, bool, int, float, str;
/// anything with ``tolist()`` (NumPy arrays and scalars) through it.
fn to_toml(py: Python<'_>, v: &Bound<'_, PyAny>, path: &str) -> PyResult<Value> {
    let at = |p: &str| {
        if p.is_empty() {
            "d".to_string()
        } else {
            p.to_string()
        }
    };
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(Value::Boolean(b.is_true()));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| errors::argument(py, &at(path), "integer out of range"))?;
        return Ok(Value::Integer(i));
    }
    if let Ok(f) = v.cast::<PyFloat>() {
        return Ok(Value::Float(f.value()));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(Value::String(s.to_string()));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, item) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| errors::argument(py, &at(path), "dict keys must be str"))?;
            let sub = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            t.insert(key, to_toml(py, &item, &sub)?);
        }
        return Ok(Value::Table(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            out.push(to_toml(py, &item?, &format!("{}[{}]", at(path), i + 1))?);
        }
        return Ok(Value::Array(out));
    }
    if v.hasattr("tolist")? {
        let plain = v.call_method0("tolist")?;
        if !plain.is(v) {
            return to_toml(py, &plain, path);
        }
    }
    let kind = v.get_type().name().map(|n| n.to_string()).unwrap_or_default();
    Err(errors::argument(
        py,
        &at(path),
        format!("a value of type {kind} has no TOML form (give numbers, strings, booleans, lists or dicts)"),
    ))
}

/// TOML as Python values.
fn to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        Value::Float(f) => PyFloat::new(py, *f).into_any(),
        Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(to_py(py, x)?)?;
            }
            l.into_any()
        }
        Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

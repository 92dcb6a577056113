//! The library's errors as the Python exceptions of
//! `robust_consensus._errors`, carrying the errors' data as attributes
//! (`ScenarioError.field`, `NotStabilizable.eigenvalue`,
//! `DeltaTooLarge.delta` and `.limit`, …).

use pyo3::IntoPyObjectExt;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use robust_consensus::design::DesignError;
use robust_consensus::riccati::RiccatiError;
use robust_consensus::scenario::ScenarioError;
use robust_consensus::sweep::SweepError;

/// An exception of class `class` (a name in `robust_consensus._errors`)
/// with `message` and keyword attributes.
pub fn raise(py: Python<'_>, class: &str, message: String, attrs: &[(&str, Py<PyAny>)]) -> PyErr {
    let build = || -> PyResult<PyErr> {
        let module = py.import("robust_consensus._errors")?;
        let kwargs = PyDict::new(py);
        for (k, v) in attrs {
            kwargs.set_item(*k, v)?;
        }
        let value = module.getattr(class)?.call((message.clone(),), Some(&kwargs))?;
        Ok(PyErr::from_value(value))
    };
    build().unwrap_or_else(|e| e)
}

fn obj<'py, T: IntoPyObject<'py>>(py: Python<'py>, v: T) -> Py<PyAny> {
    v.into_py_any(py).unwrap_or_else(|_| py.None())
}

/// A wrong argument of a function (not of the scenario): `ArgumentError`
/// with `.argument`.
pub fn argument(py: Python<'_>, name: &str, problem: impl std::fmt::Display) -> PyErr {
    raise(
        py,
        "ArgumentError",
        format!("{name}: {problem}"),
        &[("argument", obj(py, name))],
    )
}

/// `ScenarioError` with `.field` (a dotted name, or None for TOML syntax)
/// and `.line` (or None).
pub fn scenario(py: Python<'_>, e: &ScenarioError) -> PyErr {
    let (field, line) = match e {
        ScenarioError::Invalid { field, line, .. } => (Some(field.clone()), *line),
        ScenarioError::Graph { field, .. } => (Some(field.clone()), None),
        _ => (None, None),
    };
    scenario_field(py, e.to_string(), field, line)
}

/// `ScenarioError` from a message and its field.
pub fn scenario_field(py: Python<'_>, message: String, field: Option<String>, line: Option<usize>) -> PyErr {
    raise(
        py,
        "ScenarioError",
        message,
        &[("field", obj(py, field)), ("line", obj(py, line))],
    )
}

/// The MARE solver's errors: `NotStabilizable`, `DeltaTooLarge`,
/// `NoConvergence` (all `RiccatiError`); bad matrices are `ArgumentError`.
pub fn riccati(py: Python<'_>, e: &RiccatiError, prefix: &str) -> PyErr {
    let message = format!("{prefix}{e}");
    match e {
        RiccatiError::NotStabilizable { eigenvalue, modulus } => raise(
            py,
            "NotStabilizable",
            message,
            &[
                (
                    "eigenvalue",
                    obj(py, num_complex(py, eigenvalue.re, eigenvalue.im)),
                ),
                ("modulus", obj(py, *modulus)),
            ],
        ),
        RiccatiError::DeltaTooLarge { delta, limit } => raise(
            py,
            "DeltaTooLarge",
            message,
            &[("delta", obj(py, *delta)), ("limit", obj(py, *limit))],
        ),
        RiccatiError::NoConvergence {
            iterations, residual, ..
        } => raise(
            py,
            "NoConvergence",
            message,
            &[
                ("iterations", obj(py, *iterations)),
                ("residual", obj(py, *residual)),
            ],
        ),
        RiccatiError::Dimension { name, .. }
        | RiccatiError::NotFinite { name }
        | RiccatiError::NotSymmetric { name } => {
            raise(py, "ArgumentError", message, &[("argument", obj(py, *name))])
        }
        RiccatiError::RNotPositiveSemidefinite { .. } => {
            raise(py, "ArgumentError", message, &[("argument", obj(py, "R"))])
        }
        RiccatiError::InvalidGamma { .. } => {
            raise(py, "ArgumentError", message, &[("argument", obj(py, "gamma"))])
        }
        _ => raise(py, "RiccatiError", message, &[]),
    }
}

fn num_complex(py: Python<'_>, re: f64, im: f64) -> Py<PyAny> {
    pyo3::types::PyComplex::from_doubles(py, re, im)
        .into_any()
        .unbind()
}

/// The design's errors: the MARE's (with `protocol.delta` named), or a
/// `ScenarioError` on `protocol.alpha`.
pub fn design(py: Python<'_>, e: &DesignError) -> PyErr {
    match e {
        DesignError::Mare { delta, source } => riccati(py, source, &format!("protocol.delta = {delta}: ")),
        DesignError::NoSpectrumForAlpha { .. } => {
            scenario_field(py, e.to_string(), Some("protocol.alpha".into()), None)
        }
        _ => raise(py, "RobustConsensusError", e.to_string(), &[]),
    }
}

/// A sweep's errors as `ScenarioError` (the axis or option as the field).
pub fn sweep(py: Python<'_>, e: &SweepError) -> PyErr {
    match e {
        SweepError::Scenario(s) => scenario(py, s),
        SweepError::Axis(a) => scenario_field(py, e.to_string(), Some(a.axis.clone()), None),
        SweepError::Value { axis, .. } => scenario_field(py, e.to_string(), Some(axis.clone()), None),
        SweepError::Option { key, .. } => {
            scenario_field(py, e.to_string(), Some(format!("sweep.{key}")), None)
        }
        _ => scenario_field(py, e.to_string(), Some("sweep".into()), None),
    }
}

/// An internal failure (a panic of a worker thread).
pub fn internal(message: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(format!("robust-consensus internal error: {message}"))
}

//! The file of `rcons riccati`: `A`, `B`, `Q`, optional `R` and `gamma`
//! or `delta`, validated like the scenario's.

use super::*;

/// A square `n × n` matrix given as a scalar `s` (meaning `s·I`) or as an
/// array of rows; checked finite, of size `n` and symmetric.
pub(super) fn matrix_value(
    field: &str,
    v: &Spanned<toml::Value>,
    n: usize,
    lines: &Lines,
) -> Result<Matrix, ScenarioError> {
    let line = lines.of(v);
    let m = match v.get_ref() {
        toml::Value::Float(_) | toml::Value::Integer(_) => {
            let s = positive_number(field, v, lines)?.unwrap_or(0.0);
            crate::linalg::scale(Matrix::identity(n, n).as_ref(), s)
        }
        toml::Value::Array(rows) => {
            let mut out = Vec::with_capacity(rows.len());
            for row in rows {
                let toml::Value::Array(cells) = row else {
                    return Err(invalid(field, line, "must be a number or an array of rows"));
                };
                let mut r = Vec::with_capacity(cells.len());
                for c in cells {
                    match c {
                        toml::Value::Float(x) => r.push(*x),
                        toml::Value::Integer(i) => r.push(*i as f64),
                        other => return Err(invalid(field, line, format!("entry {other} is not a number"))),
                    }
                }
                out.push(r);
            }
            matrix(field, &Spanned::new(v.span(), out), lines)?
        }
        other => {
            return Err(invalid(
                field,
                line,
                format!("must be a number or a matrix, found {other}"),
            ));
        }
    };
    if m.nrows() != n || m.ncols() != n {
        return Err(invalid(
            field,
            line,
            format!("must be {n}×{n}, found {}×{}", m.nrows(), m.ncols()),
        ));
    }
    if crate::linalg::fro((&m - m.transpose()).as_ref()) > 1e-12 * crate::linalg::fro(m.as_ref()) {
        return Err(invalid(field, line, "must be symmetric"));
    }
    Ok(m)
}

/// A `rcons riccati` problem file: keys `A`, `B`, `Q` (scalar or matrix),
/// optional `R` (scalar or matrix, default 0) and either `gamma` (default 1)
/// or `delta` (`γ = 1 − δ²`).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRiccati {
    #[serde(rename = "A")]
    a: Spanned<Vec<Vec<f64>>>,
    #[serde(rename = "B")]
    b: Spanned<Vec<Vec<f64>>>,
    #[serde(rename = "Q")]
    q: Spanned<toml::Value>,
    #[serde(rename = "R")]
    r: Option<Spanned<toml::Value>>,
    gamma: Option<Spanned<f64>>,
    delta: Option<Spanned<f64>>,
}

/// Parses a `rcons riccati` file into a validated [`crate::riccati::Mare`].
pub fn riccati_problem(text: &str) -> Result<crate::riccati::Mare, ScenarioError> {
    let raw: RawRiccati = toml::from_str(text)?;
    let lines = Lines(text);
    let (a, b) = system_matrices("", &raw.a, &raw.b, &lines)?;
    let q = matrix_value("Q", &raw.q, a.nrows(), &lines)?;
    let m = b.ncols();
    let r = match &raw.r {
        Some(v) => matrix_value("R", v, m, &lines)?,
        None => Matrix::zeros(m, m),
    };
    let gamma = match (&raw.gamma, &raw.delta) {
        (Some(g), Some(_)) => return Err(invalid("gamma", lines.of(g), "give gamma or delta, not both")),
        (Some(g), None) => *g.get_ref(),
        (None, Some(d)) => {
            let d = *d.get_ref();
            if !d.is_finite() || d < 0.0 {
                return Err(invalid(
                    "delta",
                    raw.delta.as_ref().and_then(|x| lines.of(x)),
                    format!("must be a number ≥ 0, found {d}"),
                ));
            }
            1.0 - d * d
        }
        (None, None) => 1.0,
    };
    // What the solver cannot recover from, named before it runs.
    let qline = lines.of(&raw.q);
    let qev = crate::linalg::symmetric_eigenvalues(q.as_ref());
    let qtop = qev.iter().map(|v| v.abs()).fold(0.0, f64::max);
    if qev
        .first()
        .is_some_and(|&l| l < -1e-12 * qtop.max(f64::MIN_POSITIVE))
    {
        return Err(invalid(
            "Q",
            qline,
            "must be positive semidefinite (the MARE's Q = CᵀC)",
        ));
    }
    if let Some(l) = crate::agent::uncontrollable_modes(&a.transpose().to_owned(), &q)
        .into_iter()
        .find(|l| (l.modulus() - 1.0).abs() <= 1e-9)
    {
        return Err(invalid(
            "Q",
            qline,
            format!(
                "(A, Q) has the unobservable mode λ = {l} on the unit circle: the MARE has no stabilizing solution; make Q see that mode (e.g. Q positive definite)"
            ),
        ));
    }
    crate::riccati::Mare::new(a, b, q, r, gamma).map_err(|e| {
        let field = match &e {
            crate::riccati::RiccatiError::InvalidGamma { .. }
            | crate::riccati::RiccatiError::DeltaTooLarge { .. } => {
                if raw.delta.is_some() {
                    "delta"
                } else {
                    "gamma"
                }
            }
            crate::riccati::RiccatiError::RNotPositiveSemidefinite { .. } => "R",
            crate::riccati::RiccatiError::NotStabilizable { .. } => "B",
            _ => "A",
        };
        invalid(field, None, e.to_string())
    })
}

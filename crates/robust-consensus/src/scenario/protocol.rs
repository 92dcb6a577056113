//! The `[protocol]` section: α, δ̆ and Q (or their rules), and the gain.

use super::*;

pub(super) fn validate_protocol(
    raw: &raw::RawProtocol,
    agent: &Agent,
    lines: &Lines,
) -> Result<Protocol, ScenarioError> {
    let alpha = match &raw.alpha {
        None => AlphaRule::Optimal,
        Some(v) => match (positive_number("protocol.alpha", v, lines)?, v.get_ref()) {
            (Some(a), _) if a > limits::MAX_ALPHA => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!("= {a}: at most {:e}", limits::MAX_ALPHA),
                ));
            }
            (Some(a), _) if a > 0.0 => AlphaRule::Fixed(a),
            (Some(a), _) => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!("must be positive, found {a}"),
                ));
            }
            (None, toml::Value::String(s)) if s == "optimal" => AlphaRule::Optimal,
            (None, toml::Value::String(s)) if s == "remark2" => AlphaRule::Remark2,
            (None, toml::Value::String(s)) if s == "variance-free" => AlphaRule::VarianceFree,
            (None, other) => {
                return Err(invalid(
                    "protocol.alpha",
                    lines.of(v),
                    format!(
                        "expected a positive number or \"optimal\", \"remark2\", \"variance-free\"; found {other}"
                    ),
                ));
            }
        },
    };
    let limit = 1.0 / agent.mahler_measure();
    let delta = match &raw.delta {
        None => DeltaRule::Auto,
        Some(v) => match (positive_number("protocol.delta", v, lines)?, v.get_ref()) {
            (Some(d), _) if d < 0.0 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("must be ≥ 0, found {d}"),
                ));
            }
            (Some(d), _) if d >= limit && agent.inputs() == 1 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!(
                        "δ̆ = {d} must be below 1/M(A) = {}: for single-input B the MARE needs |δ̆| < 1/M(A) \
                         (Lemma lric; for unstable A no solution exists beyond it) and the theorems need it too",
                        if limit < 1e-4 {
                            format!("{limit:.6e}")
                        } else {
                            format!("{limit:.6}")
                        }
                    ),
                ));
            }
            (Some(d), _) if d >= 1.0 => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("must be below 1, found {d}"),
                ));
            }
            (Some(d), _) => DeltaRule::Fixed(d),
            (None, toml::Value::String(s)) if s == "auto" => DeltaRule::Auto,
            (None, other) => {
                return Err(invalid(
                    "protocol.delta",
                    lines.of(v),
                    format!("expected a number in [0, 1/M(A)) or \"auto\"; found {other}"),
                ));
            }
        },
    };
    let n = agent.states();
    let q = match &raw.q {
        None => Matrix::identity(n, n),
        Some(v) => matrix_value("protocol.Q", v, n, lines)?,
    };
    if !is_positive_definite(q.as_ref()) {
        return Err(invalid(
            "protocol.Q",
            raw.q.as_ref().and_then(|v| lines.of(v)),
            "must be positive definite (Q > 0 in the MARE ric)",
        ));
    }
    let gain = validate_gain(raw, agent, lines)?;
    Ok(Protocol {
        alpha,
        delta,
        q,
        gain,
    })
}

/// `gain` and `objective`.
fn validate_gain(raw: &raw::RawProtocol, agent: &Agent, lines: &Lines) -> Result<GainRule, ScenarioError> {
    let objective = match &raw.objective {
        None => None,
        Some(v) => {
            let name = v.get_ref().as_str();
            Some(name.and_then(Objective::from_name).ok_or_else(|| {
                invalid(
                    "protocol.objective",
                    lines.of(v),
                    format!(
                        "expected \"critical-scale\", \"decay\" or \"delivery\"; found {}",
                        v.get_ref()
                    ),
                )
            })?)
        }
    };
    let (n, m) = (agent.states(), agent.inputs());
    let gain = match &raw.gain {
        None => GainRule::Mare,
        Some(v) => match v.get_ref() {
            toml::Value::String(s) if s == "mare" => GainRule::Mare,
            toml::Value::String(s) if s == "exact-optimal" => {
                GainRule::ExactOptimal(objective.unwrap_or(Objective::CriticalScale))
            }
            toml::Value::Array(rows) => {
                let mut out = Vec::with_capacity(rows.len());
                for (i, row) in rows.iter().enumerate() {
                    let toml::Value::Array(cells) = row else {
                        return Err(invalid(
                            "protocol.gain",
                            lines.of(v),
                            format!("must be an array of rows ({m} × {n}); row {} is {row}", i + 1),
                        ));
                    };
                    let mut r = Vec::with_capacity(cells.len());
                    for (j, c) in cells.iter().enumerate() {
                        match c {
                            toml::Value::Float(x) => r.push(*x),
                            toml::Value::Integer(k) => r.push(*k as f64),
                            other => {
                                return Err(invalid(
                                    format!("protocol.gain[{}][{}]", i + 1, j + 1),
                                    lines.of(v),
                                    format!("{other} is not a number"),
                                ));
                            }
                        }
                    }
                    out.push(r);
                }
                let k = matrix("protocol.gain", &Spanned::new(v.span(), out), lines)?;
                if k.nrows() != m || k.ncols() != n {
                    return Err(invalid(
                        "protocol.gain",
                        lines.of(v),
                        format!(
                            "must be m × n = {m} × {n} (one row per input, one column per state), found {} × {}",
                            k.nrows(),
                            k.ncols()
                        ),
                    ));
                }
                GainRule::Given(k)
            }
            other => {
                return Err(invalid(
                    "protocol.gain",
                    lines.of(v),
                    format!("expected \"mare\", \"exact-optimal\" or an {m} × {n} matrix; found {other}"),
                ));
            }
        },
    };
    if objective.is_some() && !matches!(gain, GainRule::ExactOptimal(_)) {
        return Err(invalid(
            "protocol.objective",
            raw.objective.as_ref().and_then(|v| lines.of(v)),
            "applies only with gain = \"exact-optimal\"",
        ));
    }
    Ok(gain)
}

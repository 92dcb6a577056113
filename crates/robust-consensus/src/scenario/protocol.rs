//! The `[protocol]` section: α, δ̆ and Q (or their rules).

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
    Ok(Protocol { alpha, delta, q })
}

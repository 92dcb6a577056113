//! The `[simulation]` section: runs, steps, seed and initial states.

use super::*;

pub(super) fn validate_simulation(
    raw: &raw::RawSimulation,
    agents: usize,
    states: usize,
    lines: &Lines,
) -> Result<SimulationSettings, ScenarioError> {
    let d = SimulationSettings::default();
    let count = |field: &str, v: &Option<Spanned<i64>>, default: usize| -> Result<usize, ScenarioError> {
        match v {
            None => Ok(default),
            Some(x) if *x.get_ref() >= 1 => Ok(*x.get_ref() as usize),
            Some(x) => Err(invalid(
                field,
                lines.of(x),
                format!("must be a positive integer, found {}", x.get_ref()),
            )),
        }
    };
    let runs = count("simulation.runs", &raw.runs, d.runs)?;
    let steps = count("simulation.steps", &raw.steps, d.steps)?;
    for (field, v, top, x) in [
        ("simulation.runs", runs, limits::MAX_RUNS, &raw.runs),
        ("simulation.steps", steps, limits::MAX_STEPS, &raw.steps),
    ] {
        if v > top {
            return Err(invalid(
                field,
                x.as_ref().and_then(|x| lines.of(x)),
                format!("= {v}: at most {top}"),
            ));
        }
    }
    let seed = match &raw.seed {
        Some(s) => nonneg_int("simulation.seed", s, lines)? as u64,
        None => d.seed,
    };
    let scale = match &raw.x0_scale {
        Some(v) if v.get_ref().is_finite() && *v.get_ref() > 0.0 && *v.get_ref() <= limits::MAX_MAGNITUDE => {
            Some(*v.get_ref())
        }
        Some(v) => {
            return Err(invalid(
                "simulation.x0_scale",
                lines.of(v),
                format!(
                    "must be a number in (0, {:e}], found {}",
                    limits::MAX_MAGNITUDE,
                    v.get_ref()
                ),
            ));
        }
        None => None,
    };
    let x0 = match &raw.x0 {
        None => InitialState::Random {
            scale: scale.unwrap_or(1.0),
        },
        Some(v) => match v.get_ref() {
            toml::Value::String(s) if s == "random" => InitialState::Random {
                scale: scale.unwrap_or(1.0),
            },
            toml::Value::Array(rows) => {
                if let Some(sc) = &raw.x0_scale {
                    return Err(invalid(
                        "simulation.x0_scale",
                        lines.of(sc),
                        "applies only to x0 = \"random\"",
                    ));
                }
                if rows.len() != agents {
                    return Err(invalid(
                        "simulation.x0",
                        lines.of(v),
                        format!(
                            "needs one state vector per agent: {agents} vectors, found {}",
                            rows.len()
                        ),
                    ));
                }
                let mut out = Vec::with_capacity(agents);
                for (i, row) in rows.iter().enumerate() {
                    let field = format!("simulation.x0[{}]", i + 1);
                    let toml::Value::Array(cells) = row else {
                        return Err(invalid(
                            field,
                            lines.of(v),
                            format!("must be a vector of {states} numbers, found {row}"),
                        ));
                    };
                    if cells.len() != states {
                        return Err(invalid(
                            field,
                            lines.of(v),
                            format!(
                                "must have {states} entries (the agents' state dimension), found {}",
                                cells.len()
                            ),
                        ));
                    }
                    let mut r = Vec::with_capacity(states);
                    for c in cells {
                        let x = match c {
                            toml::Value::Float(x) => *x,
                            toml::Value::Integer(i) => *i as f64,
                            other => {
                                return Err(invalid(field, lines.of(v), format!("{other} is not a number")));
                            }
                        };
                        if !x.is_finite() || x.abs() > limits::MAX_MAGNITUDE {
                            return Err(invalid(
                                field,
                                lines.of(v),
                                format!(
                                    "{x} is not a finite number of magnitude at most {:e}",
                                    limits::MAX_MAGNITUDE
                                ),
                            ));
                        }
                        r.push(x);
                    }
                    out.push(r);
                }
                InitialState::Given(out)
            }
            other => {
                return Err(invalid(
                    "simulation.x0",
                    lines.of(v),
                    format!("expected \"random\" or a list of {agents} state vectors, found {other}"),
                ));
            }
        },
    };
    Ok(SimulationSettings {
        runs,
        steps,
        seed,
        x0,
    })
}

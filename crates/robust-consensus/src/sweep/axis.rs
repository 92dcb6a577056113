//! Sweep axes: the grammar of an axis (a list, a linear or a log range) and
//! the numeric scenario fields an axis may vary, addressed by dotted names.
//!
//! ```toml
//! [sweep]
//! "channel.variance" = { from = 0.0, to = 3.0, steps = 31 }   # linear, ends included
//! "protocol.alpha" = [0.15, 0.2, 0.25, 0.3]                   # a list
//! "graph.agents" = [10, 20, 50]                               # integer field
//! "channel.input_variance" = { from = 1e-3, to = 10, steps = 9, log = true }
//! "agent.A[1][2]" = [0.5, 1.0]                                # a matrix entry (1-based)
//! "markov.mode[2].channel.variance" = [0.5, 1.0, 2.0]         # a mode's own value
//! ```
//!
//! `markov.mode[i].graph.<key>` and `markov.mode[i].channel.<key>` take
//! the keys `graph.<key>` and `channel.<key>` take (per-link and
//! per-input entries too), written into the `i`-th `[[markov.mode]]`
//! (1-based) as its override of that key: set there even where the mode
//! did not override it before.
//!
//! A linear range has the values `from + (to − from)·i/(steps − 1)`,
//! `i = 0..steps` (the last one exactly `to`; `steps = 1` gives `from`);
//! a log range `from·(to/from)^(i/(steps − 1))`, with `from, to > 0`.
//! Integer fields take integer values: a range over one is rounded to the
//! nearest integers, which must all differ.
//!
//! One field takes words, not numbers: `"protocol.gain" = ["mare",
//! "exact-optimal"]` (a list, no range), so one sweep holds the MARE design
//! and the exact-optimal one side by side. Its [`Axis::values`] are the
//! positions `0, 1, …` of its [`Axis::labels`], and `results.csv` holds the
//! words.

use toml::Value;

/// What an axis is wrong about.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sweep axis \"{axis}\": {problem}")]
pub struct AxisError {
    /// The axis name as written.
    pub axis: String,
    /// What is wrong.
    pub problem: String,
}

fn err(axis: &str, problem: impl Into<String>) -> AxisError {
    AxisError {
        axis: axis.to_string(),
        problem: problem.into(),
    }
}

/// The kind of number a field holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FieldKind {
    /// A real number.
    Float,
    /// An integer.
    Integer,
    /// A word of a fixed set (`protocol.gain`); the values are positions in
    /// [`Axis::labels`].
    Text,
}

/// The words `protocol.gain` may take on an axis.
pub const GAIN_WORDS: [&str; 2] = ["mare", "exact-optimal"];

impl FieldKind {
    /// A value of this kind as written in `results.csv`.
    pub fn format(self, v: f64) -> String {
        match self {
            FieldKind::Integer => format!("{}", v as i64),
            FieldKind::Float | FieldKind::Text => super::number(v),
        }
    }
}

/// One step of a dotted path: a key, then 1-based indices.
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    key: String,
    indices: Vec<usize>,
}

/// The numeric fields, as `(section, key, indices, kind)`; `indices` is
/// the number of `[i]` an entry needs (matrices 2, tables of arrays 1).
const FLOAT: FieldKind = FieldKind::Float;
const INT: FieldKind = FieldKind::Integer;
use crate::scenario::MODEL_PARAMETERS;

/// The names an axis may use, for messages.
pub const NUMERIC_FIELDS: &str = "agent.A[i][j], agent.B[i][j], graph.{agents, seed, rows, cols, neighbors, degree, p, rewire, radius}, \
channel.{variance, delivery, half_width, k_factor, omega, p_good_to_bad, p_bad_to_good, loss_good, loss_bad, input_variance}, \
channel.link[k].<model parameter>, channel.input[k].variance, protocol.{alpha, delta, Q}, protocol.Q[i][j], \
simulation.{runs, steps, seed, x0_scale}, simulation.x0[i][j], markov.transition[i][j], \
markov.mode[i].graph.<graph key>, markov.mode[i].channel.<channel key> (a mode's own value); and protocol.gain = [\"mare\", \"exact-optimal\"]";

fn parse_path(name: &str) -> Option<Vec<Segment>> {
    let mut out = Vec::new();
    for part in name.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return None;
        }
        let mut indices = Vec::new();
        while !rest.is_empty() {
            let close = rest.find(']')?;
            if !rest.starts_with('[') {
                return None;
            }
            let i: usize = rest[1..close].parse().ok()?;
            if i == 0 {
                return None;
            }
            indices.push(i);
            rest = &rest[close + 1..];
        }
        out.push(Segment {
            key: key.to_string(),
            indices,
        });
    }
    Some(out)
}

/// The kind of the field `name`, or why it cannot be an axis.
fn field_kind(name: &str, path: &[Segment]) -> Result<FieldKind, AxisError> {
    let shape: Vec<(&str, usize)> = path.iter().map(|s| (s.key.as_str(), s.indices.len())).collect();
    // A mode's own `[graph]` and `[channel]` keys: the same fields under
    // `markov.mode[i].` (the mode then overrides that key).
    if let [("markov", 0), ("mode", 1), rest @ ..] = shape.as_slice()
        && matches!(rest.first(), Some(("graph" | "channel", 0)))
    {
        return field_kind(name, &path[2..]);
    }
    let kind = match shape.as_slice() {
        [("agent", 0), ("A" | "B", 2)] => Some(FLOAT),
        [("graph", 0), (k, 0)] => match *k {
            "agents" | "seed" | "rows" | "cols" | "neighbors" | "degree" => Some(INT),
            "p" | "rewire" | "radius" => Some(FLOAT),
            _ => None,
        },
        [("channel", 0), (k, 0)] if MODEL_PARAMETERS.contains(k) || *k == "input_variance" => Some(FLOAT),
        [("channel", 0), ("link", 1), (k, 0)] if MODEL_PARAMETERS.contains(k) => Some(FLOAT),
        [("channel", 0), ("input", 1), ("variance", 0)] => Some(FLOAT),
        [("protocol", 0), ("alpha" | "delta", 0)] => Some(FLOAT),
        [("protocol", 0), ("gain", 0)] => Some(FieldKind::Text),
        [("protocol", 0), ("Q", 0 | 2)] => Some(FLOAT),
        [("simulation", 0), ("runs" | "steps" | "seed", 0)] => Some(INT),
        [("simulation", 0), ("x0_scale", 0)] => Some(FLOAT),
        [("simulation", 0), ("x0", 2)] => Some(FLOAT),
        [("markov", 0), ("transition", 2)] => Some(FLOAT),
        _ => None,
    };
    kind.ok_or_else(|| {
        err(
            name,
            format!("not a numeric field of the scenario; an axis can vary {NUMERIC_FIELDS}"),
        )
    })
}

/// After an axis set `markov.transition[i][j]`: row `i` made stochastic
/// again. An off-diagonal entry moves the diagonal, `p_ii = 1 − Σ_{j≠i} p_ij`
/// (so the axis is "the probability of leaving mode i for mode j", the
/// rest of the row unchanged); the diagonal entry scales the row's other
/// entries by `(1 − p_ii)/Σ_{j≠i} p_ij` (their proportions kept). A row that
/// cannot be made stochastic (a negative diagonal) is left for the
/// scenario's check to refuse, naming the entry.
fn keep_stochastic(markov: &mut toml::Table, ij: &[usize], name: &str) -> Result<(), AxisError> {
    let (i, j) = (ij[0] - 1, ij[1] - 1);
    let Some(Value::Array(rows)) = markov.get_mut("transition") else {
        return Err(err(name, "markov.transition is not an array"));
    };
    let Some(Value::Array(row)) = rows.get_mut(i) else {
        return Err(err(name, "markov.transition has no such row"));
    };
    let num = |v: &Value| match v {
        Value::Float(x) => Some(*x),
        Value::Integer(x) => Some(*x as f64),
        _ => None,
    };
    let vals: Vec<f64> = row
        .iter()
        .map(num)
        .collect::<Option<_>>()
        .ok_or_else(|| err(name, "markov.transition holds a value that is not a number"))?;
    if i >= vals.len() {
        return Err(err(name, "markov.transition is not square"));
    }
    let others: f64 = vals
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != i)
        .map(|(_, v)| v)
        .sum();
    if i != j {
        row[i] = Value::Float(1.0 - others);
    } else if others > 0.0 {
        let f = (1.0 - vals[i]) / others;
        for (k, v) in row.iter_mut().enumerate() {
            if k != i {
                *v = Value::Float(vals[k] * f);
            }
        }
    }
    Ok(())
}

/// One axis of a sweep: a numeric field and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The dotted name, as written (`"channel.variance"`).
    pub name: String,
    /// The values, in order.
    pub values: Vec<f64>,
    /// The field's kind (integer values for integer fields).
    pub kind: FieldKind,
    /// The words of a [`FieldKind::Text`] axis (empty otherwise).
    pub labels: Vec<String>,
    path: Vec<Segment>,
}

impl Axis {
    /// Parses `name = value` of the `[sweep]` section.
    pub fn parse(name: &str, spec: &Value) -> Result<Self, AxisError> {
        let path = parse_path(name).ok_or_else(|| {
            if name.contains("[0]") {
                err(name, "indices count from 1 (agent.A[1][1] is the first entry)")
            } else {
                err(
                    name,
                    "not a dotted field name like \"channel.variance\" or \"agent.A[1][2]\" (indices from 1)",
                )
            }
        })?;
        let kind = field_kind(name, &path)?;
        if kind == FieldKind::Text {
            return text_axis(name, spec, path);
        }
        let values = match spec {
            Value::Array(items) => {
                if items.is_empty() {
                    return Err(err(name, "the list of values is empty"));
                }
                items
                    .iter()
                    .enumerate()
                    .map(|(i, v)| match v {
                        Value::Float(x) => Ok(*x),
                        Value::Integer(x) => Ok(*x as f64),
                        other => Err(err(
                            name,
                            format!("value {} is {}, not a number", i + 1, other.type_str()),
                        )),
                    })
                    .collect::<Result<Vec<_>, _>>()?
            }
            Value::Table(t) => range(name, t)?,
            other => {
                return Err(err(
                    name,
                    format!(
                        "is {}; give a list [v1, v2, …] or a range {{ from = …, to = …, steps = … [, log = true] }}",
                        other.type_str()
                    ),
                ));
            }
        };
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(err(name, format!("{v} is not a finite number")));
        }
        let values = match kind {
            FieldKind::Float | FieldKind::Text => values,
            FieldKind::Integer => {
                let rounded: Vec<f64> = values.iter().map(|v| v.round()).collect();
                if matches!(spec, Value::Array(_))
                    && let Some(v) = values.iter().find(|v| v.fract() != 0.0)
                {
                    return Err(err(
                        name,
                        format!("{v} is not an integer, and {name} is an integer field"),
                    ));
                }
                // A set, not a scan of the values before: O(n), for ranges
                // of millions of steps.
                let mut seen = std::collections::HashSet::with_capacity(rounded.len());
                if let Some(v) = rounded.iter().find(|v| !seen.insert((**v + 0.0).to_bits())) {
                    return Err(err(
                        name,
                        format!("the value {v} repeats (after rounding to integers)"),
                    ));
                }
                rounded
            }
        };
        Ok(Axis {
            name: name.to_string(),
            values,
            kind,
            labels: Vec::new(),
            path,
        })
    }

    /// The `i`-th value as it appears in `results.csv`.
    pub fn format(&self, i: usize) -> String {
        match self.kind {
            FieldKind::Text => self.labels[i].clone(),
            k => k.format(self.values[i]),
        }
    }

    /// Writes the `i`-th value into a scenario table (a transition
    /// probability: its row kept stochastic, `keep_stochastic`).
    pub fn set(&self, table: &mut toml::Table, i: usize) -> Result<(), AxisError> {
        self.put(table, i)?;
        if let [markov, transition] = self.path.as_slice()
            && markov.key == "markov"
            && transition.key == "transition"
            && let Some(Value::Table(m)) = table.get_mut("markov")
        {
            keep_stochastic(m, &transition.indices, &self.name)?;
        }
        Ok(())
    }

    /// Writes value `i` at the axis's field (`set` without the row fix).
    fn put(&self, table: &mut toml::Table, i: usize) -> Result<(), AxisError> {
        let value = match self.kind {
            FieldKind::Integer => Value::Integer(self.values[i] as i64),
            FieldKind::Float => Value::Float(self.values[i]),
            FieldKind::Text => Value::String(self.labels[i].clone()),
        };
        let name = &self.name;
        let mut here = table;
        let last = self.path.len() - 1;
        for (depth, seg) in self.path.iter().enumerate() {
            if seg.indices.is_empty() {
                if depth == last {
                    here.insert(seg.key.clone(), value);
                    return Ok(());
                }
                let next = here
                    .entry(seg.key.clone())
                    .or_insert_with(|| Value::Table(toml::Table::new()));
                here = match next {
                    Value::Table(t) => t,
                    other => {
                        return Err(err(
                            name,
                            format!("{} is {}, not a section", seg.key, other.type_str()),
                        ));
                    }
                };
                continue;
            }
            let mut slot = here
                .get_mut(&seg.key)
                .ok_or_else(|| err(name, format!("the scenario has no {} to index", seg.key)))?;
            if depth == last && seg.key == "Q" && matches!(slot, Value::Float(_) | Value::Integer(_)) {
                return Err(err(
                    name,
                    "protocol.Q is a scalar in the scenario: use the axis \"protocol.Q\"",
                ));
            }
            for &i in &seg.indices {
                slot = match slot {
                    Value::Array(a) => {
                        let len = a.len();
                        a.get_mut(i - 1).ok_or_else(|| {
                            err(
                                name,
                                format!("index {i} is out of range: {} has {len} entries", seg.key),
                            )
                        })?
                    }
                    other => {
                        return Err(err(
                            name,
                            format!("{} is {}, not an array", seg.key, other.type_str()),
                        ));
                    }
                };
            }
            if depth == last {
                *slot = value;
                return Ok(());
            }
            here = match slot {
                Value::Table(t) => t,
                other => {
                    return Err(err(
                        name,
                        format!("{} entry is {}, not a table", seg.key, other.type_str()),
                    ));
                }
            };
        }
        unreachable!("the loop returns at the last segment")
    }
}

/// `protocol.gain = ["mare", "exact-optimal"]`: a list of distinct words
/// of [`GAIN_WORDS`].
fn text_axis(name: &str, spec: &Value, path: Vec<Segment>) -> Result<Axis, AxisError> {
    let words = format!("\"{}\"", GAIN_WORDS.join("\", \""));
    let Value::Array(items) = spec else {
        return Err(err(
            name,
            format!("is {}; give a list of gains, e.g. [{words}]", spec.type_str()),
        ));
    };
    if items.is_empty() {
        return Err(err(name, "the list of values is empty"));
    }
    let mut labels: Vec<String> = Vec::with_capacity(items.len());
    for (i, v) in items.iter().enumerate() {
        let word = match v {
            Value::String(w) if GAIN_WORDS.contains(&w.as_str()) => w.clone(),
            other => {
                return Err(err(
                    name,
                    format!(
                        "value {} is {other}; the gains an axis can take are {words}",
                        i + 1
                    ),
                ));
            }
        };
        if labels.contains(&word) {
            return Err(err(name, format!("the value \"{word}\" repeats")));
        }
        labels.push(word);
    }
    Ok(Axis {
        name: name.to_string(),
        values: (0..labels.len()).map(|i| i as f64).collect(),
        kind: FieldKind::Text,
        labels,
        path,
    })
}

fn range(name: &str, t: &toml::Table) -> Result<Vec<f64>, AxisError> {
    for k in t.keys() {
        if !matches!(k.as_str(), "from" | "to" | "steps" | "log") {
            return Err(err(
                name,
                format!("unknown key `{k}` in the range (keys: from, to, steps, log)"),
            ));
        }
    }
    let number = |k: &str| -> Result<f64, AxisError> {
        match t.get(k) {
            Some(Value::Float(x)) => Ok(*x),
            Some(Value::Integer(x)) => Ok(*x as f64),
            Some(other) => Err(err(name, format!("`{k}` is {}, not a number", other.type_str()))),
            None => Err(err(name, format!("the range needs `{k}`"))),
        }
    };
    let (from, to) = (number("from")?, number("to")?);
    let steps = match t.get("steps") {
        Some(Value::Integer(s)) if *s as u64 > crate::limits::MAX_SWEEP_POINTS => {
            return Err(err(
                name,
                format!(
                    "`steps` = {s}: a sweep has at most {} points",
                    crate::limits::MAX_SWEEP_POINTS
                ),
            ));
        }
        Some(Value::Integer(s)) if *s >= 1 => *s as usize,
        Some(Value::Integer(s)) => {
            return Err(err(
                name,
                format!("`steps` = {s}: the range needs at least 1 step"),
            ));
        }
        Some(other) => {
            return Err(err(
                name,
                format!("`steps` is {}, not an integer", other.type_str()),
            ));
        }
        None => return Err(err(name, "the range needs `steps`")),
    };
    let log = match t.get("log") {
        None => false,
        Some(Value::Boolean(b)) => *b,
        Some(other) => {
            return Err(err(
                name,
                format!("`log` is {}, not true or false", other.type_str()),
            ));
        }
    };
    if log && (from <= 0.0 || to <= 0.0) {
        return Err(err(
            name,
            format!("a log range needs from > 0 and to > 0 (from = {from}, to = {to})"),
        ));
    }
    if steps > 1 && from == to {
        return Err(err(
            name,
            format!("from = to = {from} with {steps} steps: every value would repeat"),
        ));
    }
    if !(from.is_finite() && to.is_finite()) {
        return Err(err(name, "from and to must be finite"));
    }
    Ok((0..steps)
        .map(|i| {
            if i == 0 {
                from
            } else if i == steps - 1 {
                to
            } else {
                let s = i as f64 / (steps - 1) as f64;
                if log {
                    (from.ln() + s * (to.ln() - from.ln())).exp()
                } else {
                    from + s * (to - from)
                }
            }
        })
        .collect())
}

//! The `[markov]` section: a network-wide mode `θ(k)` that switches by a
//! Markov chain, each mode with its own graph and channels.
//!
//! ```toml
//! [markov]
//! transition = [[0.95, 0.05], [0.30, 0.70]]   # p_st = P(θ(k+1) = t | θ(k) = s), rows sum to 1
//! # initial = [1.0, 0.0]                      # distribution of θ(0) (default: stationary)
//!
//! [[markov.mode]]
//! name = "clear"                              # no overrides: [graph] and [channel] as written
//!
//! [[markov.mode]]
//! name = "jammed"
//! [markov.mode.channel]                       # overrides of [channel] keys in this mode
//! variance = 2.0
//! [markov.mode.graph]                         # overrides of [graph] keys in this mode
//! edges_file = "degraded.csv"
//! ```
//!
//! **Overrides.** A mode's `graph` and `channel` tables hold keys of the
//! `[graph]` and `[channel]` sections; they replace those keys for that
//! mode, the others are kept. A mode that names the graph's source
//! (`family`, `edges` or `edges_file`) starts from a `[graph]` without the
//! base's source and its parameters (`seed`, `rows`, `cols`, `neighbors`,
//! `degree`, `p`, `rewire`, `radius`); one that names a channel `model`
//! starts from a `[channel]` without the base's model parameters and
//! per-link overrides. Every mode has the scenario's `agents` and
//! `topology` (the agents and the protocol are common to all modes). A
//! mode's graph need not be connected (links vanish as agents move): the
//! assumption is on the switching network, which the exact analysis
//! decides; `[graph]` itself, the design's network, must meet it.
//!
//! **What the base sections mean.** `[graph]` and `[channel]` are the
//! defaults the modes override, and the network the protocol is designed
//! for (α by its rule from the base graph's spectrum, δ̆ and the MARE gain
//! K from the agent); with `[markov]` the dynamics follow the modes.
//!
//! **The model.** In mode `s` the links are those of mode `s`'s graph with
//! its channels, white in time (Gaussian, dropout, uniform, Rice); the mode
//! itself is a Markov chain, independent of the channels. A network-wide
//! bursty channel (interference that hits every link at once) is two modes
//! with different delivery; the per-link `gilbert-elliott` model is a
//! different process (each link its own chain, independent of the others),
//! whose second moments do not close, so it stays Monte Carlo only and
//! may not be used inside a mode.

use super::*;

/// A validated `[markov]` section.
#[derive(Debug, Clone)]
pub struct MarkovSwitching {
    /// `p_st`, row-stochastic (`S × S`).
    pub transition: Vec<Vec<f64>>,
    /// The distribution of `θ(0)`.
    pub initial: Vec<f64>,
    /// The modes, in file order.
    pub modes: Vec<Mode>,
}

/// One mode of a [`MarkovSwitching`] network.
#[derive(Debug, Clone)]
pub struct Mode {
    /// Its `name`.
    pub name: String,
    /// Its graph.
    pub graph: Graph,
    /// Its channels.
    pub channels: Channels,
}

impl MarkovSwitching {
    /// The number of modes `S`.
    pub fn len(&self) -> usize {
        self.modes.len()
    }

    /// Whether there is no mode (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.modes.is_empty()
    }

    /// A stationary distribution `π = πP`: the solution of `πP = π`,
    /// `Σπ = 1` when the chain has one closed class (then it is unique);
    /// otherwise the Cesàro mean of `u Pᵏ` from the uniform `u`.
    pub fn stationary(&self) -> Vec<f64> {
        stationary(&self.transition)
    }

    /// The chain's closed communicating classes (sets of modes it never
    /// leaves); more than one, or transient modes, make it reducible.
    pub fn closed_classes(&self) -> Vec<Vec<usize>> {
        closed_classes(&self.transition)
    }

    /// Warnings about the chain: reducible, or an initial distribution on
    /// modes the chain leaves for good.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let classes = self.closed_classes();
        let closed: usize = classes.iter().map(Vec::len).sum();
        if classes.len() > 1 {
            w.push(format!(
                "markov.transition: the chain is reducible ({} closed classes of modes); mean-square consensus then depends on where it starts",
                classes.len()
            ));
        } else if closed < self.len() {
            w.push(format!(
                "markov.transition: the chain is reducible: {} of {} modes are transient (visited only at the start)",
                self.len() - closed,
                self.len()
            ));
        }
        w
    }
}

fn stationary(p: &[Vec<f64>]) -> Vec<f64> {
    let s = p.len();
    // One closed class: π is unique, the solution of πP = π, Σπ = 1.
    if closed_classes(p).len() == 1 {
        let m = Matrix::from_fn(s, s, |i, j| {
            if i == s - 1 {
                1.0
            } else {
                p[j][i] - f64::from(u8::from(i == j))
            }
        });
        let rhs = Matrix::from_fn(s, 1, |i, _| f64::from(u8::from(i == s - 1)));
        let x = faer::linalg::solvers::Solve::solve(&m.partial_piv_lu(), &rhs);
        let v: Vec<f64> = (0..s).map(|i| x[(i, 0)].max(0.0)).collect();
        let total: f64 = v.iter().sum();
        if total.is_finite() && total > 0.0 {
            return v.iter().map(|x| x / total).collect();
        }
    }
    let mut v = vec![1.0 / s as f64; s];
    let mut mean = vec![0.0; s];
    let steps = 20_000;
    for _ in 0..steps {
        for (m, x) in mean.iter_mut().zip(&v) {
            *m += x;
        }
        let mut next = vec![0.0; s];
        for (i, x) in v.iter().enumerate() {
            for (j, n) in next.iter_mut().enumerate() {
                *n += x * p[i][j];
            }
        }
        v = next;
    }
    let total: f64 = mean.iter().sum();
    mean.iter().map(|m| m / total).collect()
}

fn closed_classes(p: &[Vec<f64>]) -> Vec<Vec<usize>> {
    let s = p.len();
    // reach[i][j]: j reachable from i.
    let mut reach = vec![vec![false; s]; s];
    for (i, r) in reach.iter_mut().enumerate() {
        r[i] = true;
        let mut stack = vec![i];
        while let Some(a) = stack.pop() {
            for b in 0..s {
                if p[a][b] > 0.0 && !r[b] {
                    r[b] = true;
                    stack.push(b);
                }
            }
        }
    }
    let mut classes: Vec<Vec<usize>> = Vec::new();
    let mut done = vec![false; s];
    for i in 0..s {
        if done[i] {
            continue;
        }
        let class: Vec<usize> = (0..s).filter(|&j| reach[i][j] && reach[j][i]).collect();
        for &j in &class {
            done[j] = true;
        }
        let closed = class
            .iter()
            .all(|&a| (0..s).all(|b| !reach[a][b] || class.contains(&b)));
        if closed {
            classes.push(class);
        }
    }
    classes
}

/// The keys of `[graph]` that belong to its source.
const GRAPH_SOURCE_KEYS: [&str; 11] = [
    "family",
    "edges",
    "edges_file",
    "seed",
    "rows",
    "cols",
    "neighbors",
    "degree",
    "p",
    "rewire",
    "radius",
];

/// `base` with `over`'s keys, the `dropped` keys of `base` removed first
/// when `over` names any of the `trigger` keys.
fn merged(base: Option<&toml::Value>, over: &toml::Table, trigger: &[&str], dropped: &[&str]) -> toml::Table {
    let mut t = match base {
        Some(toml::Value::Table(t)) => t.clone(),
        _ => toml::Table::new(),
    };
    if trigger.iter().any(|k| over.contains_key(*k)) {
        for k in dropped {
            t.remove(*k);
        }
    }
    for (k, v) in over {
        t.insert(k.clone(), v.clone());
    }
    t
}

/// A mode's errors, named by the mode (`markov.mode[k] ("name").…`),
/// without the line numbers of the merged section they were found in.
fn in_mode(k: usize, name: &str, e: ScenarioError) -> ScenarioError {
    let at = |field: &str| format!("markov.mode[{k}] (\"{name}\").{field}");
    match e {
        ScenarioError::Invalid { field, problem, .. } => invalid(at(&field), None, problem),
        ScenarioError::Graph { field, source } => ScenarioError::Graph {
            field: at(&field),
            source,
        },
        ScenarioError::Toml(t) => invalid(at("…"), None, user_terms(t.message())),
        other => other,
    }
}

/// Validates `[markov]` against the scenario's base graph (`text` is the
/// whole file, for the base sections as written).
pub(super) fn validate_markov(
    raw: &raw::RawMarkov,
    text: &str,
    base_graph: &Graph,
    lines: &Lines,
    base: &Path,
) -> Result<MarkovSwitching, ScenarioError> {
    let modes_raw = &raw.mode;
    let s = modes_raw.len();
    if s == 0 {
        return Err(invalid(
            "markov.mode",
            None,
            "a [markov] section needs one [[markov.mode]] table per mode",
        ));
    }
    let line = lines.of(&raw.transition);
    let p = raw.transition.get_ref();
    if p.len() != s || p.iter().any(|r| r.len() != s) {
        return Err(invalid(
            "markov.transition",
            line,
            format!("must be {s} × {s} (one row and one column per [[markov.mode]])"),
        ));
    }
    let mut transition = Vec::with_capacity(s);
    for (i, row) in p.iter().enumerate() {
        if let Some(j) = row
            .iter()
            .position(|x| !(x.is_finite() && (0.0..=1.0).contains(x)))
        {
            return Err(invalid(
                format!("markov.transition[{}][{}]", i + 1, j + 1),
                line,
                format!("= {}: a probability must be between 0 and 1", row[j]),
            ));
        }
        let sum: f64 = row.iter().sum();
        if (sum - 1.0).abs() > 1e-9 {
            return Err(invalid(
                format!("markov.transition[{}]", i + 1),
                line,
                format!("sums to {sum}: each row is a distribution over the next mode and must sum to 1"),
            ));
        }
        transition.push(row.iter().map(|x| x / sum).collect::<Vec<f64>>());
    }
    let mut modes: Vec<Mode> = Vec::with_capacity(s);
    let doc: toml::Table = toml::from_str(text)?;
    for (k, m) in modes_raw.iter().enumerate() {
        let k1 = k + 1;
        let name = m.name.get_ref().trim().to_string();
        if name.is_empty() {
            return Err(invalid(
                format!("markov.mode[{k1}].name"),
                lines.of(&m.name),
                "must not be empty",
            ));
        }
        if modes.iter().any(|o| o.name == name) {
            return Err(invalid(
                format!("markov.mode[{k1}].name"),
                lines.of(&m.name),
                format!("\"{name}\" names two modes"),
            ));
        }
        let empty = toml::Table::new();
        let g = merged(
            doc.get("graph"),
            m.graph.as_ref().unwrap_or(&empty),
            &GRAPH_SOURCE_KEYS[..3],
            &GRAPH_SOURCE_KEYS,
        );
        // A mode naming a model drops the base's model, its parameters and
        // its per-link overrides.
        let model_keys: Vec<&str> = ["model", "link"].into_iter().chain(MODEL_PARAMETERS).collect();
        let c = merged(
            doc.get("channel"),
            m.channel.as_ref().unwrap_or(&empty),
            &["model"],
            &model_keys,
        );
        let (gt, ct) = (toml::to_string(&g), toml::to_string(&c));
        let (gt, ct) = (
            gt.map_err(|e| invalid(format!("markov.mode[{k1}].graph"), None, e.to_string()))?,
            ct.map_err(|e| invalid(format!("markov.mode[{k1}].channel"), None, e.to_string()))?,
        );
        let at = |e| in_mode(k1, &name, e);
        let rg: raw::RawGraph = toml::from_str(&gt).map_err(|e| at(ScenarioError::Toml(e)))?;
        let rc: raw::RawChannel = toml::from_str(&ct).map_err(|e| at(ScenarioError::Toml(e)))?;
        let graph = validate_graph_with(&rg, &Lines(&gt), base, false).map_err(at)?;
        if graph.agents() != base_graph.agents() {
            return Err(invalid(
                format!("markov.mode[{k1}] (\"{name}\").graph.agents"),
                None,
                format!(
                    "= {}: every mode has the scenario's {} agents",
                    graph.agents(),
                    base_graph.agents()
                ),
            ));
        }
        if graph.topology() != base_graph.topology() {
            return Err(invalid(
                format!("markov.mode[{k1}] (\"{name}\").graph.topology"),
                None,
                "every mode has the scenario's topology (the disagreement is measured the same way in all)",
            ));
        }
        let channels = validate_channels(&rc, &graph, &Lines(&ct)).map_err(at)?;
        if !channels.is_white() {
            return Err(invalid(
                format!("markov.mode[{k1}] (\"{name}\").channel.model"),
                None,
                "gilbert-elliott channels are per-link Markov chains, not allowed in a mode: make the bursts modes of [markov] instead",
            ));
        }
        modes.push(Mode {
            name,
            graph,
            channels,
        });
    }
    let mut sw = MarkovSwitching {
        transition,
        initial: Vec::new(),
        modes,
    };
    sw.initial = match &raw.initial {
        None => sw.stationary(),
        Some(v) => {
            let line = lines.of(v);
            let v = v.get_ref();
            if v.len() != s {
                return Err(invalid(
                    "markov.initial",
                    line,
                    format!("has {} entries: one probability per mode ({s})", v.len()),
                ));
            }
            if let Some(j) = v.iter().position(|x| !(x.is_finite() && (0.0..=1.0).contains(x))) {
                return Err(invalid(
                    format!("markov.initial[{}]", j + 1),
                    line,
                    format!("= {}: a probability must be between 0 and 1", v[j]),
                ));
            }
            let sum: f64 = v.iter().sum();
            if (sum - 1.0).abs() > 1e-9 {
                return Err(invalid(
                    "markov.initial",
                    line,
                    format!("sums to {sum}: a distribution over the modes must sum to 1"),
                ));
            }
            v.iter().map(|x| x / sum).collect()
        }
    };
    Ok(sw)
}

//! The `[graph]` section: topology, agents, and one of `family`, `edges`
//! or `edges_file`, validated into a [`Graph`].

use super::*;

pub(super) fn validate_graph(
    raw: &raw::RawGraph,
    lines: &Lines,
    base: &Path,
) -> Result<Graph, ScenarioError> {
    validate_graph_with(raw, lines, base, true)
}

/// [`validate_graph`]; without `connected` the topology's connectivity
/// assumption is not checked (the graph of one mode of a switching
/// network, [`super::markov`]).
pub(super) fn validate_graph_with(
    raw: &raw::RawGraph,
    lines: &Lines,
    base: &Path,
    connected: bool,
) -> Result<Graph, ScenarioError> {
    let topology = match raw.topology.get_ref().as_str() {
        "undirected" => Topology::Undirected,
        "leader-follower" => Topology::LeaderFollower,
        "directed" => Topology::Directed,
        other => {
            return Err(invalid(
                "graph.topology",
                lines.of(&raw.topology),
                format!(
                    "unknown topology \"{other}\"; expected \"undirected\", \"leader-follower\" or \"directed\""
                ),
            ));
        }
    };
    let agents = nonneg_int("graph.agents", &raw.agents, lines)?;
    if topology != Topology::LeaderFollower
        && let Some(p) = &raw.pinned
    {
        return Err(invalid(
            "graph.pinned",
            lines.of(p),
            "only a leader-follower graph has pinned followers",
        ));
    }
    if agents > limits::MAX_AGENTS {
        return Err(invalid(
            "graph.agents",
            lines.of(&raw.agents),
            format!(
                "= {agents}: at most {} agents (the Laplacian, spectra and states of more would need {} or more)",
                limits::MAX_AGENTS,
                limits::gigabytes(agents as f64 * 400.0)
            ),
        ));
    }
    if agents < 2 {
        return Err(invalid(
            "graph.agents",
            lines.of(&raw.agents),
            format!(
                "must be at least 2 (a network needs two agents; leader-follower: the leader and a follower), found {agents}"
            ),
        ));
    }
    let sources = [
        raw.family.is_some(),
        raw.edges.is_some(),
        raw.edges_file.is_some(),
    ];
    if sources.iter().filter(|&&s| s).count() != 1 {
        return Err(invalid(
            "graph",
            lines.of(&raw.topology),
            "give exactly one of family, edges or edges_file",
        ));
    }
    // Edges as 0-based pairs in the file's orientation, and where they came from.
    let (pairs, field): (Vec<(usize, usize)>, String) = if let Some(fam) = &raw.family {
        let family = family(raw, fam, lines)?;
        let nodes = if topology == Topology::LeaderFollower {
            agents - 1
        } else {
            agents
        };
        let offset = usize::from(topology == Topology::LeaderFollower);
        let (edges, work) = family.size_estimate(nodes);
        if 2.0 * edges > limits::MAX_LINKS as f64 || work > 50.0 * limits::MAX_LINKS as f64 {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "{} on {agents} agents would have about {:.3e} directed links (at most {:.0e}): {} for the links alone",
                    fam.get_ref(),
                    2.0 * edges,
                    limits::MAX_LINKS as f64,
                    limits::gigabytes(32.0 * edges)
                ),
            ));
        }
        // Measured peak of building and analysing a graph: about 65 bytes
        // per directed link (edge list, Laplacian, link tables).
        let need = limits::BYTES_PER_LINK * 2.0 * edges;
        let memory = limits::machine_memory();
        if need > 0.8 * memory {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "{} on {agents} agents would have about {:.3e} directed links, needing about {}; this machine lets the process use {}",
                    fam.get_ref(),
                    2.0 * edges,
                    limits::gigabytes(need),
                    limits::gigabytes(memory)
                ),
            ));
        }
        let edges = family
            .generate(nodes)
            .map_err(|e| invalid("graph.family", lines.of(fam), e.to_string()))?;
        let mut pairs: Vec<(usize, usize)> = edges.iter().map(|&(u, v)| (u + offset, v + offset)).collect();
        if topology == Topology::Directed {
            let oriented = matches!(family, Family::Path | Family::Cycle | Family::Star);
            if oriented {
                if matches!(family, Family::Cycle) {
                    // The generator closes the cycle as (0, n−1): orient it n−1 → 0.
                    if let Some(last) = pairs.last_mut() {
                        *last = (last.1, last.0);
                    }
                }
            } else {
                pairs = pairs.iter().flat_map(|&(u, v)| [(u, v), (v, u)]).collect();
            }
        }
        (pairs, "graph.family".into())
    } else {
        let (list, field, line) = if let Some(e) = &raw.edges {
            let mut list = Vec::with_capacity(e.get_ref().len());
            for (i, pair) in e.get_ref().iter().enumerate() {
                if pair.len() != 2 {
                    return Err(invalid(
                        format!("graph.edges[{}]", i + 1),
                        lines.of(e),
                        format!("an edge is a pair [i, j], found {} numbers", pair.len()),
                    ));
                }
                list.push((pair[0], pair[1]));
            }
            (list, "graph.edges".to_string(), lines.of(e))
        } else {
            let f = raw.edges_file.as_ref().expect("one source is present");
            let path = base.join(f.get_ref());
            let list = read_edges_csv(&path).map_err(|p| invalid("graph.edges_file", lines.of(f), p))?;
            (
                list,
                format!("graph.edges_file ({})", path.display()),
                lines.of(f),
            )
        };
        let mut pairs = Vec::with_capacity(list.len());
        for (i, &(u, v)) in list.iter().enumerate() {
            for x in [u, v] {
                if x < 1 || x as u64 > agents as u64 {
                    return Err(invalid(
                        format!("{field}[{}]", i + 1),
                        line,
                        format!(
                            "[{u}, {v}]: agent {x} does not exist (graph.agents = {agents}, agents are numbered 1..{agents})"
                        ),
                    ));
                }
            }
            pairs.push((u as usize - 1, v as usize - 1));
        }
        (pairs, field)
    };
    let wrap = |source: GraphError| ScenarioError::Graph {
        field: field.clone(),
        source,
    };
    // Messages use 1-based edge indices.
    let one_based = |e: GraphError| match e {
        GraphError::SelfLoop { index, agent } => GraphError::SelfLoop {
            index: index + 1,
            agent,
        },
        GraphError::Repeated { index, from, to } => GraphError::Repeated {
            index: index + 1,
            from,
            to,
        },
        GraphError::AgentOutOfRange { index, agent, agents } => GraphError::AgentOutOfRange {
            index: index + 1,
            agent,
            agents,
        },
        other => other,
    };
    match topology {
        Topology::Undirected if connected => {
            Graph::undirected(agents, &pairs).map_err(|e| wrap(one_based(e)))
        }
        Topology::Undirected => Graph::undirected_any(agents, &pairs).map_err(|e| wrap(one_based(e))),
        Topology::Directed if connected => Graph::directed(agents, &pairs).map_err(|e| wrap(one_based(e))),
        Topology::Directed => Graph::directed_any(agents, &pairs).map_err(|e| wrap(one_based(e))),
        Topology::LeaderFollower => {
            let mut pinned = Vec::new();
            if let Some(p) = &raw.pinned {
                for (i, &a) in p.get_ref().iter().enumerate() {
                    if a < 2 || a as u64 > agents as u64 {
                        return Err(invalid(
                            format!("graph.pinned[{}]", i + 1),
                            lines.of(p),
                            format!(
                                "{a} is not a follower (followers are agents 2..{agents}; agent 1 is the leader)"
                            ),
                        ));
                    }
                    pinned.push(a as usize - 1);
                }
            }
            let mut followers = Vec::with_capacity(pairs.len());
            for (i, &(u, v)) in pairs.iter().enumerate() {
                if u == 0 || v == 0 {
                    let f = u.max(v);
                    if f == 0 {
                        return Err(wrap(GraphError::SelfLoop {
                            index: i + 1,
                            agent: 1,
                        }));
                    }
                    if pinned.contains(&f) {
                        return Err(wrap(GraphError::Repeated {
                            index: i + 1,
                            from: 1,
                            to: f + 1,
                        }));
                    }
                    pinned.push(f);
                } else {
                    followers.push((u, v));
                }
            }
            if connected {
                Graph::leader_follower(agents, &followers, &pinned).map_err(|e| wrap(one_based(e)))
            } else {
                Graph::leader_follower_any(agents, &followers, &pinned).map_err(|e| wrap(one_based(e)))
            }
        }
    }
}

pub(super) fn family(
    raw: &raw::RawGraph,
    fam: &Spanned<String>,
    lines: &Lines,
) -> Result<Family, ScenarioError> {
    let name = fam.get_ref().as_str();
    let allowed: &[&str] = match name {
        "path" | "cycle" | "complete" | "star" => &[],
        "grid" => &["rows", "cols"],
        "ring-lattice" => &["neighbors"],
        "random-regular" => &["degree", "seed"],
        "erdos-renyi" => &["p", "seed"],
        "watts-strogatz" => &["neighbors", "rewire", "seed"],
        "random-geometric" => &["radius", "seed"],
        other => {
            return Err(invalid(
                "graph.family",
                lines.of(fam),
                format!(
                    "unknown family \"{other}\"; expected one of path, cycle, complete, star, grid, ring-lattice, \
                     random-regular, erdos-renyi, watts-strogatz, random-geometric"
                ),
            ));
        }
    };
    let present: [(&str, Option<usize>); 8] = [
        ("rows", raw.rows.as_ref().and_then(|v| lines.of(v))),
        ("cols", raw.cols.as_ref().and_then(|v| lines.of(v))),
        ("neighbors", raw.neighbors.as_ref().and_then(|v| lines.of(v))),
        ("degree", raw.degree.as_ref().and_then(|v| lines.of(v))),
        ("p", raw.p.as_ref().and_then(|v| lines.of(v))),
        ("rewire", raw.rewire.as_ref().and_then(|v| lines.of(v))),
        ("radius", raw.radius.as_ref().and_then(|v| lines.of(v))),
        ("seed", raw.seed.as_ref().and_then(|v| lines.of(v))),
    ];
    let given = [
        raw.rows.is_some(),
        raw.cols.is_some(),
        raw.neighbors.is_some(),
        raw.degree.is_some(),
        raw.p.is_some(),
        raw.rewire.is_some(),
        raw.radius.is_some(),
        raw.seed.is_some(),
    ];
    for ((key, line), g) in present.iter().zip(given) {
        if g && !allowed.contains(key) {
            return Err(invalid(
                format!("graph.{key}"),
                *line,
                format!("is not a parameter of the {name} family"),
            ));
        }
    }
    let int = |key: &str, v: &Option<Spanned<i64>>| -> Result<usize, ScenarioError> {
        match v {
            Some(v) => nonneg_int(&format!("graph.{key}"), v, lines),
            None => Err(invalid(
                format!("graph.{key}"),
                lines.of(fam),
                format!("the {name} family needs {key}"),
            )),
        }
    };
    let real = |key: &str, v: &Option<Spanned<f64>>| -> Result<f64, ScenarioError> {
        match v {
            Some(x) if x.get_ref().is_finite() => Ok(*x.get_ref()),
            Some(x) => Err(invalid(
                format!("graph.{key}"),
                lines.of(x),
                "must be a finite number",
            )),
            None => Err(invalid(
                format!("graph.{key}"),
                lines.of(fam),
                format!("the {name} family needs {key}"),
            )),
        }
    };
    let seed = match &raw.seed {
        Some(s) => nonneg_int("graph.seed", s, lines)? as u64,
        None => 0,
    };
    Ok(match name {
        "path" => Family::Path,
        "cycle" => Family::Cycle,
        "complete" => Family::Complete,
        "star" => Family::Star,
        "grid" => Family::Grid {
            rows: int("rows", &raw.rows)?,
            cols: int("cols", &raw.cols)?,
        },
        "ring-lattice" => Family::RingLattice {
            neighbors: int("neighbors", &raw.neighbors)?,
        },
        "random-regular" => Family::RandomRegular {
            degree: int("degree", &raw.degree)?,
            seed,
        },
        "erdos-renyi" => Family::ErdosRenyi {
            p: real("p", &raw.p)?,
            seed,
        },
        "watts-strogatz" => Family::WattsStrogatz {
            neighbors: int("neighbors", &raw.neighbors)?,
            rewire: real("rewire", &raw.rewire)?,
            seed,
        },
        _ => Family::RandomGeometric {
            radius: real("radius", &raw.radius)?,
            seed,
        },
    })
}

//! The `[channel]` section: coupling, the link model and its parameters,
//! per-link and per-input overrides, validated into [`Channels`].

use super::*;

/// Parses one channel model from its name and parameters. `base` is the
/// section's model, whose parameters an override of the same model inherits.
pub(super) fn parse_model(
    prefix: &str,
    name: Option<&Spanned<String>>,
    params: &raw::RawModelParameters,
    base: Option<&ChannelModel>,
    line: Option<usize>,
    lines: &Lines,
) -> Result<ChannelModel, ScenarioError> {
    let name_line = name.and_then(|n| lines.of(n)).or(line);
    let model_name: &str = match (name, base) {
        (Some(n), _) => n.get_ref().as_str(),
        (None, Some(b)) => b.name(),
        (None, None) => "gaussian",
    };
    if !ChannelModel::NAMES.contains(&model_name) {
        return Err(invalid(
            format!("{prefix}model"),
            name_line,
            format!(
                "unknown channel model \"{model_name}\"; expected one of {}",
                ChannelModel::NAMES.map(|n| format!("\"{n}\"")).join(", ")
            ),
        ));
    }
    let inherit = base.filter(|b| b.name() == model_name);
    let given: [(&str, &Option<Spanned<f64>>); 9] = [
        ("variance", &params.variance),
        ("delivery", &params.delivery),
        ("half_width", &params.half_width),
        ("k_factor", &params.k_factor),
        ("omega", &params.omega),
        ("p_good_to_bad", &params.p_good_to_bad),
        ("p_bad_to_good", &params.p_bad_to_good),
        ("loss_good", &params.loss_good),
        ("loss_bad", &params.loss_bad),
    ];
    let allowed = ChannelModel::parameters(model_name);
    for (key, v) in given {
        if let Some(v) = v
            && !allowed.contains(&key)
        {
            return Err(invalid(
                format!("{prefix}{key}"),
                lines.of(v),
                format!(
                    "is not a parameter of the {model_name} model (its parameters: {})",
                    allowed.join(", ")
                ),
            ));
        }
    }
    // A parameter: given, inherited from the section's model, defaulted, or missing.
    let get = |key: &str, inherited: Option<f64>, default: Option<f64>| -> Result<f64, ScenarioError> {
        let v = given
            .iter()
            .find(|(k, _)| *k == key)
            .and_then(|(_, v)| v.as_ref());
        match (v, inherited, default) {
            (Some(v), _, _) => Ok(*v.get_ref()),
            (None, Some(x), _) | (None, None, Some(x)) => Ok(x),
            (None, None, None) => Err(invalid(
                format!("{prefix}{key}"),
                name_line,
                format!("the {model_name} model needs {key}"),
            )),
        }
    };
    let model = match (model_name, inherit) {
        ("gaussian", b) => ChannelModel::Gaussian {
            variance: get(
                "variance",
                b.map(|b| match b {
                    ChannelModel::Gaussian { variance } => *variance,
                    _ => 0.0,
                }),
                if base.is_none() { Some(0.0) } else { None },
            )?,
        },
        ("dropout", b) => ChannelModel::Dropout {
            delivery: get(
                "delivery",
                b.map(|b| match b {
                    ChannelModel::Dropout { delivery } => *delivery,
                    _ => 1.0,
                }),
                None,
            )?,
        },
        ("uniform", b) => ChannelModel::Uniform {
            half_width: get(
                "half_width",
                b.map(|b| match b {
                    ChannelModel::Uniform { half_width } => *half_width,
                    _ => 0.0,
                }),
                None,
            )?,
        },
        ("rice", b) => {
            let (k0, o0) = match b {
                Some(ChannelModel::Rice { k_factor, omega }) => (Some(*k_factor), Some(*omega)),
                _ => (None, None),
            };
            ChannelModel::Rice {
                k_factor: get("k_factor", k0, None)?,
                omega: get("omega", o0, None)?,
            }
        }
        (_, b) => {
            let p = match b {
                Some(ChannelModel::GilbertElliott {
                    p_good_to_bad,
                    p_bad_to_good,
                    loss_good,
                    loss_bad,
                }) => [
                    Some(*p_good_to_bad),
                    Some(*p_bad_to_good),
                    Some(*loss_good),
                    Some(*loss_bad),
                ],
                _ => [None; 4],
            };
            ChannelModel::GilbertElliott {
                p_good_to_bad: get("p_good_to_bad", p[0], None)?,
                p_bad_to_good: get("p_bad_to_good", p[1], None)?,
                loss_good: get("loss_good", p[2], Some(0.0))?,
                loss_bad: get("loss_bad", p[3], Some(1.0))?,
            }
        }
    };
    model.validate().map_err(|e| {
        let line = given
            .iter()
            .find(|(k, _)| *k == e.parameter)
            .and_then(|(_, v)| v.as_ref())
            .and_then(|v| lines.of(v))
            .or(name_line);
        invalid(format!("{prefix}{}", e.parameter), line, e.problem)
    })
}

pub(super) fn validate_channels(
    raw: &raw::RawChannel,
    graph: &Graph,
    lines: &Lines,
) -> Result<Channels, ScenarioError> {
    let coupling = match raw.coupling.as_ref().map(|c| (c.get_ref().as_str(), c)) {
        None | Some(("independent", _)) => Coupling::Independent,
        Some(("reciprocal", _)) => Coupling::Reciprocal,
        Some((other, c)) => {
            return Err(invalid(
                "channel.coupling",
                lines.of(c),
                format!("unknown coupling \"{other}\"; expected \"independent\" or \"reciprocal\""),
            ));
        }
    };
    if coupling == Coupling::Reciprocal && graph.topology() == Topology::Directed {
        return Err(invalid(
            "channel.coupling",
            raw.coupling.as_ref().and_then(|c| lines.of(c)),
            "reciprocal coupling needs undirected edges; a directed graph has none",
        ));
    }
    let base = parse_model(
        "channel.",
        raw.model.as_ref(),
        &raw.parameters(),
        None,
        None,
        lines,
    )?;
    let links = graph.links();
    let mut models = vec![base];
    let mut link_model = vec![0u32; links.len()];
    let index_of = |to: usize, from: usize| links.binary_search(&crate::graph::Link { to, from }).ok();
    let n = graph.agents();
    let mut set_by: Vec<Option<(usize, u32)>> = vec![None; links.len()];
    for (k, l) in raw.link.iter().flatten().enumerate() {
        let field = format!("channel.link[{}]", k + 1);
        let line = lines.of(l);
        let r = l.get_ref();
        for x in [r.from, r.to] {
            if x < 1 || x as u64 > n as u64 {
                return Err(invalid(
                    &field,
                    line,
                    format!("agent {x} does not exist (graph.agents = {n})"),
                ));
            }
        }
        let model = parse_model(
            &format!("{field}."),
            r.model.as_ref(),
            &r.parameters(),
            Some(&base),
            line,
            lines,
        )?;
        let m = crate::channel::intern_model(&mut models, model);
        let (to, from) = (r.to as usize - 1, r.from as usize - 1);
        let Some(idx) = index_of(to, from) else {
            return Err(invalid(
                &field,
                line,
                format!(
                    "there is no link from agent {} to agent {} in the graph",
                    r.from, r.to
                ),
            ));
        };
        let mut targets = vec![idx];
        if coupling == Coupling::Reciprocal
            && let Some(rev) = index_of(from, to)
        {
            targets.push(rev);
        }
        for t in targets {
            if let Some((prev, pm)) = set_by[t]
                && (pm != m || t == idx)
            {
                return Err(invalid(
                    &field,
                    line,
                    if t == idx && pm == m && prev != k {
                        format!("repeats channel.link[{}]", prev + 1)
                    } else {
                        format!(
                            "conflicts with channel.link[{}]: under reciprocal coupling both directions of an edge are one channel with one model",
                            prev + 1
                        )
                    },
                ));
            }
            set_by[t] = Some((k, m));
            link_model[t] = m;
        }
    }
    let input_base = match &raw.input_variance {
        Some(v) => variance("channel.input_variance", *v.get_ref(), lines.of(v))?,
        None => 0.0,
    };
    let mut input_variance = vec![input_base; n];
    let mut seen = vec![false; n];
    for (k, i) in raw.input.iter().flatten().enumerate() {
        let field = format!("channel.input[{}]", k + 1);
        let r = i.get_ref();
        if r.agent < 1 || r.agent as u64 > n as u64 {
            return Err(invalid(
                &field,
                lines.of(i),
                format!("agent {} does not exist (graph.agents = {n})", r.agent),
            ));
        }
        let a = r.agent as usize - 1;
        if seen[a] {
            return Err(invalid(
                &field,
                lines.of(i),
                format!("agent {} is overridden twice", r.agent),
            ));
        }
        seen[a] = true;
        input_variance[a] = variance(&format!("{field}.variance"), r.variance, lines.of(i))?;
    }
    Ok(Channels::with_models(
        coupling,
        models,
        link_model,
        input_variance,
    ))
}

//! A traversal order of the agents for the link sums: Cuthill–McKee
//! (breadth first from a peripheral agent, the neighbours of each agent
//! taken by increasing degree), used where it brings linked agents much
//! closer together than the user's numbering does.
//!
//! Only the order in which the one-input AVX-512 pass computes the link
//! sums `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` follows it ([`Simulator::order_links_avx512`]);
//! the agents keep the user's numbering everywhere else (states, `y`,
//! the draws, `D(k)`, the column sums and every output file), so the bits
//! are those of the unreordered run. What it buys is cache reuse: each
//! agent's `y` (one cache line of eight lanes) is read by all its
//! neighbours, and in this order they come close together, while the
//! user's numbering of a random geometric graph scatters them over the
//! whole block. Measured on a random geometric graph of 10 000 agents
//! (one input, a Zen 5 processor): numbered by a snake scan of the cells
//! it ran in 0.76 of the time of the same graph numbered at random.
//! Reverse Cuthill–McKee reverses this order; the reversal matters for
//! the fill-in of a factorisation, not for the cache, so it is left out.

/// How much closer the order must bring linked agents (mean `|p(i) −
/// p(j)|` over the links) than the user's numbering for it to be used.
pub(super) const GAIN: usize = 8;

/// The Cuthill–McKee order of the agents over their incoming links
/// (`in_from[in_start[i]..in_start[i + 1]]`), every component in turn, or
/// `None` where it does not bring linked agents [`GAIN`] times closer
/// than the numbering `0, 1, …` does (regular expanders, lattices
/// numbered along their rows, small graphs).
pub(super) fn traversal_order(in_start: &[usize], in_from: &[u32]) -> Option<Vec<u32>> {
    let agents = in_start.len().checked_sub(1)?;
    if agents < 2 * super::TILE {
        return None;
    }
    let degree = |i: usize| in_start[i + 1] - in_start[i];
    let neighbours = |i: usize| in_from[in_start[i]..in_start[i + 1]].iter().map(|&j| j as usize);
    let mut seen = vec![false; agents];
    let mut order: Vec<u32> = Vec::with_capacity(agents);
    // One breadth-first search from `root` over unvisited agents, appending
    // to `order`; returns the last level's first agent of least degree.
    let mut scratch: Vec<usize> = Vec::new();
    let mut bfs = |root: usize, seen: &mut [bool], order: Option<&mut Vec<u32>>| -> usize {
        let mut local: Vec<usize> = vec![root];
        seen[root] = true;
        let mut head = 0;
        let mut last_level = 0;
        let mut level_end = 1;
        while head < local.len() {
            if head == level_end {
                last_level = head;
                level_end = local.len();
            }
            let i = local[head];
            head += 1;
            scratch.clear();
            scratch.extend(neighbours(i).filter(|&j| !seen[j]));
            scratch.sort_by_key(|&j| (degree(j), j));
            scratch.dedup();
            for &j in &scratch {
                if !seen[j] {
                    seen[j] = true;
                    local.push(j);
                }
            }
        }
        let far = local[last_level..]
            .iter()
            .copied()
            .min_by_key(|&j| (degree(j), j))
            .unwrap_or(root);
        match order {
            Some(o) => o.extend(local.iter().map(|&j| j as u32)),
            None => local.iter().for_each(|&j| seen[j] = false),
        }
        far
    };
    for start in 0..agents {
        if seen[start] {
            continue;
        }
        // A pseudo-peripheral root: two searches, each from the far end
        // of the last.
        let mut root = start;
        for _ in 0..2 {
            root = bfs(root, &mut seen, None);
        }
        bfs(root, &mut seen, Some(&mut order));
    }
    debug_assert_eq!(order.len(), agents);
    let mut pos = vec![0usize; agents];
    for (p, &i) in order.iter().enumerate() {
        pos[i as usize] = p;
    }
    let span = |at: &dyn Fn(usize) -> usize| -> u128 {
        (0..agents)
            .flat_map(|i| neighbours(i).map(move |j| (i, j)))
            .map(|(i, j)| at(i).abs_diff(at(j)) as u128)
            .sum()
    };
    let (user, ours) = (span(&|i| i), span(&|i| pos[i]));
    (ours * GAIN as u128 <= user).then_some(order)
}

/// The links of the agents in a traversal order: agent `order[p]`'s
/// incoming links are `lines[start[p]..start[p + 1]]` (where each
/// neighbour's `y` starts, as in `Simulator::in_lines`) with variances
/// `var[..]`, in the order of `in_from` (so the link sums keep their
/// operations' order), the agents still named by their own numbers.
#[derive(Debug, Clone, Default)]
pub(super) struct OrderedLinks {
    pub(super) start: Vec<usize>,
    pub(super) lines: Vec<u32>,
    pub(super) var: Vec<f64>,
}

impl OrderedLinks {
    /// The tables of `order` (empty for an empty order), from the link
    /// tables `in_start`, `in_lines` and `in_var`.
    pub(super) fn of(order: &[u32], in_start: &[usize], in_lines: &[u32], in_var: &[f64]) -> Self {
        if order.is_empty() {
            return Self::default();
        }
        let mut out = OrderedLinks {
            start: Vec::with_capacity(order.len() + 1),
            lines: Vec::with_capacity(in_lines.len()),
            var: Vec::with_capacity(in_var.len()),
        };
        out.start.push(0);
        for &i in order {
            let (s, e) = (in_start[i as usize], in_start[i as usize + 1]);
            out.lines.extend_from_slice(&in_lines[s..e]);
            out.var.extend_from_slice(&in_var[s..e]);
            out.start.push(out.lines.len());
        }
        out
    }
}

//! Communication graphs: the three topologies of the paper, their Laplacians
//! and spectra.
//!
//! Agents are numbered `0..N` inside the library and `1..N` in files and
//! reports, as in the paper. A *link* `i ← j` means agent `i` receives from
//! agent `j` (`a_ij = 1`); the Laplacian is `L = D − 𝒜` with `D_ii = Σ_j a_ij`
//! (the in-degree), so `(Lx)_i = Σ_j a_ij (x_i − x_j)`.
//!
//! * [`Topology::Undirected`] (Assumption 3): symmetric links, connected.
//! * [`Topology::LeaderFollower`] (Assumption 4): agent 1 is the leader and
//!   receives nothing; the followers `2..N` form an undirected graph, and the
//!   *pinned* followers receive from the leader. Every follower must be
//!   reachable from the leader. The matrix of Theorem 2 is `L₁`, the
//!   followers' block of `L` (pinning on its diagonal), positive definite.
//! * [`Topology::Directed`]: any digraph with a spanning tree (no theorem of
//!   the paper covers it).

pub mod generators;
pub mod laplacian;
pub mod spectrum;

use std::collections::{HashSet, VecDeque};

use serde::Serialize;

pub use generators::{Family, FamilyError};
pub use laplacian::SparseMatrix;
pub use spectrum::{Spectrum, SpectrumError, circulant_spectrum};

/// The three topologies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Topology {
    /// Undirected and connected (Assumption 3).
    Undirected,
    /// Leader (agent 1) and undirected followers (Assumption 4).
    LeaderFollower,
    /// Directed with a spanning tree.
    Directed,
}

impl Topology {
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Topology::Undirected => "undirected",
            Topology::LeaderFollower => "leader-follower",
            Topology::Directed => "directed",
        }
    }
}

/// A directed link: `to` receives from `from` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Link {
    /// Receiving agent `i`.
    pub to: usize,
    /// Sending agent `j`.
    pub from: usize,
}

/// Why a set of edges is not a valid graph of its topology. Agent numbers
/// in messages are 1-based.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    /// Zero agents.
    #[error("the graph must have at least one agent (two for leader-follower)")]
    NoAgents,
    /// An agent number out of range.
    #[error("edge {index}: agent {agent} does not exist (agents are numbered 1..{agents})")]
    AgentOutOfRange {
        /// Index of the edge in its list.
        index: usize,
        /// The agent number (1-based).
        agent: usize,
        /// Number of agents.
        agents: usize,
    },
    /// A self-loop.
    #[error("edge {index}: [{agent}, {agent}] is a self-loop")]
    SelfLoop {
        /// Index of the edge.
        index: usize,
        /// Agent (1-based).
        agent: usize,
    },
    /// A repeated edge.
    #[error("edge {index}: [{from}, {to}] repeats an earlier edge")]
    Repeated {
        /// Index of the edge.
        index: usize,
        /// Sender (1-based).
        from: usize,
        /// Receiver (1-based).
        to: usize,
    },
    /// An undirected graph that is not connected.
    #[error(
        "the undirected graph is not connected: agent {unreached} cannot be reached from agent 1 ({components} components)"
    )]
    Disconnected {
        /// An agent outside agent 1's component (1-based).
        unreached: usize,
        /// Number of connected components.
        components: usize,
    },
    /// A leader-follower graph in which a follower does not hear the leader.
    #[error(
        "follower {unreached} receives no information from the leader (agent 1), directly or through other followers: pin a follower in each component"
    )]
    LeaderNotRoot {
        /// An unreachable follower (1-based).
        unreached: usize,
    },
    /// A pinned agent that is not a follower.
    #[error("pinned agent {agent} is not a follower (followers are 2..{agents})")]
    BadPinned {
        /// Agent (1-based).
        agent: usize,
        /// Number of agents.
        agents: usize,
    },
    /// A directed graph without a spanning tree.
    #[error("the directed graph has no spanning tree: no agent's information reaches every other agent")]
    NoSpanningTree,
}

/// A validated communication graph.
#[derive(Debug, Clone)]
pub struct Graph {
    topology: Topology,
    agents: usize,
    links: Vec<Link>,
    /// Undirected edges `(u, v)`, `u < v`: all edges for undirected graphs,
    /// the follower edges for leader-follower graphs, empty for directed.
    edges: Vec<(usize, usize)>,
    /// Pinned followers (leader-follower only).
    pinned: Vec<usize>,
}

impl Graph {
    /// An undirected graph from 0-based edges (`index` order is kept for
    /// messages). Checks range, self-loops, repeats and connectivity.
    pub fn undirected(agents: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        let g = Self::undirected_any(agents, edges)?;
        g.check_connected()?;
        Ok(g)
    }

    /// [`Graph::undirected`] without the connectivity check: the graph of
    /// one mode of a switching network, which may fall apart while the
    /// network as a whole still reaches consensus.
    pub fn undirected_any(agents: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        if agents == 0 {
            return Err(GraphError::NoAgents);
        }
        let edges = check_undirected(agents, edges)?;
        Ok(Self::from_parts(Topology::Undirected, agents, edges, Vec::new()))
    }

    /// A leader-follower graph: `follower_edges` among agents `1..agents`
    /// (0-based, the leader is 0), and the pinned followers.
    pub fn leader_follower(
        agents: usize,
        follower_edges: &[(usize, usize)],
        pinned: &[usize],
    ) -> Result<Self, GraphError> {
        let g = Self::leader_follower_any(agents, follower_edges, pinned)?;
        if let Some(unreached) = g.unreachable_from(0) {
            return Err(GraphError::LeaderNotRoot {
                unreached: unreached + 1,
            });
        }
        Ok(g)
    }

    /// [`Graph::leader_follower`] without the check that the leader reaches
    /// every follower (a mode of a switching network).
    pub fn leader_follower_any(
        agents: usize,
        follower_edges: &[(usize, usize)],
        pinned: &[usize],
    ) -> Result<Self, GraphError> {
        if agents < 2 {
            return Err(GraphError::NoAgents);
        }
        let edges = check_undirected(agents, follower_edges)?;
        let mut seen = HashSet::new();
        for (index, &p) in pinned.iter().enumerate() {
            if p == 0 || p >= agents {
                return Err(GraphError::BadPinned { agent: p + 1, agents });
            }
            if !seen.insert(p) {
                return Err(GraphError::Repeated {
                    index,
                    from: 1,
                    to: p + 1,
                });
            }
        }
        if let Some(&(u, _)) = edges.iter().find(|e| e.0 == 0) {
            // The leader has no undirected edges; callers turn edges to the
            // leader into pins before this point.
            return Err(GraphError::BadPinned { agent: u + 1, agents });
        }
        let mut pinned = pinned.to_vec();
        pinned.sort_unstable();
        Ok(Self::from_parts(Topology::LeaderFollower, agents, edges, pinned))
    }

    /// A directed graph from 0-based links `(from, to)`.
    pub fn directed(agents: usize, arcs: &[(usize, usize)]) -> Result<Self, GraphError> {
        let g = Self::directed_any(agents, arcs)?;
        if !g.has_spanning_tree() {
            return Err(GraphError::NoSpanningTree);
        }
        Ok(g)
    }

    /// [`Graph::directed`] without the spanning-tree check (a mode of a
    /// switching network).
    pub fn directed_any(agents: usize, arcs: &[(usize, usize)]) -> Result<Self, GraphError> {
        if agents == 0 {
            return Err(GraphError::NoAgents);
        }
        let mut seen = HashSet::new();
        let mut links = Vec::with_capacity(arcs.len());
        for (index, &(from, to)) in arcs.iter().enumerate() {
            check_range(index, from, agents)?;
            check_range(index, to, agents)?;
            if from == to {
                return Err(GraphError::SelfLoop {
                    index,
                    agent: from + 1,
                });
            }
            if !seen.insert((from, to)) {
                return Err(GraphError::Repeated {
                    index,
                    from: from + 1,
                    to: to + 1,
                });
            }
            links.push(Link { to, from });
        }
        links.sort_unstable();
        Ok(Graph {
            topology: Topology::Directed,
            agents,
            links,
            edges: Vec::new(),
            pinned: Vec::new(),
        })
    }

    fn from_parts(topology: Topology, agents: usize, edges: Vec<(usize, usize)>, pinned: Vec<usize>) -> Self {
        let mut links = Vec::with_capacity(2 * edges.len() + pinned.len());
        for &(u, v) in &edges {
            links.push(Link { to: u, from: v });
            links.push(Link { to: v, from: u });
        }
        for &p in &pinned {
            links.push(Link { to: p, from: 0 });
        }
        links.sort_unstable();
        Graph {
            topology,
            agents,
            links,
            edges,
            pinned,
        }
    }

    /// The topology.
    pub fn topology(&self) -> Topology {
        self.topology
    }

    /// Number of agents `N` (leader included).
    pub fn agents(&self) -> usize {
        self.agents
    }

    /// All directed links, sorted by receiver then sender.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Undirected edges (`u < v`, 0-based): all edges of an undirected graph,
    /// the follower edges of a leader-follower graph, none for directed.
    pub fn edges(&self) -> &[(usize, usize)] {
        &self.edges
    }

    /// Pinned followers (0-based).
    pub fn pinned(&self) -> &[usize] {
        &self.pinned
    }

    /// In-neighbour lists: `neighbors()[i]` are the agents `i` receives from.
    pub fn in_neighbors(&self) -> Vec<Vec<usize>> {
        let mut nb = vec![Vec::new(); self.agents];
        for l in &self.links {
            nb[l.to].push(l.from);
        }
        nb
    }

    /// Out-neighbour lists: `out_neighbors()[j]` are the agents that receive from `j`.
    pub fn out_neighbors(&self) -> Vec<Vec<usize>> {
        let mut out = vec![Vec::new(); self.agents];
        for l in &self.links {
            out[l.from].push(l.to);
        }
        out
    }

    /// The Laplacian `L = D − 𝒜` as a sparse matrix (symmetric for undirected
    /// graphs; general otherwise).
    pub fn laplacian(&self) -> SparseMatrix {
        SparseMatrix::laplacian(self.agents, &self.links)
    }

    /// The matrix whose extreme eigenvalues enter the theorems: `L` for
    /// undirected graphs, `L₁` (followers' block, pinning included) for
    /// leader-follower graphs.
    pub fn theorem_matrix(&self) -> SparseMatrix {
        let l = self.laplacian();
        match self.topology {
            Topology::LeaderFollower => l.drop_first(),
            _ => l,
        }
    }

    /// The agent that cannot be reached from `root` along links, if any.
    fn unreachable_from(&self, root: usize) -> Option<usize> {
        let reached = bfs(&self.out_neighbors(), root);
        reached.iter().position(|&r| !r)
    }

    fn check_connected(&self) -> Result<(), GraphError> {
        let nb = self.in_neighbors();
        let reached = bfs(&nb, 0);
        if let Some(unreached) = reached.iter().position(|&r| !r) {
            // Count components, each agent marked once.
            let mut comp = vec![false; self.agents];
            let mut components = 0;
            for root in 0..self.agents {
                if !comp[root] {
                    components += 1;
                    mark_reachable(&nb, root, &mut comp);
                }
            }
            return Err(GraphError::Disconnected {
                unreached: unreached + 1,
                components,
            });
        }
        Ok(())
    }

    /// Whether some agent's information reaches every agent (a directed
    /// spanning tree exists). Linear time: searching from every agent not yet
    /// reached, the root of the last search is reached by nothing outside
    /// that search, so it is the only candidate root.
    pub fn has_spanning_tree(&self) -> bool {
        let n = self.agents;
        let out = self.out_neighbors();
        let mut visited = vec![false; n];
        let mut last = 0;
        for s in 0..n {
            if visited[s] {
                continue;
            }
            mark_reachable(&out, s, &mut visited);
            last = s;
        }
        bfs(&out, last).iter().all(|&r| r)
    }
}

fn bfs(adj: &[Vec<usize>], root: usize) -> Vec<bool> {
    let mut seen = vec![false; adj.len()];
    mark_reachable(adj, root, &mut seen);
    seen
}

/// Marks every agent reachable from `root` along `adj` that is not yet
/// marked (breadth first); `root` itself is marked.
fn mark_reachable(adj: &[Vec<usize>], root: usize, seen: &mut [bool]) {
    let mut queue = VecDeque::from([root]);
    seen[root] = true;
    while let Some(v) = queue.pop_front() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                queue.push_back(w);
            }
        }
    }
}

fn check_range(index: usize, agent: usize, agents: usize) -> Result<(), GraphError> {
    if agent >= agents {
        return Err(GraphError::AgentOutOfRange {
            index,
            agent: agent + 1,
            agents,
        });
    }
    Ok(())
}

fn check_undirected(agents: usize, edges: &[(usize, usize)]) -> Result<Vec<(usize, usize)>, GraphError> {
    let mut seen = HashSet::with_capacity(edges.len());
    let mut out = Vec::with_capacity(edges.len());
    for (index, &(u, v)) in edges.iter().enumerate() {
        check_range(index, u, agents)?;
        check_range(index, v, agents)?;
        if u == v {
            return Err(GraphError::SelfLoop { index, agent: u + 1 });
        }
        let e = if u < v { (u, v) } else { (v, u) };
        if !seen.insert(e) {
            return Err(GraphError::Repeated {
                index,
                from: u + 1,
                to: v + 1,
            });
        }
        out.push(e);
    }
    Ok(out)
}

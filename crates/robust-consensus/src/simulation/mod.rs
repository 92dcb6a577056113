//! Monte Carlo simulation of the protocol over random channels.
//!
//! Each run evolves `x_i(k+1) = A x_i(k) + B u_i(k)` with
//!
//! ```text
//! u_i(k) = (1 + Δ̃_i(k)) · α Σ_j a_ij g_ij(k) K (x_i(k) − x_j(k))      (signals)
//! ```
//!
//! where `g_ij` is the link gain drawn from the link's [`ChannelModel`]
//! (under reciprocal coupling one draw per undirected edge and step, used by
//! both directions), `Δ̃_i ~ N(0, σ̃_i²)` the input channel (Section 5;
//! NOTES.md §8: it multiplies the whole computed input), and for
//! leader-follower graphs the leader (agent 1) has no input.
//!
//! # Where things are
//!
//! | file | what |
//! |---|---|
//! | `mod.rs` | [`Simulator`] (a scenario compiled into link tables and a kernel choice), [`RunOptions`], the block loop of [`Simulator::run`], [`run_seed`] |
//! | [`sampler`](Sampler) | the channel models' samplers (one gain per draw) |
//! | `scalar.rs` | the scalar reference kernel: any `m`, any model; the kernel every fast one is tested against |
//! | `lane_kernel.rs` | the lane kernels: 8 runs side by side, one fused pass per step (their instruction-set test: `tests/building_blocks.rs`, through the hidden `testing` hooks) |
//! | `lane_multi.rs` | the lane pass of multi-input agents (`2 ≤ m ≤ 8`), with its AVX-512 chunks (`n ≤ 8`, `m ≤ 3`) |
//! | `isa.rs` | instruction-set detection and the AVX-512 link routines (on graphs without a band: eight agents' sums side by side where their degrees are equal, else four, masked; a chunk of one degree without a test per group) |
//! | `modes.rs` | Markov switching in the lane kernels: the modes' links merged into one table, masked per lane by each lane's mode |
//! | `band.rs` | band detection of the link tables (contiguous neighbours), and the chunks whose agents have one degree |
//! | `order.rs` | the traversal order (Cuthill–McKee) in which the one-input AVX-512 pass computes the link sums where the numbering scatters linked agents; the step and every output keep the user's numbering |
//! | `tiles.rs` | the tile scheduler: tiles of agents shared by two threads, sums in tile order |
//! | `relay.rs` | the handshake with the helper thread of a lane block |
//! | [`lanes`] | the lane generators: xoshiro per lane, ziggurat normals, the aggregated draw; the lane buffers on cache-line boundaries (`Lines`) |
//! | [`stats`] | `D(k)`, its standard error and batch-means interval, relative states, divergence |
//! | [`output`] | the CSV files and `summary.json` |
//!
//! # Determinism
//!
//! Run `r` draws from its own generator (xoshiro256++), seeded from
//! `(seed, r)` only, in a fixed order: first the random initial state (if
//! any), then per step, in the scalar kernel, the link gains in link order
//! (or edge order) and per agent the aggregated normal or input gain; in
//! the lane kernels ([`lanes`]: up to 8 inputs, Gaussian aggregated,
//! dropout or noise-free links) each tile of 256 agents (below) draws from
//! its own generator (tile 0 seeded from `(seed, r)`, tile `t ≥ 1` from
//! that seed and `t`, the random initial state from tile 0's), per chunk
//! of 64 agents the chunk's aggregated normals (`m` per agent, agent by
//! agent), then its input normals, then the dropout draws link by link
//! (where a tile has only aggregated normals to draw, all of its chunks'
//! are drawn at once: the same sequence, with the ziggurat's table kept in
//! L1). Normals are drawn by the ziggurat
//! method in the lane kernels and
//! by `rand_distr`'s in the scalar one. Runs are grouped in blocks of
//! [`RUNS_PER_BLOCK`] consecutive runs; blocks run in parallel and their
//! statistics are merged in block order, so the result is bit-identical for
//! any number of threads.
//!
//! # The lane kernels
//!
//! One pass over the agents per step, in place: for agent `i` it adds
//! `‖xᵢ(k) − x̄(k)‖²` to `D(k)` (the centre `x̄(k)` from the column sums left
//! by the previous pass), forms `uᵢ(k)` from `y = αK x(k)` of the
//! neighbours, writes `xᵢ(k+1)` over `xᵢ(k)`, and stores `αK xᵢ(k+1)` in a
//! second `y` buffer and its share of the column sums of `x(k+1)`. So the
//! state is read and written once per step, and the two `y` buffers
//! alternate. Divergence of `x(k)` is known after the pass; the states of
//! recorded steps are copied tile by tile as the pass overwrites them, and
//! the tiles of the next pass add their relative states in for the runs
//! still alive. The size tested for divergence is
//! `D + N‖c‖²` (`‖x‖²` for the mean centre), so the pass sums only `D`.
//!
//! The agents are cut in tiles of 256 (`TILE`), each summing its share
//! of `D` and of the column sums, added in tile order afterwards. With two
//! or more threads and two or more tiles, a helper thread shares the
//! passes of a block: the block's thread takes its tiles one at a time
//! from the front and the helper from the back, from one shared counter
//! (a spin handshake per pass): two threads share every block to the end
//! of every pass whatever their speeds, and each thread keeps nearly the
//! same half of the state in its core's cache. Sharing costs traffic
//! between the cores (the neighbours' `y` written by the other one at
//! the previous pass), so blocks run alone, one per thread, while there
//! is a block for every thread, and only the last ones, fewer than the
//! threads, get a helper ⌊threads/2⌋ at a time: 40 runs (5 blocks of 8)
//! on two threads are two rounds of two blocks alone and one shared
//! block (bench-regular 15 % faster than sharing all five, bench-ring
//! unchanged). The bits are the same either way. For the aggregated Gaussian kernel with a
//! state of dimension 1 to 4 the pass is written with AVX-512 intrinsics
//! (the same operations in the same order as the generic code; the
//! instruction-set test compares them) and unrolls the links of agents of
//! degree up to 8. On a band graph (agent `i` hearing `i ± 1, …, i ± K`,
//! `K ≤ 4`: ring lattices, cycles, paths) under one link variance, the
//! chunks whose agents all have the band read the neighbours at fixed
//! distances, without the index of each link (11 % off the bench ring).
//! A Markov-switching network (`[markov]`) runs in the lane kernels on
//! the union of its modes' links, each link's adds masked to the lanes
//! whose mode has it (`modes.rs`: up to 8 inputs, one variance or delivery
//! per mode or variances per link, Gaussian or dropout in each mode, input
//! channels common or per mode), else in the scalar kernel, each step with that step's mode's tables.
//! The mode chain of run `r` is drawn from its own generator seeded from
//! `(seed, r)` in either kernel.
//! Multi-input agents (`lane_multi.rs`) keep `y = αK x` as `m` vectors per
//! agent; their AVX-512 chunks (Gaussian and dropout, `n ≤ 8`, `m ≤ 3`)
//! skip the zero entries of `A`, `B` and `αK` (as the generic code does) and
//! prefetch the neighbours' inputs two agents ahead.
//!
//! The arithmetic of a step is fixed operation by operation, so that every
//! build gives the same bits: the link sums of [`lanes::aggregated`] (under
//! one variance for all links, `σ²·Σⱼ cⱼ²`, one multiply per agent), the
//! input gain `fma(σ̃ᵢ, z̃ᵢ, 1)`, `D` by `fma(e, e, D)`, and `A xᵢ + B uᵢ`
//! and `αK xᵢ` row by row as `r₀x₀`, then `fma(rₜ, xₜ, ·)`, then
//! `fma(bᵣ, uᵢ, ·)` (`gain`). Fused multiply-adds cut the floating-point
//! operations of the pass by about 40 % (10 % off the whole benchmark run);
//! on a processor without FMA the baseline build computes them exactly in
//! software (slowly).
//!
//! # Aggregated Gaussian noise
//!
//! For independent Gaussian links and single-input agents,
//! `Σ_j σ_ij z_ij c_ij` with `c_ij = K(x_i − x_j)` is, given the state,
//! a normal of variance `Σ_j σ_ij² c_ij²`, independent across receivers: one
//! normal per agent and step gives exactly the same law of the whole process
//! as one per link ([`NoiseSampling::Aggregated`], the default where it
//! applies). [`NoiseSampling::PerLink`] draws every link.
//!
//! With `m ≥ 2` inputs, `c_ij = K(x_i − x_j) ∈ ℝᵐ` and the link noise
//! `Σ_j σ_ij z_ij c_ij` is, given the state, a Gaussian vector of covariance
//! `C_i = Σ_j σ_ij² c_ij c_ijᵀ`: it is drawn as `L_i z_i` with `L_i L_iᵀ = C_i`
//! (Cholesky) and `m` normals per agent ([`lanes::aggregated_multi`]). `C_i`
//! is singular when agent `i` has fewer than `m` neighbours, or when their
//! differences are collinear, or when `K` leaves inputs equal: a pivot at or
//! below `1e-12` of its diagonal entry ([`lanes::PIVOT_TOLERANCE`]) is taken
//! as zero with its column, which is exact when the pivot is zero up to
//! rounding and otherwise drops a variance below `1e-12` relative in that
//! direction. The tests compare the two samplings with each other and with
//! the exact `D(k)` for `m = 3`, and the rank-deficient case (a path) with
//! the exact `D(k)`.
//!
//! # Statistics
//!
//! See [`stats`]: the mean-square disagreement `D(k)` with its standard error
//! and a batch-means interval, the averaged relative states, divergence.

pub mod lanes;
pub mod output;
pub mod plan;
mod relay;
pub mod stats;

mod band;
mod isa;
mod lane_kernel;
mod lane_multi;
mod modes;
mod order;
mod sampler;
mod scalar;
mod tiles;

use std::time::Instant;

use rand::{Rng, RngCore, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use crate::channel::{ChannelModel, Coupling};
use crate::design::Design;
use crate::graph::Topology;
use crate::limits::{self, OutOfMemory};
use crate::scenario::{InitialState, Scenario};
use band::band_of;
use isa::Isa;
#[cfg(target_arch = "x86_64")]
use isa::*;
use lane_kernel::*;
use lane_multi::MultiRows;
use modes::{LaneModes, LaneStep};
use relay::Relay;
pub use sampler::Sampler;
pub use stats::{RunRecord, SimulationResult, Statistics};
use tiles::*;

/// Runs per block: the unit of parallel work and of statistics merging
/// (one lane group of the vectorised kernels).
pub const RUNS_PER_BLOCK: usize = lanes::LANES;

/// A state whose size `D + N‖c‖²` (the scalar kernel's `disagreement`; `‖x‖²`
/// for the mean centre) exceeds this (norm 1e100), or is not finite, has
/// diverged.
pub const DIVERGENCE_NORM2: f64 = 1e200;

/// How Gaussian link noise is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseSampling {
    /// One normal per agent and step where that gives the same law
    /// (independent Gaussian links, single input); per link otherwise.
    #[default]
    Aggregated,
    /// One draw per link (per edge under reciprocal coupling) and step.
    PerLink,
}

/// What to simulate: runs, steps, seed and options.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Number of runs `R ≥ 1`.
    pub runs: usize,
    /// Steps `T ≥ 1`.
    pub steps: usize,
    /// Seed.
    pub seed: u64,
    /// Initial states.
    pub x0: InitialState,
    /// Gaussian noise sampling.
    pub sampling: NoiseSampling,
    /// Keep the full sample paths of the first runs.
    pub save_runs: usize,
    /// Record the averaged relative states at every `stride`-th step (≥ 1).
    pub relative_stride: usize,
    /// Let two threads share each lane block (a helper thread per block,
    /// module docs) when the pool has two or more. Off where the caller
    /// already runs simulations in parallel (a sweep's points), so that no
    /// extra threads compete for the cores. The bits are the same either way.
    pub helper_threads: bool,
    /// Set from another thread to stop the runs early: [`Simulator::run`]
    /// then returns [`RunError::Stopped`] within a few steps of every block
    /// in flight (the Python module's Ctrl-C). `None`: run to the end.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

/// Why [`Simulator::run`] returned no result.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunError {
    /// A big buffer could not be allocated.
    #[error(transparent)]
    OutOfMemory(#[from] OutOfMemory),
    /// [`RunOptions::stop`] was set.
    #[error("stopped on request")]
    Stopped,
}

impl RunOptions {
    /// The settings of a scenario's `[simulation]` section, with the
    /// relative states recorded at a stride that keeps their table below
    /// [`output::RELATIVE_VALUES_LIMIT`] values.
    pub fn from_scenario(s: &Scenario) -> Self {
        let set = &s.simulation;
        RunOptions {
            runs: set.runs,
            steps: set.steps,
            seed: set.seed,
            x0: set.x0.clone(),
            sampling: NoiseSampling::default(),
            save_runs: 0,
            relative_stride: output::relative_stride(s.graph.agents(), s.agent.states(), set.steps),
            helper_threads: true,
            stop: None,
        }
    }

    /// Whether [`RunOptions::stop`] is set (checked every
    /// [`STOP_CHECK_STEPS`] steps by the kernels).
    pub fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
    }
}

/// Hooks of the instruction-set test (tests/building_blocks.rs): not part
/// of the API.
#[doc(hidden)]
pub mod testing {
    pub use super::isa::Isa;
    use super::*;

    /// One lane block of `runs` in the lane kernels compiled for `isa`
    /// (no helper thread).
    ///
    /// # Errors
    /// As [`Simulator::run`].
    pub fn lane_block(
        sim: &Simulator,
        isa: Isa,
        runs: std::ops::Range<usize>,
        opts: &RunOptions,
        recorded: &[usize],
        relative: &mut [f64],
    ) -> Result<Vec<RunRecord>, OutOfMemory> {
        sim.lane_block_with(isa, runs, opts, recorded, relative, None)
    }

    /// What the lane kernels made of a scenario.
    #[derive(Debug)]
    pub struct Facts {
        /// Whether the lane kernels run it.
        pub vectorised: bool,
        /// The band's `K` (0: none) and which chunks have it.
        pub band: usize,
        pub banded: Vec<bool>,
        /// Switching in the lanes with a variance per union link and mode.
        pub mode_link_var: bool,
        /// One variance for every link.
        pub uniform_var: bool,
        /// Each agent's number of incoming links.
        pub degrees: Vec<usize>,
        /// The traversal order in which the one-input AVX-512 pass
        /// computes the link sums (`order.rs`), empty where none is used.
        pub order: Vec<u32>,
    }

    /// The facts of `sim`.
    pub fn facts(sim: &Simulator) -> Facts {
        Facts {
            vectorised: sim.vectorised(),
            band: sim.band,
            banded: sim.banded.clone(),
            mode_link_var: sim.lane_modes.as_ref().is_some_and(|m| !m.link_var.is_empty()),
            uniform_var: sim.uniform_var.is_some(),
            degrees: sim.in_start.windows(2).map(|w| w[1] - w[0]).collect(),
            order: sim.order.clone(),
        }
    }
}

/// The kernels look at [`RunOptions::stop`] every this many steps.
pub const STOP_CHECK_STEPS: usize = 16;

/// The inner loop chosen for a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// No link noise: `g = μ` deterministic.
    Deterministic,
    /// One normal per agent (module docs).
    AggregatedGaussian,
    /// Every link Bernoulli with one threshold, independent.
    Dropout,
    /// Any model, one draw per channel.
    General,
}

/// A scenario compiled for simulation.
#[derive(Debug, Clone)]
pub struct Simulator {
    agents: usize,
    n: usize,
    m: usize,
    /// `A`, row-major `n × n`.
    a: Vec<f64>,
    /// `B`, row-major `n × m`.
    b: Vec<f64>,
    /// `α K`, row-major `m × n`.
    ak: Vec<f64>,
    /// The rows of `A`, `B` and `αK` without their zeros (the multi-input
    /// lane pass; empty for one input).
    multi: MultiRows,
    /// Incoming links of agent `i`: `in_start[i]..in_start[i + 1]`.
    in_start: Vec<usize>,
    in_from: Vec<u32>,
    /// `in_from` times [`lanes::LANES`], with one input under aggregated
    /// Gaussian links (else empty): where each link's `y` starts in a lane
    /// block, counted in `f64`, so that the AVX-512 link sums address it
    /// without a shift ([`isa::grouped_links_avx512`]).
    in_lines: Vec<u32>,
    /// The channel (draw slot) of each incoming link.
    in_slot: Vec<u32>,
    /// `μ_ij` of each incoming link (the deterministic kernel).
    in_mean: Vec<f64>,
    /// `σ_ij²` of each incoming link (the aggregated kernel).
    in_var: Vec<f64>,
    /// The one `σ²` of every link, when they are all equal (the aggregated
    /// kernel then multiplies by it once per agent: [`lanes::aggregated`]).
    uniform_var: Option<f64>,
    /// `K` when the links of most agents are a band, `i` hearing exactly
    /// `i − K, …, i − 1, i + 1, …, i + K` (ring lattices, cycles and paths
    /// away from their ends), under one link variance; 0 otherwise.
    band: usize,
    /// Whether every agent of chunk `q` (agents `q·CHUNK` on) has exactly
    /// those links (empty when `band` is 0).
    banded: Vec<bool>,
    /// The one degree of every agent of chunk `q` where they have one
    /// (at most 8), else 0 ([`band::chunk_degrees`]; filled for the
    /// one-input AVX-512 pass of aggregated Gaussian links only).
    chunk_degree: Vec<u8>,
    /// The order in which the one-input AVX-512 pass computes the link
    /// sums, where it brings linked agents much closer together than the
    /// numbering does (`order.rs`); empty otherwise.
    order: Vec<u32>,
    /// The links of the agents in that order, as `in_start`, `in_from`
    /// and `in_var` (each agent's in the same order): read one after the
    /// other by the pass that follows the order.
    ordered: order::OrderedLinks,
    /// The sampler of each channel (slot).
    slot_sampler: Vec<Sampler>,
    /// Input-channel standard deviations `σ̃_i` (empty: no input noise).
    input_sd: Vec<f64>,
    kernel: Kernel,
    /// Dropout kernel's threshold.
    dropout_threshold: u64,
    leader_follower: bool,
    links: usize,
    per_link_possible: bool,
    /// The modes of a Markov-switching network (`[markov]`): one compiled
    /// network per mode, run by the scalar kernel ([`Switching`]).
    switching: Option<Box<Switching>>,
    /// Markov switching in the lane kernels: the modes of each union link
    /// of `in_from` (`modes.rs`); `None` where the scalar kernel runs the
    /// modes.
    lane_modes: Option<Box<LaneModes>>,
}

impl Simulator {
    /// Compiles a scenario with its designed protocol.
    pub fn new(s: &Scenario, design: &Design, sampling: NoiseSampling) -> Self {
        let (n, m) = (s.agent.states(), s.agent.inputs());
        let agents = s.graph.agents();
        let rows = |mat: &crate::linalg::Matrix, scale: f64| -> Vec<f64> {
            let mut v = Vec::with_capacity(mat.nrows() * mat.ncols());
            for i in 0..mat.nrows() {
                for j in 0..mat.ncols() {
                    v.push(scale * mat[(i, j)]);
                }
            }
            v
        };
        let links = s.graph.links();
        let ch = &s.channels;
        // Channels: one per link, or one per undirected edge (reciprocal).
        let reciprocal = ch.coupling() == Coupling::Reciprocal;
        let mut slot_of_link = vec![0u32; links.len()];
        let mut slot_sampler = Vec::new();
        for (li, l) in links.iter().enumerate() {
            // The reverse link shares its slot when it comes first.
            if reciprocal {
                let rev = crate::graph::Link {
                    to: l.from,
                    from: l.to,
                };
                if let Ok(ri) = links.binary_search(&rev)
                    && ri < li
                {
                    slot_of_link[li] = slot_of_link[ri];
                    continue;
                }
            }
            slot_of_link[li] = slot_sampler.len() as u32;
            slot_sampler.push(Sampler::of(&ch.models()[ch.link_model()[li] as usize]));
        }
        let mut in_start = vec![0usize; agents + 1];
        for l in links {
            in_start[l.to + 1] += 1;
        }
        for i in 0..agents {
            in_start[i + 1] += in_start[i];
        }
        // Links are sorted by (to, from): already grouped by receiver.
        let in_from: Vec<u32> = links.iter().map(|l| l.from as u32).collect();
        let in_slot = slot_of_link.clone();
        let in_mean = ch.link_mean().to_vec();
        let in_var: Vec<f64> = ch.link_variance().to_vec();
        let uniform_var = match in_var.first() {
            Some(&v) if in_var.iter().all(|&w| w.to_bits() == v.to_bits()) => Some(v),
            _ => None,
        };
        let input_sd: Vec<f64> = if ch.has_input_noise() {
            ch.input_variance().iter().map(|v| v.sqrt()).collect()
        } else {
            Vec::new()
        };
        let models = ch.models();
        let used =
            |f: &dyn Fn(&ChannelModel) -> bool| ch.link_model().iter().all(|&i| f(&models[i as usize]));
        let all_gaussian = used(&|m| matches!(m, ChannelModel::Gaussian { .. }));
        let noiseless = ch.link_variance().iter().all(|&v| v == 0.0);
        let first = models
            .get(ch.link_model().first().copied().unwrap_or(0) as usize)
            .copied();
        let one_dropout = match first {
            Some(ChannelModel::Dropout { delivery }) => {
                used(&|m| *m == ChannelModel::Dropout { delivery }) && delivery < 1.0
            }
            _ => false,
        };
        // The lane kernels take up to `MAX_INPUTS` inputs.
        let lanes_fit = m <= lanes::MAX_INPUTS;
        let kernel = if noiseless && ch.is_white() {
            Kernel::Deterministic
        } else if all_gaussian && !reciprocal && lanes_fit && sampling == NoiseSampling::Aggregated {
            Kernel::AggregatedGaussian
        } else if one_dropout && !reciprocal && lanes_fit {
            Kernel::Dropout
        } else {
            Kernel::General
        };
        let dropout_threshold = match first {
            Some(ChannelModel::Dropout { delivery }) => (delivery * 4294967296.0) as u64,
            _ => 0,
        };
        let (band, banded) = if kernel == Kernel::AggregatedGaussian && uniform_var.is_some() {
            band_of(&in_start, &in_from)
        } else {
            (0, Vec::new())
        };
        // The AVX-512 one-input chunks (n ≤ 4) are the ones that use it.
        let order = if kernel == Kernel::AggregatedGaussian && m == 1 && (1..=4).contains(&n) && band == 0 {
            order::traversal_order(&in_start, &in_from).unwrap_or_default()
        } else {
            Vec::new()
        };
        let in_lines = if kernel == Kernel::AggregatedGaussian && m == 1 {
            lanes::lines_of(&in_from)
        } else {
            Vec::new()
        };
        let chunk_degree = if in_lines.is_empty() {
            Vec::new()
        } else {
            band::chunk_degrees(&in_start)
        };
        // (An order is found only where `in_lines` is filled.)
        let ordered = order::OrderedLinks::of(&order, &in_start, &in_lines, &in_var);
        let (a, b, ak) = (
            rows(&s.agent.a, 1.0),
            rows(&s.agent.b, 1.0),
            rows(&design.k, design.alpha),
        );
        let multi = if m > 1 {
            MultiRows::new(&a, &b, &ak, n, m)
        } else {
            MultiRows::default()
        };
        Simulator {
            agents,
            n,
            m,
            a,
            b,
            ak,
            multi,
            in_start,
            in_from,
            in_lines,
            in_slot,
            in_mean,
            in_var,
            uniform_var,
            band,
            banded,
            chunk_degree,
            ordered,
            order,
            slot_sampler,
            input_sd,
            kernel,
            dropout_threshold,
            leader_follower: s.graph.topology() == Topology::LeaderFollower,
            links: links.len(),
            per_link_possible: all_gaussian && !reciprocal && lanes_fit,
            switching: None,
            lane_modes: None,
        }
        .with_modes(s, design, sampling)
    }

    /// With `[markov]`: one compiled network per mode, the chain's
    /// cumulative rows, and the mean number of links (stationary weights).
    fn with_modes(mut self, s: &Scenario, design: &Design, sampling: NoiseSampling) -> Self {
        let Some(sw) = &s.markov else { return self };
        let modes: Vec<Simulator> = sw
            .modes
            .iter()
            .map(|m| {
                let mut one = s.clone();
                one.graph = m.graph.clone();
                one.channels = m.channels.clone();
                one.markov = None;
                Simulator::new(&one, design, sampling)
            })
            .collect();
        let cdf = |row: &[f64]| -> Vec<f64> {
            let mut acc = 0.0;
            row.iter()
                .map(|p| {
                    acc += p;
                    acc
                })
                .collect()
        };
        let pi = sw.stationary();
        self.links = modes
            .iter()
            .zip(&pi)
            .map(|(m, p)| p * m.links as f64)
            .sum::<f64>()
            .round() as usize;
        self.per_link_possible = false;
        let lanes = self.with_lane_modes(&modes);
        Simulator {
            switching: Some(Box::new(Switching {
                transition: sw.transition.iter().map(|r| cdf(r)).collect(),
                initial: cdf(&sw.initial),
                modes,
            })),
            ..lanes
        }
    }

    /// Directed links updated per step (a switching network: the mean over
    /// the modes weighted by the stationary distribution).
    pub fn links(&self) -> usize {
        self.links
    }

    /// The name of the inner loop, for the summary.
    pub fn kernel_name(&self) -> &'static str {
        if self.switching.is_some() {
            return match (&self.lane_modes, self.kernel) {
                (None, _) => "Markov switching: the scalar kernel of each step's mode",
                (Some(_), Kernel::Dropout) => {
                    "Markov switching: bernoulli dropout on each lane's mode's links"
                }
                (Some(lm), _) if lm.dropout_modes != 0 => {
                    "Markov switching: gaussian or bernoulli dropout, by each lane's mode, on its links"
                }
                (Some(_), _) => "Markov switching: aggregated gaussian on each lane's mode's links",
            };
        }
        match self.kernel {
            Kernel::Deterministic => "deterministic (no link noise)",
            Kernel::AggregatedGaussian => "aggregated gaussian (one normal per agent and step)",
            Kernel::Dropout => "bernoulli dropout (one 32-bit uniform per link and step)",
            Kernel::General => "per-channel draws",
        }
    }

    /// Whether [`NoiseSampling`] makes a difference for this scenario.
    pub fn sampling_applies(&self) -> bool {
        self.per_link_possible
    }

    /// Runs the Monte Carlo; `progress` is called with the number of runs
    /// finished (from any thread).
    ///
    /// # Errors
    ///
    /// [`RunError::OutOfMemory`] when a big buffer (states, recorded
    /// statistics) cannot be allocated: every one is reserved fallibly, so
    /// an estimate that was too low ends in an error, not an abort.
    /// [`RunError::Stopped`] when [`RunOptions::stop`] was set.
    pub fn run(
        &self,
        opts: &RunOptions,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<SimulationResult, RunError> {
        let start = Instant::now();
        let stride = opts.relative_stride.max(1);
        let recorded: Vec<usize> = (0..=opts.steps).step_by(stride).collect();
        let mut stats = Statistics::new(opts.runs, opts.steps, self.agents, self.n, recorded.clone());
        if let Some(sw) = &self.switching {
            stats.count_modes(sw.modes.len());
        }
        let blocks = opts.runs.div_ceil(RUNS_PER_BLOCK);
        // Blocks run alone on a thread each while there is a block for
        // every thread (twice as many blocks as threads a wave): a block's
        // state then stays in one core's cache. The last blocks, fewer than
        // the threads, get a helper thread each where a lane block has two
        // or more tiles (`lane_block_with`), ⌊threads/2⌋ at a time, so that
        // no core idles at the end (module docs).
        let threads = rayon::current_num_threads();
        let can_help = opts.helper_threads && self.vectorised() && self.tiles() >= 2 && threads >= 2;
        let alone = if can_help {
            blocks - blocks % threads
        } else {
            blocks
        };
        let done = std::sync::atomic::AtomicUsize::new(0);
        let mut saved = Vec::new();
        let mut b0 = 0;
        while b0 < blocks {
            if opts.stopped() {
                return Err(RunError::Stopped);
            }
            let helped = b0 >= alone;
            let (wave, end) = if helped {
                (threads / 2, blocks)
            } else {
                ((threads * 2).max(1), alone)
            };
            let b1 = (b0 + wave).min(end);
            let parts: Vec<Result<BlockResult, OutOfMemory>> = (b0..b1)
                .into_par_iter()
                .map(|b| {
                    if opts.stopped() {
                        return Ok(BlockResult {
                            runs: Vec::new(),
                            relative: Vec::new(),
                        });
                    }
                    let r0 = b * RUNS_PER_BLOCK;
                    let r1 = (r0 + RUNS_PER_BLOCK).min(opts.runs);
                    let res = self.block(r0..r1, opts, &recorded, helped);
                    let d = done.fetch_add(r1 - r0, std::sync::atomic::Ordering::Relaxed) + r1 - r0;
                    progress(d);
                    res
                })
                .collect();
            // A stopped block's records are cut short: merge none of them.
            if opts.stopped() {
                return Err(RunError::Stopped);
            }
            for part in parts {
                let part = part?;
                stats.merge_relative(&part.relative);
                for rec in part.runs {
                    stats.add_run(&rec);
                    if rec.run < opts.save_runs {
                        saved.push(rec);
                    }
                }
            }
            b0 = b1;
        }
        let wall = start.elapsed().as_secs_f64();
        Ok(stats.finish(
            saved,
            wall,
            self.links as f64 * opts.runs as f64 * opts.steps as f64,
        ))
    }

    fn block(
        &self,
        runs: std::ops::Range<usize>,
        opts: &RunOptions,
        recorded: &[usize],
        helped: bool,
    ) -> Result<BlockResult, OutOfMemory> {
        let (na, n) = (self.agents, self.n);
        let mut relative = limits::filled(recorded.len() * na * n, 0.0, "the recorded relative states")?;
        if self.vectorised() {
            let out = self.lane_block(runs, opts, recorded, &mut relative, helped)?;
            return Ok(BlockResult { runs: out, relative });
        }
        let mut out = Vec::with_capacity(runs.len());
        for r in runs {
            out.push(self.one_run(r, opts, recorded, &mut relative)?);
        }
        Ok(BlockResult { runs: out, relative })
    }
}

use std::sync::atomic::{AtomicU64, Ordering};

/// The modes of a switching network as the scalar kernel runs them (and
/// the mode chain, which the lane kernels draw in the same way).
#[derive(Debug, Clone)]
struct Switching {
    /// Cumulative rows of `p_st`.
    transition: Vec<Vec<f64>>,
    /// Cumulative distribution of the first mode.
    initial: Vec<f64>,
    /// Each mode's network (same agents and protocol).
    modes: Vec<Simulator>,
}

impl Switching {
    /// The mode of a uniform `u ∈ [0, 1)` under the cumulative `cdf`.
    fn pick(cdf: &[f64], u: f64) -> usize {
        cdf.iter().position(|&c| u < c).unwrap_or(cdf.len() - 1)
    }
}

/// Mixed into a run's seed for its mode chain, so the chain's draws are
/// independent of the channels' (and the same for any thread count).
const MODE_CHAIN_SEED: u64 = 0x6d6f_6465_6368_6e21;

struct BlockResult {
    runs: Vec<RunRecord>,
    relative: Vec<f64>,
}

/// The seed of run `r`: two rounds of SplitMix64 over `(seed, r)`.
pub fn run_seed(seed: u64, run: u64) -> u64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    mix(mix(seed) ^ run)
}

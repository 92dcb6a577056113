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
//! # Determinism
//!
//! Run `r` draws from its own generator (xoshiro256++), seeded from
//! `(seed, r)` only, in a fixed order: first the random initial state (if
//! any), then per step, in the scalar kernel, the link gains in link order
//! (or edge order) and per agent the aggregated normal or input gain; in
//! the lane kernels ([`lanes`]: single input, Gaussian aggregated,
//! dropout or noise-free links) each tile of 256 agents (below) draws from
//! its own generator (tile 0 seeded from `(seed, r)`, tile `t ≥ 1` from
//! that seed and `t`, the random initial state from tile 0's), per chunk
//! of 64 agents the chunk's aggregated normals, then its input normals,
//! then the dropout draws link by link. Normals are drawn by the ziggurat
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
//! (a spin handshake per pass), and blocks run ⌊threads/2⌋ at a time: two
//! threads share every block to the end of every pass whatever their
//! speeds, so 40 runs (5 blocks of 8) keep both busy, and each thread
//! keeps nearly the same half of the state in its core's cache. The bits
//! are the same either way. For the aggregated Gaussian kernel with a
//! state of dimension 1 to 4 the pass is written with AVX-512 intrinsics
//! (the same operations in the same order as the generic code; the
//! instruction-set test compares them) and unrolls the links of agents of
//! degree up to 8. On a band graph (agent `i` hearing `i ± 1, …, i ± K`,
//! `K ≤ 4`: ring lattices, cycles, paths) under one link variance, the
//! chunks whose agents all have the band read the neighbours at fixed
//! distances, without the index of each link (11 % off the bench ring).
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
//! # Statistics
//!
//! See [`stats`]: the mean-square disagreement `D(k)` with its standard error
//! and a batch-means interval, the averaged relative states, divergence.

pub mod lanes;
pub mod output;
mod relay;
pub mod stats;

use crate::limits::{self, OutOfMemory};
use std::time::Instant;

use rand::{Rng, RngCore, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use crate::channel::{ChannelModel, Coupling};
use crate::design::Design;
use crate::graph::Topology;
use crate::scenario::{InitialState, Scenario};
use relay::Relay;
pub use stats::{RunRecord, SimulationResult, Statistics};

/// Runs per block: the unit of parallel work and of statistics merging
/// (one lane group of the vectorised kernels).
pub const RUNS_PER_BLOCK: usize = lanes::LANES;

/// A state whose size `D + N‖c‖²` ([`Simulator::disagreement`]; `‖x‖²`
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
        }
    }
}

/// How a link gain is drawn (the general kernel's sampler of a
/// [`ChannelModel`]; public for tests of the models' moments).
#[derive(Debug, Clone, Copy)]
#[allow(missing_docs)] // The fields are the model's parameters in sampling form.
pub enum Sampler {
    /// `1 + sd·z`.
    Gaussian { sd: f64 },
    /// 1 if the 32-bit uniform is below the threshold, else 0.
    Dropout { threshold: u64, always: bool },
    /// `1 + a(2u − 1)`.
    Uniform { a: f64 },
    /// `|ν + s(z₁ + i z₂)|`.
    Rice { nu: f64, s: f64 },
    /// Markov state switching, then loss.
    GilbertElliott {
        p_gb: f64,
        p_bg: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

impl Sampler {
    /// The sampler of a model.
    pub fn of(m: &ChannelModel) -> Self {
        match *m {
            ChannelModel::Gaussian { variance } => Sampler::Gaussian { sd: variance.sqrt() },
            ChannelModel::Dropout { delivery } => Sampler::Dropout {
                threshold: (delivery * 4294967296.0) as u64,
                always: delivery >= 1.0,
            },
            ChannelModel::Uniform { half_width } => Sampler::Uniform { a: half_width },
            ChannelModel::Rice { k_factor, omega } => {
                let s2 = omega / (2.0 * (k_factor + 1.0));
                Sampler::Rice {
                    nu: (k_factor * omega / (k_factor + 1.0)).sqrt(),
                    s: s2.sqrt(),
                }
            }
            ChannelModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => Sampler::GilbertElliott {
                p_gb: p_good_to_bad,
                p_bg: p_bad_to_good,
                loss_good,
                loss_bad,
            },
        }
    }

    /// Draws one gain; `bad` is the Gilbert–Elliott state of this channel.
    #[inline]
    pub fn draw<R: RngCore>(&self, rng: &mut R, bad: &mut bool) -> f64 {
        match *self {
            Sampler::Gaussian { sd } => {
                let z: f64 = rng.sample(StandardNormal);
                1.0 + sd * z
            }
            Sampler::Dropout { threshold, always } => {
                if always || (rng.next_u32() as u64) < threshold {
                    1.0
                } else {
                    0.0
                }
            }
            Sampler::Uniform { a } => 1.0 + a * (2.0 * rng.random::<f64>() - 1.0),
            Sampler::Rice { nu, s } => {
                let z1: f64 = rng.sample(StandardNormal);
                let z2: f64 = rng.sample(StandardNormal);
                (nu + s * z1).hypot(s * z2)
            }
            Sampler::GilbertElliott {
                p_gb,
                p_bg,
                loss_good,
                loss_bad,
            } => {
                let u: f64 = rng.random();
                *bad = if *bad { u >= p_bg } else { u < p_gb };
                let loss = if *bad { loss_bad } else { loss_good };
                if rng.random::<f64>() < loss { 0.0 } else { 1.0 }
            }
        }
    }
}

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
    /// Incoming links of agent `i`: `in_start[i]..in_start[i + 1]`.
    in_start: Vec<usize>,
    in_from: Vec<u32>,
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
        let kernel = if noiseless && ch.is_white() {
            Kernel::Deterministic
        } else if all_gaussian && !reciprocal && m == 1 && sampling == NoiseSampling::Aggregated {
            Kernel::AggregatedGaussian
        } else if one_dropout && !reciprocal && m == 1 {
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
        Simulator {
            agents,
            n,
            m,
            a: rows(&s.agent.a, 1.0),
            b: rows(&s.agent.b, 1.0),
            ak: rows(&design.k, design.alpha),
            in_start,
            in_from,
            in_slot,
            in_mean,
            in_var,
            uniform_var,
            band,
            banded,
            slot_sampler,
            input_sd,
            kernel,
            dropout_threshold,
            leader_follower: s.graph.topology() == Topology::LeaderFollower,
            links: links.len(),
            per_link_possible: all_gaussian && !reciprocal && m == 1,
        }
    }

    /// Directed links updated per step.
    pub fn links(&self) -> usize {
        self.links
    }

    /// The name of the inner loop, for the summary.
    pub fn kernel_name(&self) -> &'static str {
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
    /// [`OutOfMemory`] when a big buffer (states, recorded statistics)
    /// cannot be allocated: every one is reserved fallibly, so an estimate
    /// that was too low ends in an error, not an abort.
    pub fn run(
        &self,
        opts: &RunOptions,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<SimulationResult, OutOfMemory> {
        let start = Instant::now();
        let stride = opts.relative_stride.max(1);
        let recorded: Vec<usize> = (0..=opts.steps).step_by(stride).collect();
        let mut stats = Statistics::new(opts.runs, opts.steps, self.agents, self.n, recorded.clone());
        let blocks = opts.runs.div_ceil(RUNS_PER_BLOCK);
        // A lane block of two or more tiles gets a helper thread that
        // shares its passes (`lane_block_with`), so ⌊threads/2⌋ blocks run
        // at a time; otherwise twice as many blocks as threads a wave.
        let threads = rayon::current_num_threads();
        let helped = opts.helper_threads && self.vectorised() && self.tiles() >= 2 && threads >= 2;
        let wave = if helped { threads / 2 } else { (threads * 2).max(1) };
        let done = std::sync::atomic::AtomicUsize::new(0);
        let mut saved = Vec::new();
        let mut b0 = 0;
        while b0 < blocks {
            let b1 = (b0 + wave).min(blocks);
            let parts: Vec<Result<BlockResult, OutOfMemory>> = (b0..b1)
                .into_par_iter()
                .map(|b| {
                    let r0 = b * RUNS_PER_BLOCK;
                    let r1 = (r0 + RUNS_PER_BLOCK).min(opts.runs);
                    let res = self.block(r0..r1, opts, &recorded, helped);
                    let d = done.fetch_add(r1 - r0, std::sync::atomic::Ordering::Relaxed) + r1 - r0;
                    progress(d);
                    res
                })
                .collect();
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

    /// Whether the lane kernels apply (single input, and a deterministic,
    /// aggregated-Gaussian or dropout kernel).
    fn vectorised(&self) -> bool {
        self.m == 1 && self.kernel != Kernel::General
    }

    /// Up to [`LANES`](lanes::LANES) runs side by side (module docs of
    /// [`lanes`]), with the per-step pass compiled for AVX-512F or AVX2 with
    /// FMA when the processor has them (chosen at run time). With the same
    /// operations in the same order, each multiply-add written as a fused
    /// one (a single rounding, so the same result in hardware or in the
    /// baseline's `f64::mul_add`), the AVX-512, the AVX2 and the baseline
    /// code give the same bits. With `helped` (and two or more tiles), a
    /// helper thread shares every pass ([`Simulator::lane_block_with`]).
    fn lane_block(
        &self,
        runs: std::ops::Range<usize>,
        opts: &RunOptions,
        recorded: &[usize],
        relative: &mut [f64],
        helped: bool,
    ) -> Result<Vec<RunRecord>, OutOfMemory> {
        let isa = Isa::detect();
        if helped && self.tiles() >= 2 {
            let relay = Relay::default();
            std::thread::scope(|scope| {
                scope.spawn(|| {
                    let mut scratch = self.scratch();
                    relay.serve(|pass| self.work_tiles(isa, pass, &mut scratch, true))
                });
                let _stop = relay.stop_on_drop();
                self.lane_block_with(isa, runs, opts, recorded, relative, Some(&relay))
            })
        } else {
            self.lane_block_with(isa, runs, opts, recorded, relative, None)
        }
    }

    /// The agents of a block are cut in tiles of [`TILE`] agents, each
    /// with its own generators (tile 0 seeded from `(seed, r)`, tile
    /// `t ≥ 1` from `run_seed` of that seed and `t`); each pass sums, tile
    /// by tile, the tile's share of `D(k)` and of the column sums, and the
    /// shares are added in tile order. So which thread runs which tile
    /// changes nothing in the bits: with a `relay` to a helper thread, both
    /// threads take the tiles of every pass one at a time from a shared
    /// counter, from either end ([`Simulator::work_tiles`]), which keeps
    /// both busy to the end of each pass whatever their speeds, and any
    /// number of blocks balances (40 runs are 5 blocks of 8).
    fn lane_block_with(
        &self,
        isa: Isa,
        runs: std::ops::Range<usize>,
        opts: &RunOptions,
        recorded: &[usize],
        relative: &mut [f64],
        relay: Option<&Relay>,
    ) -> Result<Vec<RunRecord>, OutOfMemory> {
        use lanes::{LANES, LaneRng, V};
        let (na, n) = (self.agents, self.n);
        let r0 = runs.start;
        let active = runs.len();
        let mut seeds = [0u64; LANES];
        for (l, s) in seeds.iter_mut().enumerate() {
            *s = run_seed(opts.seed, (r0 + l.min(active - 1)) as u64);
        }
        let tiles = self.tiles();
        let mut rngs: Vec<Padded<LaneRng>> = (0..tiles)
            .map(|t| {
                Padded(LaneRng::new(if t == 0 {
                    seeds
                } else {
                    seeds.map(|s| run_seed(s, t as u64))
                }))
            })
            .collect();
        let mut x: Vec<V> = limits::filled(na * n, [0.0; LANES], "the states of a block of runs")?;
        match &opts.x0 {
            InitialState::Given(v) => {
                for (i, xi) in v.iter().enumerate() {
                    for (c, &val) in xi.iter().enumerate() {
                        x[i * n + c] = [val; LANES];
                    }
                }
            }
            InitialState::Random { scale } => {
                rngs[0].0.fill_normals(&mut x);
                for xi in x.iter_mut() {
                    for v in xi.iter_mut() {
                        *v *= scale;
                    }
                }
            }
        }
        let mut y: Vec<V> = limits::filled(na, [0.0; LANES], "the inputs of a block of runs")?;
        let mut y_next: Vec<V> = limits::filled(na, [0.0; LANES], "the inputs of a block of runs")?;
        let mut tile_sums: Vec<V> = vec![[0.0; LANES]; tiles * n];
        let mut tile_d: Vec<V> = vec![[0.0; LANES]; tiles];
        let mut sums: Vec<V> = vec![[0.0; LANES]; n];
        let mut scratch = self.scratch();
        // y = αK x(0) and the column sums of x(0), tile by tile as the
        // passes produce them for the states they write.
        for (t, ts) in tile_sums.chunks_exact_mut(n).enumerate() {
            for i in t * TILE..((t + 1) * TILE).min(na) {
                y[i] = self.lane_gain(&x[i * n..(i + 1) * n]);
                for (c, sc) in ts.iter_mut().enumerate() {
                    let v = &x[i * n + c];
                    for l in 0..LANES {
                        sc[l] += v[l];
                    }
                }
            }
        }
        in_tile_order(&tile_sums, &mut sums);
        let next_tile = Padded(AtomicU64::new(0));
        let mut records: Vec<RunRecord> = (0..active)
            .map(|l| {
                Ok(RunRecord {
                    run: r0 + l,
                    disagreement: limits::with_capacity(opts.steps + 1, "D(k) of a run")?,
                    diverged_at: None,
                    path: Vec::new(),
                })
            })
            .collect::<Result<_, OutOfMemory>>()?;
        let mut alive = [false; LANES];
        alive[..active].iter_mut().for_each(|a| *a = true);
        let saving = r0 < opts.save_runs;
        // x(k) as it was before the step overwrote it, at the steps whose
        // states are recorded or saved: each tile copies its agents' states
        // in the pass that overwrites them.
        let keeps = !recorded.is_empty() || saving;
        let mut before: Vec<V> = limits::filled(
            if keeps { na * n } else { 0 },
            [0.0; LANES],
            "the states of a block of runs",
        )?;
        // The relative states of a recorded step are added in by the tiles
        // of the next pass (from `before`, for the runs still alive after
        // the step's divergence test, relative to agent 1's state kept in
        // `first`), or here after the last pass.
        let mut first: Vec<V> = vec![[0.0; LANES]; n];
        let mut pending: Option<PendingRecord> = None;
        let rel_base = relative.as_mut_ptr();
        let mut centre: Vec<V> = vec![[0.0; LANES]; n];
        let mut next_rec = 0;
        for k in 0..=opts.steps {
            let record_now = next_rec < recorded.len() && recorded[next_rec] == k;
            let last = k == opts.steps;
            let keep = (record_now || saving) && !last;
            self.lane_centre(&x, &sums, &mut centre);
            // D(k) and the size of x(k), and x(k + 1) unless this is the
            // last step.
            let d = if last {
                if let Some(rec) = pending.take() {
                    // SAFETY: no pass runs; `rel` is the record's part of `relative`.
                    unsafe { rec.add(std::slice::from_raw_parts_mut(rec.rel, na * n), &before) };
                }
                self.lane_disagreement(&x, &centre)
            } else {
                next_tile.0.store(0, Ordering::Relaxed);
                let pass = TilePass {
                    x: x.as_mut_ptr(),
                    y: y.as_ptr(),
                    y_next: y_next.as_mut_ptr(),
                    centre: centre.as_ptr(),
                    rngs: rngs.as_mut_ptr(),
                    sums: tile_sums.as_mut_ptr(),
                    d: tile_d.as_mut_ptr(),
                    next: &next_tile.0,
                    before: before.as_mut_ptr(),
                    copy: keep,
                    pending: pending.take(),
                };
                match relay {
                    Some(relay) => relay.run(pass, |pass| self.work_tiles(isa, pass, &mut scratch, false)),
                    None => self.work_tiles(isa, pass, &mut scratch, false),
                }
                std::mem::swap(&mut y, &mut y_next);
                in_tile_order(&tile_sums, &mut sums);
                let mut d = [[0.0; LANES]];
                in_tile_order(&tile_d, &mut d);
                d[0]
            };
            let size = self.lane_size(&centre);
            let norm2: V = std::array::from_fn(|l| d[l] + size[l]);
            let xk = if keep { &before } else { &x };
            for l in 0..active {
                if !alive[l] {
                    continue;
                }
                let rec = &mut records[l];
                if !(d[l].is_finite() && norm2[l].is_finite()) || norm2[l] > DIVERGENCE_NORM2 {
                    rec.diverged_at = Some(k);
                    alive[l] = false;
                    continue;
                }
                rec.disagreement.push(d[l]);
                if rec.run < opts.save_runs {
                    rec.path.extend(xk.iter().map(|v| v[l]));
                }
            }
            if record_now {
                let mut lanes = [0; LANES];
                let mut count = 0;
                for l in (0..active).filter(|&l| alive[l]) {
                    lanes[count] = l;
                    count += 1;
                }
                first.copy_from_slice(&xk[..n]);
                let rec = PendingRecord {
                    // SAFETY: record `next_rec` is within `relative`.
                    rel: unsafe { rel_base.add(next_rec * na * n) },
                    first: first.as_ptr(),
                    n,
                    lanes,
                    count,
                };
                if last {
                    // SAFETY: no pass runs; `rel` is the record's part of `relative`.
                    unsafe { rec.add(std::slice::from_raw_parts_mut(rec.rel, na * n), &x) };
                } else {
                    pending = Some(rec);
                }
                next_rec += 1;
            }
            if last || !alive.iter().any(|&a| a) {
                break;
            }
        }
        if let Some(rec) = pending.take() {
            // SAFETY: no pass runs any more; `rel` is the record's part of `relative`.
            unsafe { rec.add(std::slice::from_raw_parts_mut(rec.rel, na * n), &before) };
        }
        Ok(records)
    }

    /// The number of tiles of [`TILE`] agents.
    fn tiles(&self) -> usize {
        self.agents.div_ceil(TILE)
    }

    /// One thread's buffers for its passes.
    fn scratch(&self) -> Scratch {
        let chunk = CHUNK.min(self.agents);
        let gaussian = self.kernel == Kernel::AggregatedGaussian;
        Scratch {
            z: vec![[0.0; lanes::LANES]; if gaussian { chunk } else { 0 }],
            zi: vec![[0.0; lanes::LANES]; if self.input_sd.is_empty() { 0 } else { chunk }],
            xi: vec![[0.0; lanes::LANES]; self.n],
        }
    }

    /// Runs tiles of one pass, taken one at a time from its counter until
    /// none is left, and writes each one's share of `D(k)`: from the first
    /// tile on, or with `from_back` (the helper) from the last one down.
    /// The counter holds the number taken from the front in its low and
    /// from the back in its high 32 bits; a take is valid while the two
    /// add up to fewer than the tiles, so the `k`-th take from the front
    /// is tile `k` and the `k`-th from the back tile `tiles − 1 − k`, and
    /// no tile is taken twice. Each thread thus runs nearly the same tiles
    /// at every pass, and its half of the block's state stays in its own
    /// core's cache (the whole block, 2.5 MB on the bench, does not fit in
    /// one core's 2 MB L2).
    fn work_tiles(&self, isa: Isa, p: TilePass, scratch: &mut Scratch, from_back: bool) {
        let (na, n, tiles) = (self.agents, self.n, self.tiles() as u64);
        let step = if from_back { 1u64 << 32 } else { 1 };
        loop {
            // SAFETY: the counter outlives the pass ([`TilePass`]).
            let taken = unsafe { &*p.next }.fetch_add(step, Ordering::Relaxed);
            let (front, back) = (taken & 0xffff_ffff, taken >> 32);
            if front + back >= tiles {
                return;
            }
            let t = (if from_back { tiles - 1 - back } else { front }) as usize;
            let (a, b) = (t * TILE, ((t + 1) * TILE).min(na));
            // SAFETY: tile `t` went to this thread alone (the counter), so
            // its ranges of `x`, `before`, `y_next`, the relative states,
            // the sums and `d` and its generator are this thread's until the
            // pass ends; nobody writes `y`, the centre or agent 1's recorded
            // state during the pass ([`TilePass`]).
            unsafe {
                if let Some(rec) = p.pending {
                    let rel = std::slice::from_raw_parts_mut(rec.rel.add(a * n), (b - a) * n);
                    rec.add(rel, std::slice::from_raw_parts(p.before.add(a * n), (b - a) * n));
                }
                if p.copy {
                    std::ptr::copy_nonoverlapping(p.x.add(a * n), p.before.add(a * n), (b - a) * n);
                }
                let part = Part {
                    x: std::slice::from_raw_parts_mut(p.x.add(a * n), (b - a) * n),
                    first: a,
                    centre: std::slice::from_raw_parts(p.centre, n),
                    y: std::slice::from_raw_parts(p.y, na),
                    y_next: std::slice::from_raw_parts_mut(p.y_next.add(a), b - a),
                    scratch,
                    sums: std::slice::from_raw_parts_mut(p.sums.add(t * n), n),
                    rng: &mut (*p.rngs.add(t)).0,
                };
                *p.d.add(t) = self.lane_pass(isa, part);
            }
        }
    }

    /// `y_i = αK x_i` of every lane (single input).
    #[inline(always)]
    fn lane_gain(&self, xi: &[lanes::V]) -> lanes::V {
        gain(&self.ak, xi)
    }

    /// The variances of the incoming links `s..e` of one receiver.
    #[inline(always)]
    fn link_var(&self, s: usize, e: usize) -> lanes::Var<'_> {
        match self.uniform_var {
            Some(v) => lanes::Var::Uniform(v),
            None => lanes::Var::PerLink(&self.in_var[s..e]),
        }
    }

    /// The centre of the disagreement: the mean of the agents' states
    /// (`sums / N`), or the leader's state.
    fn lane_centre(&self, x: &[lanes::V], sums: &[lanes::V], c: &mut [lanes::V]) {
        let na = self.agents as f64;
        for (s, cs) in c.iter_mut().enumerate() {
            *cs = if self.leader_follower {
                x[s]
            } else {
                sums[s].map(|v| v / na)
            };
        }
    }

    /// `N‖c‖²` of every lane, `c` the centre: with `D` it makes the size
    /// `D + N‖c‖²` tested for divergence ([`Simulator::disagreement`]),
    /// without a second sum over the agents.
    fn lane_size(&self, c: &[lanes::V]) -> lanes::V {
        let mut q = [0.0; lanes::LANES];
        for cs in c {
            for l in 0..lanes::LANES {
                q[l] += cs[l] * cs[l];
            }
        }
        q.map(|v| self.agents as f64 * v)
    }

    /// `D` of every lane around the centre `c`, summed agent by agent
    /// within each tile and then in tile order, as the passes do (the same
    /// bits).
    fn lane_disagreement(&self, x: &[lanes::V], c: &[lanes::V]) -> lanes::V {
        use lanes::LANES;
        let n = self.n;
        let shares: Vec<lanes::V> = x
            .chunks(TILE * n)
            .map(|xs| {
                let mut d = [0.0; LANES];
                for xi in xs.chunks_exact(n) {
                    for (v, cs) in xi.iter().zip(c) {
                        for l in 0..LANES {
                            let e = v[l] - cs[l];
                            d[l] = e.mul_add(e, d[l]);
                        }
                    }
                }
                d
            })
            .collect();
        let mut d = [[0.0; LANES]];
        in_tile_order(&shares, &mut d);
        d[0]
    }

    /// One tile's pass ([`Simulator::lane_pass_impl`]) compiled for the
    /// instruction set.
    fn lane_pass(&self, isa: Isa, p: Part<'_>) -> lanes::V {
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx512` is only detected where the processor has it.
            Isa::Avx512 => unsafe { self.lane_pass_avx512(p) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx2` is only detected where the processor has it.
            Isa::Avx2 => unsafe { self.lane_pass_avx2(p) },
            Isa::Plain => self.lane_pass_dims::<false>(p),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn lane_pass_avx512(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_dims::<true>(p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn lane_pass_avx2(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_dims::<false>(p)
    }

    /// The state dimension fixed at compile time for 1 to 4 (so the small
    /// loops over it unroll).
    #[inline(always)]
    fn lane_pass_dims<const WIDE: bool>(&self, p: Part<'_>) -> lanes::V {
        match self.n {
            1 => self.lane_pass_impl::<WIDE, 1>(p),
            2 => self.lane_pass_impl::<WIDE, 2>(p),
            3 => self.lane_pass_impl::<WIDE, 3>(p),
            4 => self.lane_pass_impl::<WIDE, 4>(p),
            _ => self.lane_pass_impl::<WIDE, 0>(p),
        }
    }

    /// One step of every lane (single input) for the agents of one tile,
    /// in place: returns the tile's share of `D(k)` of the state it reads,
    /// overwrites it with `x(k + 1)`, writes `y = αK x(k + 1)` and leaves
    /// the tile's column sums of `x(k + 1)` in `sums`. One pass over the
    /// agents, in chunks of [`CHUNK`] whose normals are drawn together.
    /// `NS` is the state dimension when known at compile time, or 0.
    #[inline(always)]
    fn lane_pass_impl<const WIDE: bool, const NS: usize>(&self, p: Part<'_>) -> lanes::V {
        use lanes::LANES;
        let n = if NS > 0 { NS } else { self.n };
        let (a_mat, b_col, ak) = (&self.a[..n * n], &self.b[..n], &self.ak[..n]);
        let Part {
            x,
            first,
            centre: c,
            y,
            y_next,
            scratch,
            sums: sums_next,
            rng,
        } = p;
        let Scratch { z, zi, xi } = scratch;
        sums_next.iter_mut().for_each(|v| *v = [0.0; LANES]);
        let mut d = [0.0; LANES];
        let threshold = self.dropout_threshold;
        let chunk = z.len().max(zi.len()).max(1);
        let end = first + y_next.len();
        for c0 in (first..end).step_by(chunk) {
            let c1 = (c0 + chunk).min(end);
            if self.kernel == Kernel::AggregatedGaussian {
                rng.fill_normals(&mut z[..c1 - c0]);
            }
            if !self.input_sd.is_empty() {
                rng.fill_normals(&mut zi[..c1 - c0]);
            }
            #[cfg(target_arch = "x86_64")]
            if WIDE && NS > 0 && self.kernel == Kernel::AggregatedGaussian {
                let chunk = GaussianChunk {
                    x: &mut x[(c0 - first) * n..(c1 - first) * n],
                    y,
                    y_next: &mut y_next[c0 - first..c1 - first],
                    z: &z[..c1 - c0],
                    zi: &zi[..if zi.is_empty() { 0 } else { c1 - c0 }],
                    first: c0,
                    centre: c,
                };
                let band = if self.band > 0 && self.banded[c0 / CHUNK] {
                    self.band
                } else {
                    0
                };
                // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                unsafe {
                    match band {
                        0 => self.gaussian_chunk_avx512::<NS, 0>(chunk, &mut d, sums_next),
                        1 => self.gaussian_chunk_avx512::<NS, 1>(chunk, &mut d, sums_next),
                        2 => self.gaussian_chunk_avx512::<NS, 2>(chunk, &mut d, sums_next),
                        3 => self.gaussian_chunk_avx512::<NS, 3>(chunk, &mut d, sums_next),
                        _ => self.gaussian_chunk_avx512::<NS, 4>(chunk, &mut d, sums_next),
                    }
                };
                continue;
            }
            for i in c0..c1 {
                let q = i - first;
                let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                let yi = y[i];
                let mut u = [0.0; LANES];
                match self.kernel {
                    Kernel::AggregatedGaussian => {
                        let (from, var) = (&self.in_from[s..e], self.link_var(s, e));
                        #[cfg(target_arch = "x86_64")]
                        if WIDE {
                            // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                            u = unsafe { aggregated_avx512(y, from, var, &z[i - c0], i) };
                        } else {
                            u = lanes::aggregated(y, from, var, &z[i - c0], i);
                        }
                        #[cfg(not(target_arch = "x86_64"))]
                        {
                            u = lanes::aggregated(y, from, var, &z[i - c0], i);
                        }
                    }
                    Kernel::Dropout => {
                        for &j in &self.in_from[s..e] {
                            let yj = &y[j as usize];
                            let r = rng.next_u32();
                            for l in 0..LANES {
                                let g = if r[l] < threshold { 1.0 } else { 0.0 };
                                u[l] += g * (yi[l] - yj[l]);
                            }
                        }
                    }
                    _ => {
                        for (&j, &mu) in self.in_from[s..e].iter().zip(&self.in_mean[s..e]) {
                            let yj = &y[j as usize];
                            for l in 0..LANES {
                                u[l] += mu * (yi[l] - yj[l]);
                            }
                        }
                    }
                }
                if !self.input_sd.is_empty() {
                    let sd = self.input_sd[i];
                    let zv = &zi[i - c0];
                    for l in 0..LANES {
                        u[l] *= sd.mul_add(zv[l], 1.0);
                    }
                }
                let state = &mut x[q * n..(q + 1) * n];
                let mut xi_small = [[0.0; LANES]; 4];
                let xi: &mut [lanes::V] = if n <= 4 { &mut xi_small[..n] } else { &mut xi[..] };
                xi.copy_from_slice(state);
                for (v, cs) in xi.iter().zip(c.iter()) {
                    for l in 0..LANES {
                        let e = v[l] - cs[l];
                        d[l] = e.mul_add(e, d[l]);
                    }
                }
                for (r, out) in state.iter_mut().enumerate() {
                    let mut v = gain(&a_mat[r * n..(r + 1) * n], xi);
                    let b = b_col[r];
                    let sr = &mut sums_next[r];
                    for l in 0..LANES {
                        v[l] = b.mul_add(u[l], v[l]);
                        sr[l] += v[l];
                    }
                    *out = v;
                }
                y_next[q] = gain(ak, state);
            }
        }
        d
    }

    /// The agents of one chunk under aggregated Gaussian links, in AVX-512
    /// registers: what the generic loop of [`Simulator::lane_pass_impl`] does for
    /// them, with the same operations in the same order (so the same bits;
    /// the instruction-set test checks it), written out because the
    /// compiler's register allocation of the generic loop proved fragile.
    /// `NS` (1 to 4) is the state dimension; `BAND = K > 0` says that every
    /// agent of the chunk has the band's links (`Simulator::banded`), read
    /// at fixed distances ([`band_links_avx512`]).
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn gaussian_chunk_avx512<const NS: usize, const BAND: usize>(
        &self,
        p: GaussianChunk<'_>,
        d: &mut lanes::V,
        sums: &mut [lanes::V],
    ) {
        use std::arch::x86_64::*;
        // SAFETY (every load and store below): a `V` is 8 contiguous f64,
        // accessed unaligned.
        let load = |v: &lanes::V| unsafe { _mm512_loadu_pd(v.as_ptr()) };
        let store = |v: &mut lanes::V, r: __m512d| unsafe { _mm512_storeu_pd(v.as_mut_ptr(), r) };
        let a: [[__m512d; NS]; NS] =
            std::array::from_fn(|r| std::array::from_fn(|t| _mm512_set1_pd(self.a[r * NS + t])));
        let b: [__m512d; NS] = std::array::from_fn(|r| _mm512_set1_pd(self.b[r]));
        let k: [__m512d; NS] = std::array::from_fn(|t| _mm512_set1_pd(self.ak[t]));
        let c: [__m512d; NS] = std::array::from_fn(|t| load(&p.centre[t]));
        let mut acc_sums: [__m512d; NS] = std::array::from_fn(|r| load(&sums[r]));
        let mut acc_d = load(d);
        let zero = _mm512_setzero_pd();
        let one = _mm512_set1_pd(1.0);
        // The band's one variance (`Simulator::band` requires one).
        let band_var = _mm512_set1_pd(self.uniform_var.unwrap_or(0.0));
        for (q, (xq, yq)) in p.x.chunks_exact_mut(NS).zip(p.y_next.iter_mut()).enumerate() {
            let i = p.first + q;
            let yi = load(&p.y[i]);
            let (s1, s2) = if BAND > 0 {
                // The same sums with the neighbours at fixed distances,
                // and the same product by the one variance.
                let (s1, s2) = band_links_avx512::<BAND>(p.y, yi, i);
                (s1, _mm512_mul_pd(band_var, s2))
            } else {
                let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                scaled_links_avx512(p.y, yi, &self.in_from[s..e], self.link_var(s, e))
            };
            // `u[l] = fma(√s2[l], z[l], s1[l])`.
            let mut u = _mm512_fmadd_pd(_mm512_sqrt_pd(s2), load(&p.z[q]), s1);
            if !p.zi.is_empty() {
                let sd = _mm512_set1_pd(self.input_sd[i]);
                u = _mm512_mul_pd(u, _mm512_fmadd_pd(sd, load(&p.zi[q]), one));
            }
            let xi: [__m512d; NS] = std::array::from_fn(|t| load(&xq[t]));
            for t in 0..NS {
                let ev = _mm512_sub_pd(xi[t], c[t]);
                acc_d = _mm512_fmadd_pd(ev, ev, acc_d);
            }
            let mut xn = [zero; NS];
            for r in 0..NS {
                let mut v = _mm512_mul_pd(a[r][0], xi[0]);
                for t in 1..NS {
                    v = _mm512_fmadd_pd(a[r][t], xi[t], v);
                }
                v = _mm512_fmadd_pd(b[r], u, v);
                acc_sums[r] = _mm512_add_pd(acc_sums[r], v);
                xn[r] = v;
                store(&mut xq[r], v);
            }
            let mut g = _mm512_mul_pd(k[0], xn[0]);
            for t in 1..NS {
                g = _mm512_fmadd_pd(k[t], xn[t], g);
            }
            store(yq, g);
        }
        store(d, acc_d);
        for r in 0..NS {
            store(&mut sums[r], acc_sums[r]);
        }
    }

    /// One run; adds its relative states into `relative`.
    fn one_run(
        &self,
        run: usize,
        opts: &RunOptions,
        recorded: &[usize],
        relative: &mut [f64],
    ) -> Result<RunRecord, OutOfMemory> {
        let (na, n, m) = (self.agents, self.n, self.m);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(run_seed(opts.seed, run as u64));
        let mut x = limits::filled(na * n, 0.0, "the states of a run")?;
        match &opts.x0 {
            InitialState::Given(v) => {
                for (i, xi) in v.iter().enumerate() {
                    x[i * n..(i + 1) * n].copy_from_slice(xi);
                }
            }
            InitialState::Random { scale } => {
                for xi in x.iter_mut() {
                    let z: f64 = rng.sample(StandardNormal);
                    *xi = scale * z;
                }
            }
        }
        let mut xn = limits::filled(na * n, 0.0, "the states of a run")?;
        let mut y = limits::filled(na * m, 0.0, "the inputs of a run")?;
        let mut u = limits::filled(na * m, 0.0, "the inputs of a run")?;
        let mut gains = vec![1.0; self.slot_sampler.len()];
        let mut bad = vec![false; self.slot_sampler.len()];
        let keep_path = run < opts.save_runs;
        let mut path = if keep_path {
            let mut p = limits::with_capacity((opts.steps + 1) * na * n, "a saved run")?;
            p.extend_from_slice(&x);
            p
        } else {
            Vec::new()
        };
        let mut disagreement = limits::with_capacity(opts.steps + 1, "D(k) of a run")?;
        let mut diverged_at = None;
        let mut next_rec = 0;
        for k in 0..=opts.steps {
            let (d, norm2) = self.disagreement(&x);
            if !(d.is_finite() && norm2.is_finite()) || norm2 > DIVERGENCE_NORM2 {
                diverged_at = Some(k);
                break;
            }
            disagreement.push(d);
            if next_rec < recorded.len() && recorded[next_rec] == k {
                let base = next_rec * na * n;
                for i in 0..na {
                    for c in 0..n {
                        relative[base + i * n + c] += x[i * n + c] - x[c];
                    }
                }
                next_rec += 1;
            }
            if k == opts.steps {
                break;
            }
            self.step(&x, &mut xn, &mut y, &mut u, &mut gains, &mut bad, &mut rng);
            std::mem::swap(&mut x, &mut xn);
            if keep_path {
                path.extend_from_slice(&x);
            }
        }
        Ok(RunRecord {
            run,
            disagreement,
            diverged_at,
            path,
        })
    }

    /// `D = Σ_i ‖x_i − c‖²` with the centre `c = x̄` (leader-follower:
    /// `c = x_1`, so `D = Σ_{i>1} ‖x_i − x_1‖²`), and the size `D + N‖c‖²`
    /// tested for divergence. For the mean centre the size is `‖x‖²`; for
    /// the leader's it lies between `‖x‖²/2` and `(3N + 2)‖x‖²`. It needs no
    /// second sum over the agents.
    fn disagreement(&self, x: &[f64]) -> (f64, f64) {
        let (na, n) = (self.agents, self.n);
        let mut centre = [0.0f64; 16];
        let mut centre_v;
        let c: &mut [f64] = if n <= 16 {
            &mut centre[..n]
        } else {
            centre_v = vec![0.0; n];
            &mut centre_v
        };
        if self.leader_follower {
            c.copy_from_slice(&x[..n]);
        } else {
            for i in 0..na {
                for s in 0..n {
                    c[s] += x[i * n + s];
                }
            }
            c.iter_mut().for_each(|v| *v /= na as f64);
        }
        let mut d = 0.0;
        for i in 0..na {
            for s in 0..n {
                let e = x[i * n + s] - c[s];
                d += e * e;
            }
        }
        (d, d + na as f64 * c.iter().map(|v| v * v).sum::<f64>())
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn step<R: RngCore>(
        &self,
        x: &[f64],
        xn: &mut [f64],
        y: &mut [f64],
        u: &mut [f64],
        gains: &mut [f64],
        bad: &mut [bool],
        rng: &mut R,
    ) {
        let (na, n, m) = (self.agents, self.n, self.m);
        // y_i = αK x_i.
        for i in 0..na {
            let xi = &x[i * n..(i + 1) * n];
            for r in 0..m {
                let row = &self.ak[r * n..(r + 1) * n];
                y[i * m + r] = row.iter().zip(xi).map(|(a, b)| a * b).sum();
            }
        }
        match self.kernel {
            Kernel::Deterministic => {
                for i in 0..na {
                    for r in 0..m {
                        let yi = y[i * m + r];
                        let mut acc = 0.0;
                        for e in self.in_start[i]..self.in_start[i + 1] {
                            acc += self.in_mean[e] * (yi - y[self.in_from[e] as usize * m + r]);
                        }
                        u[i * m + r] = acc;
                    }
                }
            }
            Kernel::AggregatedGaussian => {
                for i in 0..na {
                    let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                    if s == e {
                        u[i] = 0.0;
                        continue;
                    }
                    let yi = y[i];
                    let mut s1 = 0.0;
                    let mut s2 = 0.0;
                    for (j, &v) in self.in_from[s..e].iter().zip(&self.in_var[s..e]) {
                        let c = yi - y[*j as usize];
                        s1 += c;
                        s2 += v * c * c;
                    }
                    let z: f64 = rng.sample(StandardNormal);
                    u[i] = s1 + s2.sqrt() * z;
                }
            }
            Kernel::Dropout => {
                let t = self.dropout_threshold;
                let mut bits = 0u64;
                let mut have = false;
                for i in 0..na {
                    let yi = y[i];
                    let mut acc = 0.0;
                    for &j in &self.in_from[self.in_start[i]..self.in_start[i + 1]] {
                        let r32 = if have {
                            have = false;
                            bits >> 32
                        } else {
                            bits = rng.next_u64();
                            have = true;
                            bits & 0xffff_ffff
                        };
                        let g = if r32 < t { 1.0 } else { 0.0 };
                        acc += g * (yi - y[j as usize]);
                    }
                    u[i] = acc;
                }
            }
            Kernel::General => {
                for (g, (smp, b)) in gains.iter_mut().zip(self.slot_sampler.iter().zip(bad.iter_mut())) {
                    *g = smp.draw(rng, b);
                }
                for i in 0..na {
                    for r in 0..m {
                        let yi = y[i * m + r];
                        let mut acc = 0.0;
                        for e in self.in_start[i]..self.in_start[i + 1] {
                            acc +=
                                gains[self.in_slot[e] as usize] * (yi - y[self.in_from[e] as usize * m + r]);
                        }
                        u[i * m + r] = acc;
                    }
                }
            }
        }
        if !self.input_sd.is_empty() {
            for i in 0..na {
                let z: f64 = rng.sample(StandardNormal);
                let g = 1.0 + self.input_sd[i] * z;
                u[i * m..(i + 1) * m].iter_mut().for_each(|v| *v *= g);
            }
        }
        // x_i ← A x_i + B u_i.
        for i in 0..na {
            let xi = &x[i * n..(i + 1) * n];
            let ui = &u[i * m..(i + 1) * m];
            for s in 0..n {
                let mut v = 0.0;
                for (a, xt) in self.a[s * n..(s + 1) * n].iter().zip(xi) {
                    v += a * xt;
                }
                for (b, ur) in self.b[s * m..(s + 1) * m].iter().zip(ui) {
                    v += b * ur;
                }
                xn[i * n + s] = v;
            }
        }
    }
}

/// `Σₜ rowₜ xₜ` of every lane: `αK x` for the row `αK` (single input),
/// or a row of `A x`. The exact operations, which every build repeats:
/// `row₀ x₀`, then `fma(rowₜ, xₜ, ·)` for `t = 1, 2, …`.
#[inline(always)]
fn gain(row: &[f64], x: &[lanes::V]) -> lanes::V {
    let mut acc = x[0].map(|v| row[0] * v);
    for (&k, xv) in row.iter().zip(x).skip(1) {
        for l in 0..lanes::LANES {
            acc[l] = k.mul_add(xv[l], acc[l]);
        }
    }
    acc
}

/// Agents per chunk of [`Simulator::lane_pass_impl`]: their link and input
/// normals are drawn together into buffers that stay in the L1 cache.
const CHUNK: usize = 64;

/// Agents per tile: the unit of work that the threads sharing a lane
/// block take in turn, with its own generators and its own shares of the
/// sums ([`Simulator::lane_block_with`]).
const TILE: usize = 4 * CHUNK;

/// `out[c] = Σₜ shares[t·len + c]` (`len = out.len()`), added in tile
/// order: `shares[c] + shares[len + c] + …` from the left.
fn in_tile_order(shares: &[lanes::V], out: &mut [lanes::V]) {
    let len = out.len();
    out.copy_from_slice(&shares[..len]);
    for tile in shares.chunks_exact(len).skip(1) {
        for (o, v) in out.iter_mut().zip(tile) {
            *o = std::array::from_fn(|l| o[l] + v[l]);
        }
    }
}

/// A value on cache lines of its own (the line and its neighbour, which
/// Intel processors fetch in pairs): for the tiles' generators, which the
/// dropout kernel updates at every link (two threads updating generators
/// that share a line pass it back and forth: five times slower, measured),
/// and for the counter from which the threads take tiles.
#[repr(align(128))]
struct Padded<T>(T);

/// One thread's buffers for a pass: a chunk's link and input normals, and
/// one agent's state.
struct Scratch {
    z: Vec<lanes::V>,
    zi: Vec<lanes::V>,
    xi: Vec<lanes::V>,
}

/// One tile of a lane block for one pass: its agents' states (agent
/// `first` on), the centre, `y` of every agent, its agents' next `y`, the
/// thread's buffers, the tile's column sums and its generators.
struct Part<'a> {
    x: &'a mut [lanes::V],
    first: usize,
    centre: &'a [lanes::V],
    y: &'a [lanes::V],
    y_next: &'a mut [lanes::V],
    scratch: &'a mut Scratch,
    sums: &'a mut [lanes::V],
    rng: &'a mut lanes::LaneRng,
}

/// One pass of a lane block as raw parts, shared by the threads that work
/// on it ([`Simulator::work_tiles`]): the states, `y` and the next `y` of
/// all agents, the centre, the tiles' generators, column sums and shares
/// of `D`, and the counter from which the threads take tiles. The block
/// that makes it owns all of them and touches none until every thread has
/// finished the pass ([`Relay::run`]); meanwhile nobody writes `y` or the
/// centre, and each tile's parts of the rest belong to the one thread that
/// took the tile.
#[derive(Clone, Copy)]
struct TilePass {
    x: *mut lanes::V,
    y: *const lanes::V,
    y_next: *mut lanes::V,
    centre: *const lanes::V,
    rngs: *mut Padded<lanes::LaneRng>,
    sums: *mut lanes::V,
    d: *mut lanes::V,
    next: *const AtomicU64,
    /// `x(k)` as it was before the pass: where the tiles copy it (`copy`),
    /// and where a `pending` record reads the previous recorded step.
    before: *mut lanes::V,
    copy: bool,
    pending: Option<PendingRecord>,
}

/// The relative states of a recorded step, still to be added in: where
/// (`rel`, the step's `N × n` entries of the block's sums), agent 1's
/// state at that step (`first`, `n` values), and the runs alive after its
/// divergence test (`lanes[..count]`).
#[derive(Clone, Copy)]
struct PendingRecord {
    rel: *mut f64,
    first: *const lanes::V,
    n: usize,
    lanes: [usize; lanes::LANES],
    count: usize,
}

impl PendingRecord {
    /// Adds `Σₗ (xᵢ[l] − x₁[l])` over the record's runs `l`, in lane order
    /// (the order of the scalar kernel and of any other block size), into
    /// `rel` for the agents whose states `xs` holds (the same agents).
    ///
    /// # Safety
    /// `first` must point to `n` values that nobody writes meanwhile.
    unsafe fn add(&self, rel: &mut [f64], xs: &[lanes::V]) {
        // SAFETY: the contract.
        let first = unsafe { std::slice::from_raw_parts(self.first, self.n) };
        let lanes = &self.lanes[..self.count];
        for (ri, xi) in rel.chunks_exact_mut(self.n).zip(xs.chunks_exact(self.n)) {
            for ((r, v), v1) in ri.iter_mut().zip(xi).zip(first) {
                let mut acc = *r;
                for &l in lanes {
                    acc += v[l] - v1[l];
                }
                *r = acc;
            }
        }
    }
}

/// The instruction set a lane pass is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Plain,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest the processor has.
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Plain
    }
}

use std::sync::atomic::{AtomicU64, Ordering};

/// `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of [`lanes::aggregated`] in AVX-512 registers, with
/// the same operations in the same order (so the same bits), over exactly
/// `D` links (unrolled), or over any number with `D = 0`. `var` holds the
/// link variances (`PER_LINK`), or is not read: then the second sum is
/// `Σⱼ cⱼ²`, which the caller multiplies by the one variance
/// ([`scaled_links_avx512`]).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn links_avx512<const D: usize, const PER_LINK: bool>(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    var: &[f64],
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    let d = if D > 0 { D } else { from.len() };
    let (from, var) = (&from[..d], &var[..if PER_LINK { d } else { 0 }]);
    let mut s1 = _mm512_setzero_pd();
    let mut s2 = _mm512_setzero_pd();
    for t in 0..d {
        // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
        let c = _mm512_sub_pd(yi, unsafe { _mm512_loadu_pd(y[from[t] as usize].as_ptr()) });
        s1 = _mm512_add_pd(s1, c);
        let w = if PER_LINK {
            _mm512_mul_pd(_mm512_set1_pd(var[t]), c)
        } else {
            c
        };
        s2 = _mm512_fmadd_pd(w, c, s2);
    }
    (s1, s2)
}

/// [`links_avx512`] under one variance for an agent `i` whose links are
/// the band `i − K, …, i − 1, i + 1, …, i + K` ([`band_of`]), in that
/// order (the link order): the same operations, with the neighbours at
/// fixed distances, so that the loads need no index (10 % off the bench
/// ring's run).
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn band_links_avx512<const K: usize>(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    i: usize,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    assert!(i >= K && i + K < y.len());
    // SAFETY: `i ± d` for `d ≤ K` is within `y` (just checked).
    let at = |d: isize| unsafe { y.as_ptr().add(i).offset(d) };
    let mut s1 = _mm512_setzero_pd();
    let mut s2 = _mm512_setzero_pd();
    for t in 0..2 * K {
        let d = if t < K {
            t as isize - K as isize
        } else {
            (t - K + 1) as isize
        };
        // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
        let c = _mm512_sub_pd(yi, unsafe { _mm512_loadu_pd((*at(d)).as_ptr()) });
        s1 = _mm512_add_pd(s1, c);
        s2 = _mm512_fmadd_pd(c, c, s2);
    }
    (s1, s2)
}

/// The band of a graph's links ([`Simulator`]'s `band`): `K` read off the
/// middle agent (degree `2K`, `K ≤ 4`), and which chunks of [`CHUNK`]
/// agents have exactly those links at every agent; `(0, [])` when the
/// middle agent's links are no band or fewer than half the chunks have it.
fn band_of(in_start: &[usize], in_from: &[u32]) -> (usize, Vec<bool>) {
    let agents = in_start.len() - 1;
    let is_band = |i: usize, k: usize| {
        let from = &in_from[in_start[i]..in_start[i + 1]];
        i >= k
            && i + k < agents
            && from.len() == 2 * k
            && from
                .iter()
                .zip((i - k..i).chain(i + 1..=i + k))
                .all(|(&j, want)| j as usize == want)
    };
    if agents == 0 {
        return (0, Vec::new());
    }
    let mid = agents / 2;
    let k = (in_start[mid + 1] - in_start[mid]) / 2;
    if !(1..=4).contains(&k) || !is_band(mid, k) {
        return (0, Vec::new());
    }
    let chunks = agents.div_ceil(CHUNK);
    let banded: Vec<bool> = (0..chunks)
        .map(|q| (q * CHUNK..((q + 1) * CHUNK).min(agents)).all(|i| is_band(i, k)))
        .collect();
    if 2 * banded.iter().filter(|&&b| b).count() < chunks {
        return (0, Vec::new());
    }
    (k, banded)
}

/// `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of [`links_avx512`] for any number of links and
/// either kind of variance: degrees up to 8 with the links unrolled (the
/// exit of a loop over them was mispredicted at nearly every agent), and
/// under one variance `σ²·Σⱼ cⱼ²`, as under per-link variances.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn scaled_links_avx512(
    y: &[lanes::V],
    yi: std::arch::x86_64::__m512d,
    from: &[u32],
    var: lanes::Var<'_>,
) -> (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d) {
    use std::arch::x86_64::*;
    macro_rules! by_degree {
        ($per_link:literal, $v:expr) => {
            match from.len() {
                1 => links_avx512::<1, $per_link>(y, yi, from, $v),
                2 => links_avx512::<2, $per_link>(y, yi, from, $v),
                3 => links_avx512::<3, $per_link>(y, yi, from, $v),
                4 => links_avx512::<4, $per_link>(y, yi, from, $v),
                5 => links_avx512::<5, $per_link>(y, yi, from, $v),
                6 => links_avx512::<6, $per_link>(y, yi, from, $v),
                7 => links_avx512::<7, $per_link>(y, yi, from, $v),
                8 => links_avx512::<8, $per_link>(y, yi, from, $v),
                _ => links_avx512::<0, $per_link>(y, yi, from, $v),
            }
        };
    }
    match var {
        lanes::Var::Uniform(v) => {
            let (s1, s2) = by_degree!(false, &[]);
            (s1, _mm512_mul_pd(_mm512_set1_pd(v), s2))
        }
        lanes::Var::PerLink(v) => by_degree!(true, v),
    }
}

/// [`lanes::aggregated`] in AVX-512 registers (the same operations in the same
/// order, so the same bits).
///
/// # Safety
/// The processor must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn aggregated_avx512(
    y: &[lanes::V],
    from: &[u32],
    var: lanes::Var<'_>,
    z: &lanes::V,
    i: usize,
) -> lanes::V {
    use std::arch::x86_64::*;
    // SAFETY (all loads and stores): a `V` is 8 contiguous f64; unaligned.
    let yi = unsafe { _mm512_loadu_pd(y[i].as_ptr()) };
    let (s1, s2) = scaled_links_avx512(y, yi, from, var);
    let zv = unsafe { _mm512_loadu_pd(z.as_ptr()) };
    let u = _mm512_fmadd_pd(_mm512_sqrt_pd(s2), zv, s1);
    let mut out = [0.0; lanes::LANES];
    unsafe { _mm512_storeu_pd(out.as_mut_ptr(), u) };
    out
}

/// One chunk of agents for [`Simulator::gaussian_chunk_avx512`]: their
/// states (agent `first` on) and next `y`, every agent's `y`, the chunk's
/// link and input normals (`zi` empty without input noise), the centre.
#[cfg(target_arch = "x86_64")]
struct GaussianChunk<'a> {
    x: &'a mut [lanes::V],
    y: &'a [lanes::V],
    y_next: &'a mut [lanes::V],
    z: &'a [lanes::V],
    zi: &'a [lanes::V],
    first: usize,
    centre: &'a [lanes::V],
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::{AnalyzeOptions, analyze_with};

    /// The AVX-512, AVX2 and plain builds of the lane kernels give the same
    /// bits (what makes results independent of the machine's vector unit).
    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        let scenarios = [
            crate::scenario::PAPER_EXAMPLE.to_string(),
            crate::scenario::PAPER_EXAMPLE.replace("variance = 1.5", "model = \"dropout\"\ndelivery = 0.7"),
            // Band links in the middle chunks, input noise, a state of
            // dimension 3.
            "[agent]\nA = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]]\nB = [[0.0], [0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 200\nfamily = \"ring-lattice\"\nneighbors = 2\n\
             [channel]\nvariance = 0.3\ninput_variance = 0.05\n[protocol]\nalpha = 0.05\ndelta = 0.9\n"
                .to_string(),
            // Unequal link variances (the per-link sums), degrees 2 to 9.
            "[agent]\nA = [[1.0, 0.2], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 150\nfamily = \"watts-strogatz\"\nneighbors = 4\nrewire = 0.4\nseed = 3\n\
             [channel]\nvariance = 0.2\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.6\n\
             [[channel.link]]\nfrom = 7\nto = 9\nvariance = 0.05\n[protocol]\nalpha = 0.02\ndelta = 0.9\n"
                .to_string(),
        ];
        for text in &scenarios {
            let s = Scenario::from_toml(text, std::path::Path::new(".")).unwrap();
            let opts_a = AnalyzeOptions {
                exact: false,
                ..AnalyzeOptions::default()
            };
            let (_, design) = analyze_with(&s, opts_a).unwrap();
            let sim = Simulator::new(&s, &design, NoiseSampling::Aggregated);
            assert!(sim.vectorised());
            if text.contains("agents = 200") {
                // The middle chunks of the ring lattice run the band's
                // loads, the first and the last (its ends) the general ones.
                assert_eq!(sim.band, 2);
                assert_eq!(sim.banded, [false, true, true, false]);
            }
            if text.contains("channel.link") {
                assert!(sim.uniform_var.is_none());
                // Both the unrolled degrees and the general loop.
                let degree = |i: usize| sim.in_start[i + 1] - sim.in_start[i];
                assert!((0..sim.agents).any(|i| degree(i) <= 8) && (0..sim.agents).any(|i| degree(i) > 8));
            }
            let mut opts = RunOptions::from_scenario(&s);
            opts.steps = 60;
            opts.x0 = InitialState::Random { scale: 1.0 };
            let recorded: Vec<usize> = (0..=opts.steps).collect();
            let (na, n) = (s.graph.agents(), s.agent.states());
            let runs = 0..lanes::LANES - 1;
            let mut rel_plain = vec![0.0; recorded.len() * na * n];
            let plain = sim
                .lane_block_with(Isa::Plain, runs.clone(), &opts, &recorded, &mut rel_plain, None)
                .unwrap();
            let bits = |r: &[RunRecord]| -> Vec<Vec<u64>> {
                r.iter()
                    .map(|x| x.disagreement.iter().map(|v| v.to_bits()).collect())
                    .collect()
            };
            assert!(plain.iter().all(|r| r.disagreement.len() == opts.steps + 1));
            #[cfg(target_arch = "x86_64")]
            for (isa, present) in [
                (
                    Isa::Avx2,
                    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
                ),
                (Isa::Avx512, std::is_x86_feature_detected!("avx512f")),
            ] {
                if !present {
                    continue;
                }
                let mut rel = vec![0.0; recorded.len() * na * n];
                let out = sim
                    .lane_block_with(isa, runs.clone(), &opts, &recorded, &mut rel, None)
                    .unwrap();
                assert_eq!(bits(&out), bits(&plain), "{isa:?}");
                assert!(
                    rel.iter()
                        .zip(&rel_plain)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{isa:?}: relative states"
                );
            }
        }
    }
}

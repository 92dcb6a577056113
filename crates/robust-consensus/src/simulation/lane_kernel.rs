//! The lane kernels: [`LANES`](super::lanes::LANES) runs side by side
//! through one fused in-place pass per step (module docs of [`super`]),
//! compiled for AVX-512F, AVX2 with FMA or the baseline ([`super::isa`]),
//! the agents cut in tiles that two threads share ([`super::tiles`]).

use super::*;

/// How many agents ahead the one-input passes prefetch the neighbours'
/// `y` where the graph has no band ([`Simulator::prefetch_inputs`]): on
/// bench-regular (a random 6-regular graph, `y` of 640 kB beyond a 512 kB
/// L2) under AVX2, 8 % off the run with 4, the same with 2, slower with 8
/// or 16 (medians of 7, alternated). The AVX-512 chunks do not prefetch:
/// on a Zen 5 processor 0, 4, 8 or 16 ahead were within 2 % before their
/// link sums were grouped, and a prefetch of the next chunk's links during
/// the grouped chunk's updates made it 7 to 17 % slower.
const PREFETCH_SINGLE: usize = 4;

impl Simulator {
    /// Whether the lane kernels apply (a deterministic, aggregated-Gaussian
    /// or dropout kernel, and at most [`lanes::MAX_INPUTS`] inputs).
    pub(super) fn vectorised(&self) -> bool {
        self.m <= lanes::MAX_INPUTS
            && self.kernel != Kernel::General
            && (self.switching.is_none() || self.lane_modes.is_some())
    }

    /// Up to [`LANES`](lanes::LANES) runs side by side (module docs of
    /// [`lanes`]), with the per-step pass compiled for AVX-512F or AVX2 with
    /// FMA when the processor has them (chosen at run time). With the same
    /// operations in the same order, each multiply-add written as a fused
    /// one (a single rounding, so the same result in hardware or in the
    /// baseline's `f64::mul_add`), the AVX-512, the AVX2 and the baseline
    /// code give the same bits. With `helped` (and two or more tiles), a
    /// helper thread shares every pass ([`Simulator::lane_block_with`]).
    pub(super) fn lane_block(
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
    pub(super) fn lane_block_with(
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
        let mut x = lanes::Lines::zeros(na * n, "the states of a block of runs")?;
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
        let m = self.m;
        let mut y = lanes::Lines::zeros(na * m, "the inputs of a block of runs")?;
        let mut y_next = lanes::Lines::zeros(na * m, "the inputs of a block of runs")?;
        let mut tile_sums: Vec<V> = vec![[0.0; LANES]; tiles * n];
        let mut tile_d: Vec<V> = vec![[0.0; LANES]; tiles];
        let mut sums: Vec<V> = vec![[0.0; LANES]; n];
        let mut scratch = self.scratch();
        // y = αK x(0) and the column sums of x(0), tile by tile as the
        // passes produce them for the states they write.
        for (t, ts) in tile_sums.chunks_exact_mut(n).enumerate() {
            for i in t * TILE..((t + 1) * TILE).min(na) {
                self.lane_inputs(&x[i * n..(i + 1) * n], &mut y[i * m..(i + 1) * m]);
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
                    modes: Vec::new(),
                })
            })
            .collect::<Result<_, OutOfMemory>>()?;
        let mut alive = [false; LANES];
        alive[..active].iter_mut().for_each(|a| *a = true);
        // Markov switching: each lane's mode chain, drawn as the scalar
        // kernel draws a run's (`modes.rs`).
        let switching = self.switching.as_deref().zip(self.lane_modes.as_deref());
        let mut chains: Vec<Xoshiro256PlusPlus> = match switching {
            Some(_) => (0..LANES)
                .map(|l| {
                    let run = (r0 + l.min(active - 1)) as u64;
                    Xoshiro256PlusPlus::seed_from_u64(run_seed(opts.seed ^ MODE_CHAIN_SEED, run))
                })
                .collect(),
            None => Vec::new(),
        };
        let mut mode = [0usize; LANES];
        if let Some((sw, _)) = switching {
            for (m, chain) in mode.iter_mut().zip(chains.iter_mut()) {
                *m = Switching::pick(&sw.initial, chain.random::<f64>());
            }
        }
        let saving = r0 < opts.save_runs;
        // x(k) as it was before the step overwrote it, at the steps whose
        // states are recorded or saved: each tile copies its agents' states
        // in the pass that overwrites them.
        let keeps = !recorded.is_empty() || saving;
        let mut before =
            lanes::Lines::zeros(if keeps { na * n } else { 0 }, "the states of a block of runs")?;
        // The relative states of a recorded step are added in by the tiles
        // of the next pass (from `before`, for the runs still alive after
        // the step's divergence test, relative to agent 1's state kept in
        // `first`), or here after the last pass.
        let mut first: Vec<V> = vec![[0.0; LANES]; n];
        let mut pending: Option<PendingRecord> = None;
        let rel_base = relative.as_mut_ptr();
        let mut centre: Vec<V> = vec![[0.0; LANES]; n];
        let mut next_rec = 0;
        // The link sums computed in the traversal order ([`super::order`]),
        // agent `i`'s two at `2i` and `2i + 1`.
        let ordered = self.ordered_links(isa) && switching.is_none();
        let mut link_sums = lanes::Lines::zeros(
            if ordered { 2 * na } else { 0 },
            "the link sums of a block of runs",
        )?;
        for k in 0..=opts.steps {
            let record_now = next_rec < recorded.len() && recorded[next_rec] == k;
            let last = k == opts.steps;
            let keep = (record_now || saving) && !last;
            let step = switching.map(|(_, lm)| LaneStep::new(lm, &mode));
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
                let sums_ptr = if ordered {
                    link_sums.as_mut_ptr().cast::<[V; 2]>()
                } else {
                    std::ptr::null_mut()
                };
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
                    modes: step.as_ref().map_or(std::ptr::null(), |s| s as *const LaneStep),
                    link_sums: sums_ptr,
                    links_only: false,
                };
                // Where the traversal order is used, the link sums in that
                // order first, in a pass of their own (each agent's sums
                // are read by whichever thread runs its tile of the next).
                let links = TilePass {
                    links_only: true,
                    copy: false,
                    pending: None,
                    ..pass
                };
                for p in [ordered.then_some(links), Some(pass)].into_iter().flatten() {
                    next_tile.0.store(0, Ordering::Relaxed);
                    match relay {
                        Some(relay) => relay.run(p, |p| self.work_tiles(isa, p, &mut scratch, false)),
                        None => self.work_tiles(isa, p, &mut scratch, false),
                    }
                }
                std::mem::swap(&mut y, &mut y_next);
                in_tile_order(&tile_sums, &mut sums);
                let mut d = [[0.0; LANES]];
                in_tile_order(&tile_d, &mut d);
                d[0]
            };
            let size = self.lane_size(&centre);
            let norm2: V = std::array::from_fn(|l| d[l] + size[l]);
            let xk: &[V] = if keep { &before } else { &x };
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
                if switching.is_some() {
                    rec.modes.push(mode[l] as u8);
                }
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
            if last || !alive.iter().any(|&a| a) || (k % STOP_CHECK_STEPS == 0 && opts.stopped()) {
                break;
            }
            if let Some((sw, _)) = switching {
                for (m, chain) in mode.iter_mut().zip(chains.iter_mut()) {
                    *m = Switching::pick(&sw.transition[*m], chain.random::<f64>());
                }
            }
        }
        if let Some(rec) = pending.take() {
            // SAFETY: no pass runs any more; `rel` is the record's part of `relative`.
            unsafe { rec.add(std::slice::from_raw_parts_mut(rec.rel, na * n), &before) };
        }
        Ok(records)
    }

    /// Whether the one-input AVX-512 chunks run with the link sums
    /// computed beforehand in the traversal order ([`super::order`]): an
    /// order was found (one input, `n ≤ 4`, aggregated Gaussian links
    /// without a band or switching: `Simulator::new`).
    pub(super) fn ordered_links(&self, isa: Isa) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            isa == Isa::Avx512 && !self.order.is_empty()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = isa;
            false
        }
    }

    /// `y_i = αK x_i ∈ ℝᵐ` of every lane, row by row ([`gain`]).
    #[inline(always)]
    pub(super) fn lane_inputs(&self, xi: &[lanes::V], yi: &mut [lanes::V]) {
        let n = xi.len();
        for (p, out) in yi.iter_mut().enumerate() {
            *out = gain(&self.ak[p * n..(p + 1) * n], xi);
        }
    }

    /// The variances of the incoming links `s..e` of one receiver.
    #[inline(always)]
    pub(super) fn link_var(&self, s: usize, e: usize) -> lanes::Var<'_> {
        match self.uniform_var {
            Some(v) => lanes::Var::Uniform(v),
            None => lanes::Var::PerLink(&self.in_var[s..e]),
        }
    }

    /// The centre of the disagreement: the mean of the agents' states
    /// (`sums / N`), or the leader's state.
    pub(super) fn lane_centre(&self, x: &[lanes::V], sums: &[lanes::V], c: &mut [lanes::V]) {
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
    pub(super) fn lane_size(&self, c: &[lanes::V]) -> lanes::V {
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
    pub(super) fn lane_disagreement(&self, x: &[lanes::V], c: &[lanes::V]) -> lanes::V {
        use lanes::LANES;
        let n = self.n;
        let shares: Vec<lanes::V> = x
            .chunks(TILE * n)
            .map(|xs| {
                let mut d = [0.0; LANES];
                for xi in xs.chunks_exact(n) {
                    add_disagreement(&mut d, xi, c);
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
    pub(super) fn lane_pass(&self, isa: Isa, p: Part<'_>) -> lanes::V {
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx512` is only detected where the processor has it.
            Isa::Avx512 => unsafe { self.lane_pass_avx512(p) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::Avx2` is only detected where the processor has it.
            Isa::Avx2 => unsafe { self.lane_pass_avx2(p) },
            Isa::Plain => self.lane_pass_dims::<false, false>(p),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    pub(super) fn lane_pass_avx512(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_dims::<true, false>(p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn lane_pass_avx2(&self, p: Part<'_>) -> lanes::V {
        self.lane_pass_dims::<false, true>(p)
    }

    /// The state dimension fixed at compile time for 1 to 4 (so the small
    /// loops over it unroll).
    #[inline(always)]
    pub(super) fn lane_pass_dims<const WIDE: bool, const AVX2: bool>(&self, p: Part<'_>) -> lanes::V {
        if self.m > 1 {
            return self.lane_multi_dims::<WIDE, AVX2>(p);
        }
        match self.n {
            1 => self.lane_pass_impl::<WIDE, AVX2, 1>(p),
            2 => self.lane_pass_impl::<WIDE, AVX2, 2>(p),
            3 => self.lane_pass_impl::<WIDE, AVX2, 3>(p),
            4 => self.lane_pass_impl::<WIDE, AVX2, 4>(p),
            _ => self.lane_pass_impl::<WIDE, AVX2, 0>(p),
        }
    }

    /// One step of every lane (single input) for the agents of one tile,
    /// in place: returns the tile's share of `D(k)` of the state it reads,
    /// overwrites it with `x(k + 1)`, writes `y = αK x(k + 1)` and leaves
    /// the tile's column sums of `x(k + 1)` in `sums`. One pass over the
    /// agents, in chunks of [`CHUNK`] whose normals are drawn together.
    /// `NS` is the state dimension when known at compile time, or 0.
    #[inline(always)]
    pub(super) fn lane_pass_impl<const WIDE: bool, const AVX2: bool, const NS: usize>(
        &self,
        p: Part<'_>,
    ) -> lanes::V {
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
            modes,
            link_sums,
        } = p;
        let Scratch { by_tile, z, zi, xi } = scratch;
        let by_tile = *by_tile;
        // Markov switching in the lanes: each union link's modes; mixed
        // kinds or per-mode input channels in the generic loop only.
        let mask: &[u8] = self.lane_modes.as_ref().map_or(&[], |m| &m.mask);
        let lane_modes = self.lane_modes.as_deref();
        let uniform_modes = lane_modes.is_none_or(|m| m.uniform());
        let mixed = lane_modes.is_some_and(|m| m.dropout_modes != 0);
        sums_next.iter_mut().for_each(|v| *v = [0.0; LANES]);
        let mut d = [0.0; LANES];
        let threshold = self.dropout_threshold;
        let end = first + y_next.len();
        // The tile's normals at once where the scratch is for a tile's
        // (`Simulator::scratch`: nothing else draws in between), so that
        // the ziggurat's table is read from L1 for 256 agents in a row
        // rather than 64 (the link sums between two chunks' draws evict
        // it): bench-ring and bench-regular 0.93–0.95 of the time.
        let chunk = if by_tile {
            CHUNK
        } else {
            z.len().max(zi.len()).max(1)
        };
        if by_tile {
            rng.fill_normals(&mut z[..end - first]);
        }
        for c0 in (first..end).step_by(chunk) {
            let c1 = (c0 + chunk).min(end);
            if self.kernel == Kernel::AggregatedGaussian && !by_tile {
                rng.fill_normals(&mut z[..c1 - c0]);
            }
            let z: &[lanes::V] = if by_tile {
                &z[c0 - first..c1 - first]
            } else {
                &z[..(c1 - c0).min(z.len())]
            };
            if !self.input_sd.is_empty() {
                rng.fill_normals(&mut zi[..c1 - c0]);
            }
            #[cfg(target_arch = "x86_64")]
            if WIDE && NS > 0 && self.kernel == Kernel::AggregatedGaussian && uniform_modes {
                let chunk = GaussianChunk {
                    x: &mut x[(c0 - first) * n..(c1 - first) * n],
                    y,
                    y_next: &mut y_next[c0 - first..c1 - first],
                    z,
                    zi: &zi[..if zi.is_empty() { 0 } else { c1 - c0 }],
                    first: c0,
                    centre: c,
                    modes,
                    link_sums,
                };
                if modes.is_some() {
                    // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                    unsafe { self.gaussian_chunk_avx512::<NS, 0, true>(chunk, &mut d, sums_next) };
                    continue;
                }
                let band = if self.band > 0 && self.banded[c0 / CHUNK] {
                    self.band
                } else {
                    0
                };
                // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                unsafe {
                    match band {
                        0 => self.gaussian_chunk_avx512::<NS, 0, false>(chunk, &mut d, sums_next),
                        1 => self.gaussian_chunk_avx512::<NS, 1, false>(chunk, &mut d, sums_next),
                        2 => self.gaussian_chunk_avx512::<NS, 2, false>(chunk, &mut d, sums_next),
                        3 => self.gaussian_chunk_avx512::<NS, 3, false>(chunk, &mut d, sums_next),
                        _ => self.gaussian_chunk_avx512::<NS, 4, false>(chunk, &mut d, sums_next),
                    }
                };
                continue;
            }
            for i in c0..c1 {
                let q = i - first;
                #[cfg(target_arch = "x86_64")]
                if self.band == 0 {
                    self.prefetch_inputs::<1>(y, i + PREFETCH_SINGLE);
                }
                let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                let yi = y[i];
                let mut u = [0.0; LANES];
                match (self.kernel, modes) {
                    (Kernel::AggregatedGaussian, Some(step)) => {
                        let lv = modes::agent_link_var(lane_modes, s, e);
                        let (from, mk) = (&self.in_from[s..e], &mask[s..e]);
                        // Mixed kinds: the dropout lanes' draws too.
                        #[cfg(target_arch = "x86_64")]
                        if WIDE && mixed {
                            // SAFETY: `WIDE` is set only by `lane_pass_avx512`,
                            // which this pass is inlined into.
                            u = unsafe {
                                modes::mixed_links_avx512(y, from, mk, step, lv, &z[i - c0], i, rng)
                            };
                        } else {
                            let draws = if mixed { Some(&mut *rng) } else { None };
                            u = modes::aggregated_modes(y, from, mk, step, lv, &z[i - c0], i, draws);
                        }
                        #[cfg(not(target_arch = "x86_64"))]
                        {
                            let draws = if mixed { Some(&mut *rng) } else { None };
                            u = modes::aggregated_modes(y, from, mk, step, lv, &z[i - c0], i, draws);
                        }
                    }
                    #[cfg(target_arch = "x86_64")]
                    (Kernel::Dropout, Some(step)) if WIDE => {
                        let (from, mk) = (&self.in_from[s..e], &mask[s..e]);
                        let u = std::slice::from_mut(&mut u);
                        // SAFETY: `WIDE` is set only by `lane_pass_avx512`,
                        // which this pass is inlined into.
                        unsafe { modes::dropout_modes_links_avx512::<1>(y, from, mk, step, i, rng, u) };
                    }
                    (Kernel::Dropout, Some(step)) => {
                        for (&j, &mk) in self.in_from[s..e].iter().zip(&mask[s..e]) {
                            let yj = &y[j as usize];
                            let r = rng.next_u32();
                            let k = step.lanes[mk as usize];
                            for l in 0..LANES {
                                let g = if r[l] < step.threshold[l] && k >> l & 1 != 0 {
                                    1.0
                                } else {
                                    0.0
                                };
                                u[l] += g * (yi[l] - yj[l]);
                            }
                        }
                    }
                    (Kernel::AggregatedGaussian, None) => {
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
                    #[cfg(target_arch = "x86_64")]
                    (Kernel::Dropout, None) if WIDE => {
                        // SAFETY: `WIDE` is set only by `lane_pass_avx512`.
                        u = unsafe { dropout_links_avx512(y, &self.in_from[s..e], i, threshold, rng) };
                    }
                    #[cfg(target_arch = "x86_64")]
                    (Kernel::Dropout, None) if AVX2 => {
                        // SAFETY: `AVX2` is set only by `lane_pass_avx2`,
                        // which this pass is inlined into.
                        unsafe {
                            isa::dropout_multi_avx2::<1>(
                                y,
                                &self.in_from[s..e],
                                i,
                                threshold,
                                rng,
                                std::slice::from_mut(&mut u),
                            )
                        };
                    }
                    (Kernel::Dropout, None) => {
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
                self.input_channel(std::slice::from_mut(&mut u), i, modes, zi, i - c0);
                let state = &mut x[q * n..(q + 1) * n];
                let mut xi_small = [[0.0; LANES]; 4];
                let xi: &mut [lanes::V] = if n <= 4 { &mut xi_small[..n] } else { &mut xi[..] };
                xi.copy_from_slice(state);
                add_disagreement(&mut d, xi, c);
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

    /// `(Σⱼ cⱼ, Σⱼ σⱼ² cⱼ²)` of the rows `rows` of a link table (`start`,
    /// `lines`, `var` as `in_start`, `in_lines`, `in_var`), row `r` the links
    /// of agent `agent(r)`, handed to `put(r, sums)` with the second sum
    /// times the one variance where there is one (as
    /// [`scaled_links_avx512`] gives them): eight rows side by side where
    /// they have the same degree, else four (unmasked where their degrees
    /// are equal, masked otherwise: [`grouped_links_avx512`]), or one by
    /// one for the last rows and where the links the masked loop reads past
    /// a row's own would run off the table.
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn grouped_rows_avx512(
        &self,
        y: &[lanes::V],
        (start, from, var): (&[usize], &[u32], &[f64]),
        rows: std::ops::Range<usize>,
        agent: impl Fn(usize) -> usize,
        mut put: impl FnMut(usize, (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d)),
    ) {
        use std::arch::x86_64::*;
        // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
        let load = |v: &lanes::V| unsafe { _mm512_loadu_pd(v.as_ptr()) };
        let scale = |(s1, s2): (__m512d, __m512d)| match self.uniform_var {
            Some(v) => (s1, _mm512_mul_pd(_mm512_set1_pd(v), s2)),
            None => (s1, s2),
        };
        let degree = |r: usize| start[r + 1] - start[r];
        // The rows `r..r + G` if they have one degree.
        let equal = |r: usize, g: usize| -> Option<usize> {
            let d = degree(r);
            (r + 1..r + g).all(|q| degree(q) == d).then_some(d)
        };
        // SAFETY (every call of `grouped_links_avx512` here): this function
        // and its closures are compiled for AVX-512F, and `from` is a table
        // of `y` offsets (the caller's).
        let single = |r: usize| -> (__m512d, __m512d) {
            let (yi, st, deg) = ([load(&y[agent(r)])], [start[r]], [degree(r)]);
            match self.uniform_var {
                Some(_) => unsafe { grouped_links_avx512::<1, false, false>(y, yi, from, &[], st, deg)[0] },
                None => unsafe { grouped_links_avx512::<1, true, false>(y, yi, from, var, st, deg)[0] },
            }
        };
        let mut r = rows.start;
        while r < rows.end {
            if r + 8 <= rows.end
                && let Some(d) = equal(r, 8)
            {
                let group: [usize; 8] = std::array::from_fn(|a| r + a);
                let (yi, st) = (group.map(|r| load(&y[agent(r)])), group.map(|r| start[r]));
                let sums = match self.uniform_var {
                    Some(_) => unsafe {
                        grouped_links_avx512::<8, false, false>(y, yi, from, &[], st, [d; 8])
                    },
                    None => unsafe { grouped_links_avx512::<8, true, false>(y, yi, from, var, st, [d; 8]) },
                };
                for (&r, s) in group.iter().zip(sums) {
                    put(r, scale(s));
                }
                r += 8;
            } else if r + 4 <= rows.end {
                let group = [r, r + 1, r + 2, r + 3];
                let (yi, st) = (group.map(|r| load(&y[agent(r)])), group.map(|r| start[r]));
                let deg = group.map(degree);
                let max = deg.iter().copied().max().unwrap_or(0);
                let sums = match (equal(r, 4), self.uniform_var) {
                    (Some(_), Some(_)) => unsafe {
                        grouped_links_avx512::<4, false, false>(y, yi, from, &[], st, deg)
                    },
                    (Some(_), None) => unsafe {
                        grouped_links_avx512::<4, true, false>(y, yi, from, var, st, deg)
                    },
                    _ if st.iter().any(|&s| s + max > from.len()) => group.map(single),
                    (None, Some(_)) => unsafe {
                        grouped_links_avx512::<4, false, true>(y, yi, from, &[], st, deg)
                    },
                    (None, None) => unsafe {
                        grouped_links_avx512::<4, true, true>(y, yi, from, var, st, deg)
                    },
                };
                for (&r, s) in group.iter().zip(sums) {
                    put(r, scale(s));
                }
                r += 4;
            } else {
                put(r, scale(single(r)));
                r += 1;
            }
        }
    }

    /// [`Simulator::grouped_rows_avx512`] for the chunk of agents from
    /// `first` (a multiple of [`CHUNK`]) whose agents all have degree `D`
    /// (`chunk_degree`): the same sums, eight agents side by side
    /// ([`grouped_links_avx512`] unmasked), without testing each group's
    /// degrees or loading where its links start (`first`'s plus `D` per
    /// agent): bench-regular's loop 0.90–0.93 of the time of the general
    /// rows (medians of 11, alternated).
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn even_rows_avx512<const D: usize, const PER_LINK: bool>(
        &self,
        y: &[lanes::V],
        first: usize,
        mut put: impl FnMut(usize, (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d)),
    ) {
        use std::arch::x86_64::*;
        let (from, var) = (&self.in_lines[..], &self.in_var[..]);
        let base = self.in_start[first];
        assert!(first + CHUNK <= y.len() && self.in_start[first + CHUNK] == base + CHUNK * D);
        let uniform = _mm512_set1_pd(self.uniform_var.unwrap_or(0.0));
        for g in (0..CHUNK).step_by(8) {
            let r = first + g;
            let mut yi = [_mm512_setzero_pd(); 8];
            let mut st = [0; 8];
            for a in 0..8 {
                // SAFETY: a `V` is 8 contiguous f64, loaded unaligned.
                yi[a] = unsafe { _mm512_loadu_pd(y[r + a].as_ptr()) };
                st[a] = base + (g + a) * D;
            }
            // SAFETY: this function is compiled for AVX-512F; `in_lines`
            // holds where each agent's `y` starts.
            let sums = if PER_LINK {
                unsafe { grouped_links_avx512::<8, true, false>(y, yi, from, var, st, [D; 8]) }
            } else {
                unsafe { grouped_links_avx512::<8, false, false>(y, yi, from, &[], st, [D; 8]) }
            };
            for (a, (s1, s2)) in sums.into_iter().enumerate() {
                put(
                    r + a,
                    if PER_LINK {
                        (s1, s2)
                    } else {
                        (s1, _mm512_mul_pd(uniform, s2))
                    },
                );
            }
        }
    }

    /// The link sums of the agents at `positions` of the traversal order
    /// (a tile of it, [`super::order`]) into their entries of `out`
    /// (indexed by agent), over the link tables laid out in that order
    /// ([`Simulator::grouped_rows_avx512`]).
    ///
    /// # Safety
    /// The processor must support AVX-512F; `out` holds an entry for every
    /// agent, and no one else reads or writes those of these agents
    /// meanwhile.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn order_links_avx512(
        &self,
        y: &[lanes::V],
        positions: std::ops::Range<usize>,
        out: *mut [lanes::V; 2],
    ) {
        use std::arch::x86_64::*;
        let o = &self.ordered;
        let agent = |p: usize| self.order[p] as usize;
        self.grouped_rows_avx512(
            y,
            (&o.start, &o.lines, &o.var),
            positions,
            agent,
            |p, (s1, s2)| {
                // SAFETY: `out` has an entry for every agent (the caller's
                // promise); a `V` is 8 contiguous f64, stored unaligned.
                unsafe {
                    let o = &mut *out.add(agent(p));
                    _mm512_storeu_pd(o[0].as_mut_ptr(), s1);
                    _mm512_storeu_pd(o[1].as_mut_ptr(), s2);
                }
            },
        );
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
    pub(super) fn gaussian_chunk_avx512<const NS: usize, const BAND: usize, const MODES: bool>(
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
        // Markov switching: the union links' modes and the lanes' step.
        let mask: &[u8] = self.lane_modes.as_ref().map_or(&[], |m| &m.mask);
        // Without a band, the link sums of the whole chunk first, eight or
        // four agents side by side ([`Simulator::grouped_rows_avx512`]; `y`
        // is read and `y_next` written, so the order changes nothing),
        // unless the pass before computed them in the traversal order.
        // (Drawing the normals of each eight agents just before their sums,
        // so that the draws' arithmetic would fill the time the sums wait
        // for the neighbours' `y`, was no faster on bench-regular.)
        let ordered = !p.link_sums.is_empty();
        let grouped = BAND == 0 && !MODES && !ordered;
        let mut link_sums = [std::mem::MaybeUninit::<(__m512d, __m512d)>::uninit(); CHUNK];
        let even = match self.chunk_degree.get(p.first / CHUNK) {
            Some(&d) if grouped && p.y_next.len() == CHUNK && p.first.is_multiple_of(CHUNK) => d,
            _ => 0,
        };
        if even > 0 {
            let first = p.first;
            let put = |i: usize, sums| {
                link_sums[i - first].write(sums);
            };
            macro_rules! by_degree {
                ($per_link:literal) => {
                    match even {
                        1 => self.even_rows_avx512::<1, $per_link>(p.y, first, put),
                        2 => self.even_rows_avx512::<2, $per_link>(p.y, first, put),
                        3 => self.even_rows_avx512::<3, $per_link>(p.y, first, put),
                        4 => self.even_rows_avx512::<4, $per_link>(p.y, first, put),
                        5 => self.even_rows_avx512::<5, $per_link>(p.y, first, put),
                        6 => self.even_rows_avx512::<6, $per_link>(p.y, first, put),
                        7 => self.even_rows_avx512::<7, $per_link>(p.y, first, put),
                        _ => self.even_rows_avx512::<8, $per_link>(p.y, first, put),
                    }
                };
            }
            match self.uniform_var {
                Some(_) => by_degree!(false),
                None => by_degree!(true),
            }
        } else if grouped {
            let (first, table) = (
                p.first,
                (&self.in_start[..], &self.in_lines[..], &self.in_var[..]),
            );
            self.grouped_rows_avx512(
                p.y,
                table,
                first..first + p.y_next.len(),
                |i| i,
                |i, sums| {
                    link_sums[i - first].write(sums);
                },
            );
        }
        for (q, (xq, yq)) in p.x.chunks_exact_mut(NS).zip(p.y_next.iter_mut()).enumerate() {
            let i = p.first + q;
            let yi = load(&p.y[i]);
            let (s1, s2) = if MODES {
                // Markov switching: each link's adds masked to the lanes
                // whose mode has it ([`modes::masked_links_avx512`]).
                let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                let step = p.modes.expect("a step with the lanes' modes");
                let lv = modes::agent_link_var(self.lane_modes.as_deref(), s, e);
                // SAFETY: this chunk is compiled for AVX-512F.
                unsafe {
                    modes::masked_scaled_links_avx512(p.y, yi, &self.in_from[s..e], &mask[s..e], step, lv)
                }
            } else if BAND > 0 {
                // The same sums with the neighbours at fixed distances,
                // and the same product by the one variance.
                let (s1, s2) = band_links_avx512::<BAND>(p.y, yi, i);
                (s1, _mm512_mul_pd(band_var, s2))
            } else if ordered {
                // Computed in the traversal order by the pass before.
                let [s1, s2] = &p.link_sums[i];
                (load(s1), load(s2))
            } else {
                // SAFETY: written for every agent of the chunk above.
                unsafe { link_sums[q].assume_init() }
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
}

/// `Σₜ rowₜ xₜ` of every lane: `αK x` for the row `αK` (single input),
/// or a row of `A x`. The exact operations, which every build repeats:
/// `row₀ x₀`, then `fma(rowₜ, xₜ, ·)` for `t = 1, 2, …`.
#[inline(always)]
pub(super) fn gain(row: &[f64], x: &[lanes::V]) -> lanes::V {
    let mut acc = x[0].map(|v| row[0] * v);
    for (&k, xv) in row.iter().zip(x).skip(1) {
        for l in 0..lanes::LANES {
            acc[l] = k.mul_add(xv[l], acc[l]);
        }
    }
    acc
}

/// `d ← d + Σₜ (xₜ − cₜ)²` of every lane, each term by `fma(e, e, d)` in
/// `t` order: an agent's share of `D` (every lane pass, and
/// [`Simulator::lane_disagreement`]).
#[inline(always)]
pub(super) fn add_disagreement(d: &mut lanes::V, x: &[lanes::V], c: &[lanes::V]) {
    for (v, cs) in x.iter().zip(c) {
        for l in 0..lanes::LANES {
            let e = v[l] - cs[l];
            d[l] = e.mul_add(e, d[l]);
        }
    }
}

/// `u ← u·fma(σ̃, z̃, 1)` of every lane, for every input: the input
/// channel's gain on the whole input.
#[inline(always)]
pub(super) fn input_gain(u: &mut [lanes::V], sd: f64, z: &lanes::V) {
    for up in u {
        for l in 0..lanes::LANES {
            up[l] *= sd.mul_add(z[l], 1.0);
        }
    }
}

/// One thread's buffers for a pass: a chunk's link and input normals, and
/// one agent's state.
pub(super) struct Scratch {
    /// Whether `z` holds a tile's normals, drawn at once
    /// ([`Simulator::scratch`]), rather than a chunk's.
    pub(super) by_tile: bool,
    pub(super) z: lanes::Lines,
    pub(super) zi: lanes::Lines,
    pub(super) xi: lanes::Lines,
}

/// One tile of a lane block for one pass: its agents' states (agent
/// `first` on), the centre, `y` of every agent, its agents' next `y`, the
/// thread's buffers, the tile's column sums and its generators.
pub(super) struct Part<'a> {
    pub(super) x: &'a mut [lanes::V],
    pub(super) first: usize,
    pub(super) centre: &'a [lanes::V],
    pub(super) y: &'a [lanes::V],
    pub(super) y_next: &'a mut [lanes::V],
    pub(super) scratch: &'a mut Scratch,
    pub(super) sums: &'a mut [lanes::V],
    pub(super) rng: &'a mut lanes::LaneRng,
    /// The lanes' modes at this step (Markov switching in the lanes).
    pub(super) modes: Option<&'a LaneStep>,
    /// Every agent's link sums, computed beforehand in the traversal
    /// order (one input, AVX-512), or empty.
    pub(super) link_sums: &'a [[lanes::V; 2]],
}

/// The relative states of a recorded step, still to be added in: where
/// (`rel`, the step's `N × n` entries of the block's sums), agent 1's
/// state at that step (`first`, `n` values), and the runs alive after its
/// divergence test (`lanes[..count]`).
#[derive(Clone, Copy)]
pub(super) struct PendingRecord {
    pub(super) rel: *mut f64,
    pub(super) first: *const lanes::V,
    pub(super) n: usize,
    pub(super) lanes: [usize; lanes::LANES],
    pub(super) count: usize,
}

impl PendingRecord {
    /// Adds `Σₗ (xᵢ[l] − x₁[l])` over the record's runs `l`, in lane order
    /// (the order of the scalar kernel and of any other block size), into
    /// `rel` for the agents whose states `xs` holds (the same agents).
    ///
    /// # Safety
    /// `first` must point to `n` values that nobody writes meanwhile.
    pub(super) unsafe fn add(&self, rel: &mut [f64], xs: &[lanes::V]) {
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

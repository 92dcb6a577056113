//! The tile scheduler: a lane block's agents in tiles of [`TILE`]
//! agents, taken in turn by the block's thread and its helper
//! ([`super::relay`]) from either end of a shared counter, with the
//! shares of every sum added in tile order so the bits do not depend on
//! which thread ran which tile.

use super::*;

impl Simulator {
    /// The number of tiles of [`TILE`] agents.
    pub(super) fn tiles(&self) -> usize {
        self.agents.div_ceil(TILE)
    }

    /// One thread's buffers for its passes.
    pub(super) fn scratch(&self) -> Scratch {
        let chunk = CHUNK.min(self.agents);
        let gaussian = self.kernel == Kernel::AggregatedGaussian;
        // The normals of a whole tile at once where nothing else draws in
        // between (no input noise, no switching): the same draws as chunk
        // by chunk (each lane's in turn).
        let by_tile =
            gaussian && self.input_sd.is_empty() && self.lane_modes.is_none() && self.agents > CHUNK;
        Scratch {
            by_tile,
            z: lanes::Lines::small(if by_tile {
                TILE.min(self.agents) * self.m
            } else if gaussian {
                chunk * self.m
            } else {
                0
            }),
            zi: lanes::Lines::small(if self.input_sd.is_empty() { 0 } else { chunk }),
            xi: lanes::Lines::small(self.n),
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
    pub(super) fn work_tiles(&self, isa: Isa, p: TilePass, scratch: &mut Scratch, from_back: bool) {
        let (na, n, m, tiles) = (self.agents, self.n, self.m, self.tiles() as u64);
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
            #[cfg(target_arch = "x86_64")]
            if p.links_only {
                // SAFETY: the agents of this tile of the order are this
                // thread's (each agent is in one tile of it), so their
                // entries of the link sums are; nobody writes `y` during
                // the pass, and `links_only` is set for AVX-512 only.
                unsafe {
                    let y = std::slice::from_raw_parts(p.y, na * m);
                    self.order_links_avx512(y, a..b, p.link_sums);
                }
                continue;
            }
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
                    y: std::slice::from_raw_parts(p.y, na * m),
                    y_next: std::slice::from_raw_parts_mut(p.y_next.add(a * m), (b - a) * m),
                    scratch,
                    sums: std::slice::from_raw_parts_mut(p.sums.add(t * n), n),
                    rng: &mut (*p.rngs.add(t)).0,
                    modes: p.modes.as_ref(),
                    link_sums: if p.link_sums.is_null() {
                        &[]
                    } else {
                        std::slice::from_raw_parts(p.link_sums, na)
                    },
                };
                *p.d.add(t) = self.lane_pass(isa, part);
            }
        }
    }
}

/// Agents per chunk of [`Simulator::lane_pass_impl`]: their link and input
/// normals are drawn together into buffers that stay in the L1 cache.
pub(super) const CHUNK: usize = 64;

/// Agents per tile: the unit of work that the threads sharing a lane
/// block take in turn, with its own generators and its own shares of the
/// sums ([`Simulator::lane_block_with`]).
pub(super) const TILE: usize = 4 * CHUNK;

/// `out[c] = Σₜ shares[t·len + c]` (`len = out.len()`), added in tile
/// order: `shares[c] + shares[len + c] + …` from the left.
pub(super) fn in_tile_order(shares: &[lanes::V], out: &mut [lanes::V]) {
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
pub(super) struct Padded<T>(pub(super) T);

/// One pass of a lane block as raw parts, shared by the threads that work
/// on it ([`Simulator::work_tiles`]): the states, `y` and the next `y` of
/// all agents, the centre, the tiles' generators, column sums and shares
/// of `D`, and the counter from which the threads take tiles. The block
/// that makes it owns all of them and touches none until every thread has
/// finished the pass ([`Relay::run`]); meanwhile nobody writes `y` or the
/// centre, and each tile's parts of the rest belong to the one thread that
/// took the tile.
#[derive(Clone, Copy)]
pub(super) struct TilePass {
    pub(super) x: *mut lanes::V,
    pub(super) y: *const lanes::V,
    pub(super) y_next: *mut lanes::V,
    pub(super) centre: *const lanes::V,
    pub(super) rngs: *mut Padded<lanes::LaneRng>,
    pub(super) sums: *mut lanes::V,
    pub(super) d: *mut lanes::V,
    pub(super) next: *const AtomicU64,
    /// `x(k)` as it was before the pass: where the tiles copy it (`copy`),
    /// and where a `pending` record reads the previous recorded step.
    pub(super) before: *mut lanes::V,
    pub(super) copy: bool,
    pub(super) pending: Option<PendingRecord>,
    /// The lanes' modes at this step, or null (Markov switching in the
    /// lanes; owned by the block, unchanged during the pass).
    pub(super) modes: *const LaneStep,
    /// Each agent's link sums, computed in the traversal order
    /// ([`super::order`]) by a pass of their own (`links_only`: no state
    /// is read or written) and read by the next pass; null without them.
    pub(super) link_sums: *mut [lanes::V; 2],
    pub(super) links_only: bool,
}

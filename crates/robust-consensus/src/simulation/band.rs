//! Band detection: whether an agent's links are exactly
//! `i − K, …, i − 1, i + 1, …, i + K` (ring lattices, cycles and paths
//! away from their ends), which the AVX-512 pass exploits with contiguous
//! loads; and the chunks whose agents all have one degree (every chunk of
//! a regular graph), whose link sums it runs without a test per group.

use super::*;

/// The band of a graph's links ([`Simulator`]'s `band`): `K` read off the
/// middle agent (degree `2K`, `K ≤ 4`), and which chunks of [`CHUNK`]
/// agents have exactly those links at every agent; `(0, [])` when the
/// middle agent's links are no band or fewer than half the chunks have it.
pub(super) fn band_of(in_start: &[usize], in_from: &[u32]) -> (usize, Vec<bool>) {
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

/// The degree `d ≤ 8` that every agent of chunk `q` (the [`CHUNK`] agents
/// from `q·CHUNK`) has, for every full chunk where they all have one, and
/// 0 for the others ([`Simulator`]'s `chunk_degree`).
pub(super) fn chunk_degrees(in_start: &[usize]) -> Vec<u8> {
    let agents = in_start.len() - 1;
    (0..agents.div_ceil(CHUNK))
        .map(|q| {
            let (a, b) = (q * CHUNK, (q + 1) * CHUNK);
            let d = in_start[a + 1] - in_start[a];
            let even = b <= agents && (a..b).all(|i| in_start[i + 1] - in_start[i] == d);
            if even && (1..=8).contains(&d) { d as u8 } else { 0 }
        })
        .collect()
}

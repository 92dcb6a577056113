//! The Frobenius normal form of a square matrix's pattern: its strongly
//! connected components.
//!
//! Permuted to block triangular form, a reducible matrix has the
//! eigenvalues of its diagonal blocks, and a nonnegative one the largest
//! Perron root among them. Directed trees and chains make both the mean
//! dynamics and `M(θ)` reducible, with blocks of one agent; there the
//! eigenvalues are the diagonal entries, exactly, where a dense eigenvalue
//! solver of the whole matrix would return them to `ε^(1/m)` only (a Jordan
//! block of size `m`). Tarjan's algorithm, iterative, by hand: the only
//! graph algorithm the crate needs, on a pattern given as a closure.

/// The strongly connected components of the pattern on `0..d` whose arcs
/// from `i` are `succ(i)`, each sorted, in reverse topological order (a
/// component only reaches components listed before it).
pub fn components<F, I>(d: usize, succ: F) -> Vec<Vec<usize>>
where
    F: Fn(usize) -> I,
    I: IntoIterator<Item = usize>,
{
    const NONE: usize = usize::MAX;
    let mut index = vec![NONE; d];
    let mut low = vec![0usize; d];
    let mut on_stack = vec![false; d];
    let mut stack: Vec<usize> = Vec::new();
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut next = 0usize;
    let adj: Vec<Vec<usize>> = (0..d).map(|i| succ(i).into_iter().collect()).collect();
    for root in 0..d {
        if index[root] != NONE {
            continue;
        }
        // (node, position in its successor list)
        let mut call: Vec<(usize, usize)> = vec![(root, 0)];
        index[root] = next;
        low[root] = next;
        next += 1;
        stack.push(root);
        on_stack[root] = true;
        while let Some(&mut (v, ref mut pos)) = call.last_mut() {
            if *pos < adj[v].len() {
                let w = adj[v][*pos];
                *pos += 1;
                if index[w] == NONE {
                    index[w] = next;
                    low[w] = next;
                    next += 1;
                    stack.push(w);
                    on_stack[w] = true;
                    call.push((w, 0));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
            } else {
                call.pop();
                if let Some(&(parent, _)) = call.last() {
                    low[parent] = low[parent].min(low[v]);
                }
                if low[v] == index[v] {
                    let mut comp = Vec::new();
                    while let Some(w) = stack.pop() {
                        on_stack[w] = false;
                        comp.push(w);
                        if w == v {
                            break;
                        }
                    }
                    comp.sort_unstable();
                    out.push(comp);
                }
            }
        }
    }
    out
}

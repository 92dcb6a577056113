//! The `[agent]` section: `A` and `B`, with the checks of Assumption 1.

use super::*;

/// `A` (square) and `B` (as many rows as `A`), named `{prefix}A`, `{prefix}B`.
pub(super) fn system_matrices(
    prefix: &str,
    a: &Spanned<Vec<Vec<f64>>>,
    b: &Spanned<Vec<Vec<f64>>>,
    lines: &Lines,
) -> Result<(Matrix, Matrix), ScenarioError> {
    let (fa, fb) = (format!("{prefix}A"), format!("{prefix}B"));
    let am = matrix(&fa, a, lines)?;
    let bm = matrix(&fb, b, lines)?;
    if am.nrows() != am.ncols() {
        return Err(invalid(
            fa,
            lines.of(a),
            format!("must be square, found {}×{}", am.nrows(), am.ncols()),
        ));
    }
    if bm.nrows() != am.nrows() {
        return Err(invalid(
            fb,
            lines.of(b),
            format!(
                "must have {} rows (one per state of A), found {}",
                am.nrows(),
                bm.nrows()
            ),
        ));
    }
    // BᵀPB (+ R) must be invertible in the MARE: B of full column rank,
    // decided relative to ‖B‖ (scale-aware).
    let sv = bm.singular_values().unwrap_or_default();
    let top = sv.first().copied().unwrap_or(0.0);
    let rank = sv.iter().filter(|&&x| x > 1e-10 * top).count();
    if rank == 0 {
        return Err(invalid(
            fb,
            lines.of(b),
            "is zero: no input reaches the agent, so (A, B) is not stabilizable (Assumption 1) unless A is stable, and BᵀPB = 0 in the MARE",
        ));
    }
    if rank < bm.ncols() {
        return Err(invalid(
            fb,
            lines.of(b),
            format!(
                "its {} columns have rank {rank}: an input that is zero or a combination of the others makes BᵀPB singular in the MARE; remove it",
                bm.ncols()
            ),
        ));
    }
    Ok((am, bm))
}

pub(super) fn validate_agent(raw: &raw::RawAgent, lines: &Lines) -> Result<Agent, ScenarioError> {
    let (a, b) = system_matrices("agent.", &raw.a, &raw.b, lines)?;
    let agent = Agent { a, b };
    if let Some(mode) = agent.unstabilizable_mode() {
        return Err(invalid(
            "agent.B",
            lines.of(&raw.b),
            format!(
                "(A, B) is not stabilizable (Assumption 1): the mode λ = {mode} with |λ| = {:.6} ≥ 1 is not reached by B",
                mode.modulus()
            ),
        ));
    }
    Ok(agent)
}

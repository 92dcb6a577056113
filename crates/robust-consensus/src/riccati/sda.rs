//! Structure-preserving doubling for the DARE (`γ = 1`).
//!
//! With `G = B R⁻¹ Bᵀ` the DARE `X = AᵀXA − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q` reads
//! `X = Aᵀ X (I + G X)⁻¹ A + Q`, and the doubling iteration
//!
//! ```text
//! W_k     = I + G_k H_k
//! A_{k+1} = A_k W_k⁻¹ A_k
//! G_{k+1} = G_k + A_k W_k⁻¹ G_k A_kᵀ
//! H_{k+1} = H_k + A_kᵀ H_k W_k⁻¹ A_k,        A₀ = A, G₀ = G, H₀ = Q,
//! ```
//!
//! converges quadratically, `H_k → X`, to the stabilizing solution.
//!
//! A singular or ill-conditioned `R` (the paper's `R = 0`) is handled by the
//! shift `X = Y + cI`: `Y` solves the DARE with cross term
//! `Y = AᵀYA − (AᵀYB + S)(R̂ + BᵀYB)⁻¹(BᵀYA + Sᵀ) + Q̂` where
//! `S = cAᵀB`, `R̂ = R + cBᵀB` and `Q̂ = Q + cAᵀA − cI`; the cross term is then
//! removed by `Â = A − B R̂⁻¹ Sᵀ`, `Q̃ = Q̂ − S R̂⁻¹ Sᵀ`, leaving a plain DARE in
//! `(Â, B, Q̃, R̂)` with the same closed loop. `R̂ ≻ 0` whenever `B` has full
//! column rank.

use crate::linalg::{Matrix, fro, identity, reciprocal_condition, solve, symmetrize};

/// Solves the DARE by doubling; `None` if it breaks down or does not converge.
/// Returns the solution and the number of doubling steps.
pub fn solve_dare(a: &Matrix, b: &Matrix, q: &Matrix, r: &Matrix) -> Option<(Matrix, usize)> {
    let n = a.nrows();
    if reciprocal_condition(r.as_ref()) > 1e-8 {
        return sda(a, b, q, r);
    }
    let btb = b.transpose() * b;
    let c = (fro(q.as_ref()) + fro(r.as_ref())).max(1.0) / fro(btb.as_ref()).max(f64::MIN_POSITIVE);
    let r_hat = r + crate::linalg::scale(btb.as_ref(), c);
    let s = crate::linalg::scale((a.transpose() * b).as_ref(), c);
    let q_hat = q + crate::linalg::scale((a.transpose() * a - identity(n)).as_ref(), c);
    let rinv_st = solve(r_hat.as_ref(), s.transpose())?;
    let a_hat = a - b * &rinv_st;
    let q_tilde = symmetrize((q_hat - &s * &rinv_st).as_ref());
    let (y, it) = sda(&a_hat, b, &q_tilde, &r_hat)?;
    Some((y + crate::linalg::scale(identity(n).as_ref(), c), it))
}

fn sda(a: &Matrix, b: &Matrix, q: &Matrix, r: &Matrix) -> Option<(Matrix, usize)> {
    let n = a.nrows();
    let rinv_bt = solve(r.as_ref(), b.transpose())?;
    let mut g = symmetrize((b * &rinv_bt).as_ref());
    let mut h = q.clone();
    let mut ak = a.clone();
    for it in 1..=100 {
        let w = identity(n) + &g * &h;
        let z1 = solve(w.as_ref(), ak.as_ref())?;
        let z2 = solve(w.as_ref(), g.as_ref())?;
        let h_next = symmetrize((&h + ak.transpose() * (&h * &z1)).as_ref());
        let g_next = symmetrize((&g + &ak * &z2 * ak.transpose()).as_ref());
        let a_next = &ak * &z1;
        let change = fro((&h_next - &h).as_ref());
        let size = fro(h_next.as_ref());
        if !size.is_finite() {
            return None;
        }
        h = h_next;
        g = g_next;
        ak = a_next;
        if change <= 1e-15 * size || fro(ak.as_ref()) < 1e-300 {
            return Some((h, it));
        }
    }
    None
}

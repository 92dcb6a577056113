//! Closed forms of the theorems' margins and of the optimal α, checked
//! against brute-force searches over α, and the NOTES.md reference values.

use proptest::prelude::*;
use robust_consensus::conditions::{Condition, Theorem, theorem1, theorem2, theorem3};

/// Dense grid search followed by golden-section refinement of a unimodal-ish
/// function on `(0, hi]`; returns the best value found.
fn brute_min(f: impl Fn(f64) -> f64, hi: f64) -> (f64, f64) {
    let n = 20_000;
    let (mut best_a, mut best) = (hi, f(hi));
    for i in 1..=n {
        let a = hi * i as f64 / n as f64;
        let v = f(a);
        if v < best {
            best = v;
            best_a = a;
        }
    }
    let (mut lo, mut up) = (
        (best_a - hi / n as f64).max(1e-12),
        (best_a + hi / n as f64).min(hi),
    );
    for _ in 0..200 {
        let m1 = lo + (up - lo) * 0.382;
        let m2 = lo + (up - lo) * 0.618;
        if f(m1) < f(m2) { up = m2 } else { lo = m1 }
    }
    let a = 0.5 * (lo + up);
    if f(a) < best { (a, f(a)) } else { (best_a, best) }
}

fn conditions(l1: f64, l2: f64, s2: f64, m: f64) -> Vec<Condition> {
    vec![
        theorem1::condition(l1, l2, s2, m),
        theorem2::condition(l1, l2, s2, m),
        theorem3::condition(l1, l2, s2, m),
    ]
}

/// NOTES.md: λ = 2 and 5, M(A) = 1.05: `concons1n` allows σ² < 13.7, while
/// α = 1/(2 + σ²) satisfies Theorem 1 up to σ² = 19.5.
#[test]
fn notes_reference_values() {
    let c = theorem1::condition(2.0, 5.0, 0.0, 1.05);
    let r = c.remark2_bound().unwrap();
    assert!((r - 13.7).abs() < 0.05, "concons1n bound {r}");
    let best = c.max_sigma2_any_alpha().unwrap();
    assert!((best - 19.5).abs() < 0.05, "best-α bound {best}");
    // The closed form λ_min r²/(1 − r²) of the derivation.
    let r2 = 1.0 / 1.05f64.powi(2);
    assert!((best - 2.0 * r2 / (1.0 - r2)).abs() < 1e-9);
}

/// The paper's example: λ = 1, 4, σ²_max = 3, α = 0.25: LHS = 0.75 at both
/// eigenvalues; Remark 2's α equals 0.25 there.
#[test]
fn paper_example_lhs() {
    let c = theorem1::condition(1.0, 4.0, 3.0, 1.0);
    assert!((c.lhs(0.25) - 0.75).abs() < 1e-15);
    assert!((c.remark2_alpha() - 0.25).abs() < 1e-15);
    assert!(c.holds(0.25) && c.certifies(0.25, 0.9) && !c.certifies(0.25, 0.8));
    assert!(c.max_sigma2_any_alpha().is_none(), "M(A) = 1: unbounded");
}

/// Remark 2's α is the minimiser exactly when σ² ≤ λ_N − λ_2 (NOTES.md);
/// beyond it the minimiser is 1/(λ_2 + σ²).
#[test]
fn remark2_alpha_optimal_only_below_spread() {
    let below = theorem1::condition(1.0, 4.0, 2.5, 1.2);
    assert!((below.optimal_alpha() - below.remark2_alpha()).abs() < 1e-14);
    let above = theorem1::condition(1.0, 4.0, 3.5, 1.2);
    assert!((above.optimal_alpha() - 1.0 / (1.0 + 3.5)).abs() < 1e-14);
    assert!(above.lhs(above.optimal_alpha()) < above.lhs(above.remark2_alpha()) - 1e-6);
}

/// Theorem 3 (corrected) minimiser `2/((1 + ϱ²)(λ_2 + λ_N))` (NOTES.md).
#[test]
fn theorem3_optimal_alpha_closed_form() {
    let c = theorem3::condition(1.0, 4.0, 2.0, 1.0);
    assert!((c.optimal_alpha() - 2.0 / (3.0 * 5.0)).abs() < 1e-14);
    // NOTES.md: α = 0.25, ϱ² = 2 on the 6-cycle: the corrected form gives 2.0.
    assert!((c.lhs(0.25) - 2.0).abs() < 1e-14);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn optimal_alpha_beats_brute_force(l1 in 0.05f64..5.0, spread in 0.0f64..20.0, s2 in 0.0f64..10.0, m in 1.0f64..3.0) {
        let l2 = l1 + spread;
        for c in conditions(l1, l2, s2, m) {
            let (_, brute) = brute_min(|a| c.lhs(a), 2.5 / l1);
            let ours = c.lhs(c.optimal_alpha());
            prop_assert!(ours <= brute + 1e-9, "{:?}: closed form {ours} > brute {brute}", c.theorem);
        }
    }

    #[test]
    fn margins_match_brute_force(l1 in 0.05f64..5.0, spread in 0.0f64..20.0, alpha_frac in 0.01f64..1.0, m in 1.01f64..3.0, d_frac in 0.0f64..1.0) {
        let l2 = l1 + spread;
        for c in conditions(l1, l2, 0.0, m) {
            let alpha = alpha_frac * 2.0 / l2;
            let r2 = c.rhs();
            // max_sigma2: the condition holds just below it and fails just above.
            let s = c.max_sigma2(alpha);
            if s > 1e-9 {
                let below = Condition { sigma2: s * (1.0 - 1e-9), ..c };
                let above = Condition { sigma2: s * (1.0 + 1e-9) + 1e-12, ..c };
                prop_assert!(below.holds(alpha) && !above.holds(alpha));
            } else {
                prop_assert!(c.lhs(alpha) >= r2 - 1e-12);
            }
            // certified_sigma2 with δ̆² in place of 1/M².
            let delta = d_frac / m;
            let cs = c.certified_sigma2(alpha, delta);
            let at = Condition { sigma2: cs.max(0.0), ..c };
            if cs >= 0.0 {
                prop_assert!((at.lhs(alpha) - delta * delta).abs() < 1e-9 * (1.0 + delta * delta));
            }
            // Some-α bound: sup over α of the fixed-α margin, by brute force.
            let any = c.max_sigma2_any_alpha().unwrap();
            let (_, neg) = brute_min(|a| -c.max_sigma2(a), 3.0 / l1);
            prop_assert!((any + neg).abs() <= 1e-6 * any.abs().max(1e-6), "{:?}: {any} vs brute {}", c.theorem, -neg);
            if c.theorem != Theorem::Three {
                // concons1n: Remark 2's α evaluated exactly at the bound is marginal,
                // and it never exceeds the some-α bound.
                let rb = c.remark2_bound().unwrap();
                prop_assert!(rb <= any + 1e-9 * any.abs().max(1.0));
                if rb > 0.0 {
                    let at = Condition { sigma2: rb, ..c };
                    prop_assert!((at.lhs(at.remark2_alpha()) - r2).abs() < 1e-9);
                }
            }
        }
    }
}

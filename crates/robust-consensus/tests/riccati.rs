//! MARE/DARE solver: the paper's Section 6 numbers, every DAREX benchmark
//! case (Benner, Laub & Mehrmann 1995, as embedded in scipy's test suite,
//! with scipy's own tolerance per case), residual property tests, and a
//! comparison of two independent methods.

use proptest::prelude::*;
use robust_consensus::linalg::{Matrix, from_rows, max_abs};
use robust_consensus::riccati::{Mare, MareMethod, RiccatiError};
use serde::Deserialize;

#[derive(Deserialize)]
struct Darex {
    cases: Vec<DarexCase>,
}

#[derive(Deserialize)]
struct DarexCase {
    name: String,
    #[serde(rename = "A")]
    a: Vec<Vec<f64>>,
    #[serde(rename = "B")]
    b: Vec<Vec<f64>>,
    #[serde(rename = "Q")]
    q: Vec<Vec<f64>>,
    #[serde(rename = "R")]
    r: Vec<Vec<f64>>,
    residual_tolerance: f64,
}

fn darex() -> Darex {
    serde_json::from_str(include_str!("data/darex.json")).unwrap()
}

/// The DARE (γ = 1) of one DAREX case.
fn darex_mare(case: &DarexCase) -> Mare {
    Mare::new(
        from_rows(&case.a),
        from_rows(&case.b),
        from_rows(&case.q),
        from_rows(&case.r),
        1.0,
    )
    .unwrap_or_else(|e| panic!("{}: {e}", case.name))
}

fn paper_mare(delta: f64) -> Mare {
    Mare::paper(
        from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]),
        from_rows(&[vec![0.0], vec![1.0]]),
        from_rows(&[vec![3.0, 0.0], vec![0.0, 3.0]]),
        delta,
    )
    .unwrap()
}

/// Section 6: with δ̆ = 0.9 (NOTES.md erratum 1) the printed
/// `P = 10³·[0.0319 0.1521; 0.1521 1.4643]` and `K = −[0.1038 1.1038]`.
#[test]
fn paper_section6_values() {
    let sol = paper_mare(0.9).solve().unwrap();
    let p_printed = [[31.9, 152.1], [152.1, 1464.3]];
    for (i, row) in p_printed.iter().enumerate() {
        for (j, &printed) in row.iter().enumerate() {
            assert!((sol.p[(i, j)] - printed).abs() <= 0.05 + 1e-9, "P = {:?}", sol.p);
        }
    }
    assert!((sol.k[(0, 0)] + 0.1038).abs() < 5e-5, "K = {:?}", sol.k);
    assert!((sol.k[(0, 1)] + 1.1038).abs() < 5e-5, "K = {:?}", sol.k);
    assert!(sol.residual < 1e-12, "residual {}", sol.residual);
}

/// NOTES.md erratum 1: with δ̆² = 0.9 instead, K ≈ −[0.0525 1.0525].
#[test]
fn paper_misprinted_delta_gives_other_gain() {
    let sol = paper_mare(0.9f64.sqrt()).solve().unwrap();
    assert!((sol.k[(0, 0)] + 0.0525).abs() < 5e-5, "K = {:?}", sol.k);
    assert!((sol.k[(0, 1)] + 1.0525).abs() < 5e-5, "K = {:?}", sol.k);
}

#[test]
fn darex_cases_meet_scipy_tolerance() {
    let data = darex();
    assert_eq!(data.cases.len(), 18);
    for case in &data.cases {
        let sol = darex_mare(case)
            .solve()
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        let x_norm = robust_consensus::linalg::fro(sol.p.as_ref());
        let tol = case.residual_tolerance.max(1e-14 * x_norm.max(1.0));
        println!(
            "{}: max residual {:e} (tolerance {:e}), relative {:e}",
            case.name, sol.residual_max, tol, sol.residual
        );
        assert!(
            sol.residual_max <= tol,
            "{}: residual {:e} > {:e}",
            case.name,
            sol.residual_max,
            tol
        );
    }
}

#[test]
fn not_stabilizable_names_the_mode() {
    let err = Mare::new(
        from_rows(&[vec![2.0, 0.0], vec![0.0, 0.5]]),
        from_rows(&[vec![0.0], vec![1.0]]),
        from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]]),
        from_rows(&[vec![1.0]]),
        1.0,
    )
    .unwrap_err();
    match err {
        RiccatiError::NotStabilizable { eigenvalue, .. } => assert!((eigenvalue.re - 2.0).abs() < 1e-12),
        e => panic!("unexpected {e:?}"),
    }
}

#[test]
fn delta_beyond_inverse_mahler_is_refused_for_single_input() {
    // M(A) = 2 ⇒ δ̆ must be < 0.5.
    let a = from_rows(&[vec![2.0, 1.0], vec![0.0, 0.5]]);
    let b = from_rows(&[vec![0.0], vec![1.0]]);
    let q = from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]]);
    let err = Mare::paper(a.clone(), b.clone(), q.clone(), 0.5).unwrap_err();
    assert!(matches!(err, RiccatiError::DeltaTooLarge { .. }), "{err:?}");
    // Just below the limit a solution exists, and it grows without bound as δ̆ → 1/M(A).
    let p1 = Mare::paper(a.clone(), b.clone(), q.clone(), 0.45)
        .unwrap()
        .solve()
        .unwrap();
    let p2 = Mare::paper(a, b, q, 0.49).unwrap().solve().unwrap();
    assert!(p2.p[(0, 0)] > p1.p[(0, 0)]);
    assert!(p1.residual < 1e-12 && p2.residual < 1e-12);
}

/// Scalar MARE closed form: for `a`, `b = 1`, `R = 0`, `q`:
/// `p = a²p + q − γ a² p`, i.e. `p = q / (1 − (1−γ)a²)`, `k = −a`.
#[test]
fn scalar_mare_closed_form() {
    for (a, gamma) in [(1.5f64, 0.7f64), (0.5, 0.3), (3.0, 0.95)] {
        let q = 2.0;
        let mare = Mare::new(
            from_rows(&[vec![a]]),
            from_rows(&[vec![1.0]]),
            from_rows(&[vec![q]]),
            from_rows(&[vec![0.0]]),
            gamma,
        )
        .unwrap();
        let sol = mare.solve().unwrap();
        let p = q / (1.0 - (1.0 - gamma) * a * a);
        assert!(
            (sol.p[(0, 0)] - p).abs() < 1e-12 * p,
            "a={a} γ={gamma}: {} vs {p}",
            sol.p[(0, 0)]
        );
        assert!((sol.k[(0, 0)] + a).abs() < 1e-12);
    }
}

fn random_system(seed: u64, n: usize, m: usize, unstable: f64) -> (Matrix, Matrix) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let a = Matrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0) * unstable);
    let b = Matrix::from_fn(n, m, |_, _| rng.random_range(-1.0..1.0));
    (a, b)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Random stabilizable systems, single and multi input, R = 0 and R ≻ 0,
    /// γ = 1 and γ < 1 within the existence range: small residual, and the
    /// value-iteration method agrees with the doubling pipeline.
    #[test]
    fn residual_and_two_methods(seed in 0u64..1_000_000, n in 1usize..6, m in 1usize..3, r_pos in any::<bool>(), gamma_frac in 0.0f64..1.0) {
        let m = m.min(n);
        let (a, b) = random_system(seed, n, m, 0.9);
        let q = Matrix::identity(n, n);
        let r = if r_pos { Matrix::identity(m, m) } else { Matrix::zeros(m, m) };
        let mahler = robust_consensus::agent::mahler_measure(&a);
        // δ̆ up to 0.8/M(A): γ = 1 − δ̆².
        let delta = 0.8 * gamma_frac / mahler;
        let gamma = 1.0 - delta * delta;
        let mare = match Mare::new(a, b, q, r, gamma) {
            Ok(m) => m,
            Err(RiccatiError::NotStabilizable { .. }) => return Ok(()),
            Err(e) => panic!("{e}"),
        };
        let s1 = match mare.solve() {
            Ok(s) => s,
            // Multi-input critical γ is not given by M(A): no solution is a legitimate answer.
            Err(RiccatiError::NoConvergence { .. }) if m > 1 => return Ok(()),
            Err(e) => panic!("{e}"),
        };
        prop_assert!(s1.residual < 1e-12, "residual {}", s1.residual);
        let s2 = mare.solve_with(MareMethod::ValueIteration).unwrap();
        prop_assert!(s2.residual < 1e-12);
        let diff = max_abs((&s1.p - &s2.p).as_ref()) / max_abs(s1.p.as_ref());
        prop_assert!(diff < 1e-9, "methods differ by {diff}");
    }
}

/// The solution itself against a second algorithm: scipy 1.17's
/// `solve_discrete_are` (generalised Schur / QZ method), values printed to
/// 15 digits and copied here by hand (scipy is not a test dependency).
#[test]
fn darex_solutions_match_generalized_schur_method() {
    let data = darex();
    let reference: [(&str, Vec<Vec<f64>>); 4] = [
        (
            "darex-case-0",
            vec![
                vec![42.1660104885167, 20.5830052442584],
                vec![20.5830052442584, 12.2915026221292],
            ],
        ),
        (
            "darex-case-2",
            vec![
                vec![9.34946117458683, 5.19285551091144],
                vec![5.19285551091144, 4.34448976717046],
            ],
        ),
        ("darex-case-6", vec![vec![1.0, 0.0], vec![0.0, 1.0]]),
        (
            "darex-case-9",
            vec![
                vec![
                    31.5057858263812,
                    7.76664112970566,
                    2.4599423825948,
                    -3.29714203070956,
                ],
                vec![
                    7.76664112970566,
                    13.9863847309011,
                    -0.470462173639432,
                    -2.36201827999238,
                ],
                vec![
                    2.4599423825948,
                    -0.470462173639432,
                    15.6065811773071,
                    1.75975993146172,
                ],
                vec![
                    -3.29714203070956,
                    -2.36201827999238,
                    1.75975993146172,
                    14.7227139257955,
                ],
            ],
        ),
    ];
    for (name, x) in reference {
        let case = data.cases.iter().find(|c| c.name == name).unwrap();
        let sol = darex_mare(case).solve().unwrap();
        let diff = max_abs((&sol.p - from_rows(&x)).as_ref()) / max_abs(from_rows(&x).as_ref());
        assert!(diff < 1e-12, "{name}: relative difference {diff:e}");
    }
}

/// The MARE is homogeneous in (P, Q, R): with Q of 3e-300 or 3e100 the
/// paper's K is unchanged and P scales with Q (the solver normalises, so
/// neither underflows nor overflows).
#[test]
fn scaled_weights_scale_p_and_keep_k() {
    let a = from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]);
    let b = from_rows(&[vec![0.0], vec![1.0]]);
    let eye = |c: f64| from_rows(&[vec![c, 0.0], vec![0.0, c]]);
    let reference = Mare::paper(a.clone(), b.clone(), eye(3.0), 0.9)
        .unwrap()
        .solve()
        .unwrap();
    for c in [1e-300, 1e-100, 1e100] {
        let s = Mare::paper(a.clone(), b.clone(), eye(3.0 * c), 0.9)
            .unwrap()
            .solve()
            .unwrap();
        for j in 0..2 {
            assert!((s.k[(0, j)] - reference.k[(0, j)]).abs() < 1e-9, "c = {c:e}");
        }
        for i in 0..2 {
            for j in 0..2 {
                let rel = (s.p[(i, j)] / c - reference.p[(i, j)]).abs() / reference.p[(i, j)].abs();
                assert!(rel < 1e-9, "c = {c:e}: P[{i}][{j}]");
            }
        }
    }
}

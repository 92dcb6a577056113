//! Certificates of a switching network's verdict that anyone can check:
//! `rcons analyze --certificate FILE` on a scenario with `[markov]`
//! writes one, `rcons verify FILE` checks it (the format tag
//! [`SWITCHING_FORMAT`] tells it from a single network's file,
//! [`crate::exact::certificate`]).
//!
//! # What is certified
//!
//! Every mode's operator `T_s` is stated by its parameters, as a single
//! network's certificate states its one operator ([`Operator`]: `A`, `B`,
//! `K`, α, the links with their mean gain and variance, the input
//! channels, the reference agent `r` of `e_i = x_i − x_r`, common to all
//! modes), the chain by `p_st`, and a tuple `X = (X_1, …, X_S)` of
//! symmetric `d × d` matrices, `d = (N − 1)·n`, one per mode:
//!
//! * **lyapunov**: `X_t ≻ 0` and `X_t − Σ_s p_st T_s(X_s) ≻ 0` for every
//!   mode `t`. Then `𝒯(X) ≺ X` with `X` interior to the product of the
//!   positive semidefinite cones, which `𝒯` maps into itself, so
//!   `ρ(𝒯) < 1`: mean-square consensus for every initial state and mode
//!   distribution (Costa, Fragoso & Marques, *Discrete-Time Markov Jump
//!   Linear Systems*, Thm 3.9; module docs of [`super`]).
//! * **unstable**: every `X_t` exactly zero or `≻ 0`, not all zero, and
//!   `Σ_s p_st T_s(X_s) − X_t ≻ 0` for every mode `t` (or both exactly
//!   zero). Then `𝒯(X) ⪰ X ⪰ 0`, so `𝒯ᵏ(X) ⪰ X ≠ 0` for every `k` and
//!   `ρ(𝒯) ≥ 1`: no mean-square consensus.
//!
//! # How the checker works
//!
//! It forms each `T_s` from the file's parameters in the dense form of the
//! single network's checker (`Dense`, which validates them), applies `𝒯`
//! with faer's dense products and the entrywise bound of their rounding
//! (`Coupled::margins_below`, `Coupled::margins_at_least`: the same
//! checks the analysis runs on its brackets), and shows each definiteness
//! by a Cholesky factorisation with its rounding bounded. The analysis
//! finds `X` by Arnoldi iteration on packed tuples (a separate code path,
//! `Dense::apply_value_into`); only the checked products are shared.
//! The file holds `S·d²` numbers (for two modes of a ring of 200 double
//! integrators, `d = 398`: 316 808 numbers, some 6 MB of JSON).

use serde::{Deserialize, Serialize};

use super::Coupled;
use crate::exact::certificate::{CertificateError, Dense, Operator, Verification, field, symmetric};
use crate::linalg::Matrix;

/// The format tag of a switching network's certificate file.
pub const SWITCHING_FORMAT: &str = "rcons-switching-certificate/1";

/// One mode of a [`SwitchingCertificateFile`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CertificateMode {
    /// The mode's name in the scenario.
    pub name: String,
    /// Its operator `T_s`.
    pub operator: Operator,
}

/// A switching network's certificate file (module docs).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchingCertificateFile {
    /// [`SWITCHING_FORMAT`].
    pub format: String,
    /// `"lyapunov"` or `"unstable"`.
    pub kind: String,
    /// What the numbers are claimed to satisfy.
    pub statement: String,
    /// `p_st`, `S × S`, by rows (row `s`: from mode `s`).
    pub transition: Vec<Vec<f64>>,
    /// The modes, in the order of `transition`.
    pub modes: Vec<CertificateMode>,
    /// `X_t`, one `d × d` matrix per mode (agent-major: entry `i·n + s`).
    #[serde(rename = "X")]
    pub x: Vec<Vec<Vec<f64>>>,
    /// The margin found: the smallest verified lower bound of
    /// `λ_min(D⁻¹SD⁻¹)`, `D² = diag(S)`, over the modes, `S` the
    /// difference of the kind (`X_t − 𝒯(X)_t` or `𝒯(X)_t − X_t`).
    pub margin: f64,
}

/// The file of a verdict: the modes' operators, the chain and the tuple
/// `x` that passed `kind`'s check in the analysis.
pub fn file_of(
    kind: &str,
    names: &[String],
    operators: Vec<Operator>,
    transition: &[Vec<f64>],
    x: &[Matrix],
) -> SwitchingCertificateFile {
    let statement = match kind {
        "lyapunov" => {
            "X_t ≻ 0 and X_t − Σ_s p_st T_s(X_s) ≻ 0 for every mode t: ρ(𝒯) < 1, mean-square consensus"
        }
        _ => {
            "X_t ⪰ 0, not all zero, and Σ_s p_st T_s(X_s) − X_t ≻ 0 for every mode t: ρ(𝒯) ≥ 1, no mean-square consensus"
        }
    };
    SwitchingCertificateFile {
        format: SWITCHING_FORMAT.into(),
        kind: kind.into(),
        statement: statement.into(),
        transition: transition.to_vec(),
        modes: names
            .iter()
            .zip(operators)
            .map(|(name, operator)| CertificateMode {
                name: name.clone(),
                operator,
            })
            .collect(),
        x: x.iter()
            .map(|m| {
                (0..m.nrows())
                    .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
                    .collect()
            })
            .collect(),
        margin: f64::NAN,
    }
}

/// Checks a switching network's certificate file, independently of how it
/// was found (module docs).
///
/// # Errors
/// A malformed field (named as in the file): the format, the kind, a
/// transition matrix that is not square and row-stochastic, a mode's
/// operator (the single network checker's messages, prefixed with
/// `modes[s].operator`), modes of different coordinates, an `X` of the
/// wrong count, size, or not symmetric and finite.
pub fn verify(file: &SwitchingCertificateFile) -> Result<Verification, CertificateError> {
    if file.format != SWITCHING_FORMAT {
        return Err(field(
            "format",
            format!("\"{}\": expected \"{SWITCHING_FORMAT}\"", file.format),
        ));
    }
    if !matches!(file.kind.as_str(), "lyapunov" | "unstable") {
        return Err(field(
            "kind",
            format!("\"{}\": expected \"lyapunov\" or \"unstable\"", file.kind),
        ));
    }
    let sn = file.modes.len();
    if sn == 0 {
        return Err(field("modes", "is empty"));
    }
    if file.transition.len() != sn {
        return Err(field(
            "transition",
            format!("has {} rows for {sn} modes", file.transition.len()),
        ));
    }
    for (s, row) in file.transition.iter().enumerate() {
        let name = format!("transition[{}]", s + 1);
        if row.len() != sn {
            return Err(field(name, format!("has {} entries for {sn} modes", row.len())));
        }
        if row.iter().any(|p| !(p.is_finite() && *p >= 0.0)) {
            return Err(field(name, "has an entry that is negative or not finite"));
        }
        let sum: f64 = row.iter().sum();
        if (sum - 1.0).abs() > 1e-9 {
            return Err(field(name, format!("sums to {sum}, not 1")));
        }
    }
    let mut modes = Vec::with_capacity(sn);
    for (s, m) in file.modes.iter().enumerate() {
        let dense = Dense::of(&m.operator).map_err(|e| match e {
            CertificateError::Field { field: f, reason } => field(format!("modes[{}].{f}", s + 1), reason),
        })?;
        modes.push(dense);
    }
    let first = &file.modes[0].operator;
    for (s, m) in file.modes.iter().enumerate().skip(1) {
        let o = &m.operator;
        if o.agents != first.agents
            || o.reference != first.reference
            || o.leader != first.leader
            || modes[s].d != modes[0].d
        {
            return Err(field(
                format!("modes[{}].operator", s + 1),
                format!(
                    "is in other coordinates than mode 1's ({} agents, reference {}, d = {} against {}, {}, {}): the tuple must live in one space",
                    o.agents, o.reference, modes[s].d, first.agents, first.reference, modes[0].d
                ),
            ));
        }
    }
    let d = modes[0].d;
    if file.x.len() != sn {
        return Err(field(
            "X",
            format!("has {} matrices for {sn} modes", file.x.len()),
        ));
    }
    let x = file
        .x
        .iter()
        .enumerate()
        .map(|(t, rows)| symmetric(rows, &format!("X[{}]", t + 1), d))
        .collect::<Result<Vec<_>, _>>()?;
    let op = Coupled {
        p: file.transition.clone(),
        modes,
        d,
        amplified_applications: std::cell::Cell::new(0),
    };
    let lyapunov = file.kind == "lyapunov";
    let margins = if lyapunov {
        op.margins_below(&x, 1.0)
    } else {
        op.margins_at_least(&x, 1.0)
    };
    let statement = match (margins, lyapunov) {
        (Some((a, b)), true) => format!(
            "X_t ≻ 0 and X_t − Σ_s p_st T_s(X_s) ≻ 0 for all {sn} modes, d = {d} (smallest eigenvalues of the diagonally scaled matrices at least {a:.3e} and {b:.3e}, rounding bounded): 𝒯(X) ≺ X, so ρ(𝒯) < 1 and the switching network reaches mean-square consensus"
        ),
        (Some((a, b)), false) => format!(
            "X_t zero or ≻ 0 (not all zero) and Σ_s p_st T_s(X_s) − X_t ≻ 0 for all {sn} modes, d = {d} (smallest eigenvalues of the diagonally scaled matrices at least {a:.3e} and {b:.3e}, rounding bounded): 𝒯(X) ⪰ X, so ρ(𝒯) ≥ 1 and the switching network does not reach mean-square consensus"
        ),
        (None, true) => "X ≻ 0 and X − 𝒯(X) ≻ 0 are not both shown for every mode".into(),
        (None, false) => "X ⪰ 0 and 𝒯(X) − X ≻ 0 are not both shown for every mode".into(),
    };
    Ok(Verification {
        holds: margins.is_some(),
        kind: file.kind.clone(),
        statement,
        margin: margins.map(|(_, b)| b),
    })
}

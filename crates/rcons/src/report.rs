//! The human-readable reports: aligned two-column tables.

use std::fmt::Write;

use robust_consensus::analysis::Analysis;
use robust_consensus::channel::ChannelModel;
use robust_consensus::riccati::MareSolution;

fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1e5 || x.abs() < 1e-4 {
        format!("{x:.6e}")
    } else {
        format!("{x:.6}")
    }
}

/// `x` to 10 significant digits, rounded down (`up = false`) or up.
fn outward(x: f64, up: bool) -> String {
    if !x.is_finite() || x == 0.0 {
        return num(x);
    }
    let e = x.abs().log10().floor() as i32;
    let q = 10f64.powi(9 - e);
    let r = if up { (x * q).ceil() } else { (x * q).floor() } / q;
    let digits = (9 - e).max(0) as usize;
    if (-4..5).contains(&e) {
        format!("{r:.digits$}")
    } else {
        format!("{r:.9e}")
    }
}

/// ρ with enough digits to show on which side of 1 it lies.
fn near_one(r: f64) -> String {
    if (r - 1.0).abs() < 1e-5 {
        format!("{r:.12}")
    } else {
        num(r)
    }
}

fn opt(x: Option<f64>, none: &str) -> String {
    x.map_or_else(|| none.to_string(), num)
}

/// A largest tolerated variance: a negative margin (the JSON keeps it)
/// means even the noise-free condition fails, and no variance is
/// tolerated.
fn tolerated(x: Option<f64>, what: &str) -> String {
    match x {
        Some(v) if v < 0.0 => format!("none: {what} fails even without noise (margin {})", num(v)),
        other => opt(other, "-"),
    }
}

fn list<T: ToString>(items: &[T]) -> String {
    items
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn matrix(rows: &[Vec<f64>]) -> Vec<String> {
    let cells: Vec<Vec<String>> = rows.iter().map(|r| r.iter().map(|&x| num(x)).collect()).collect();
    let width = cells.iter().flatten().map(String::len).max().unwrap_or(1);
    cells
        .iter()
        .map(|r| {
            format!(
                "[ {} ]",
                r.iter()
                    .map(|c| format!("{c:>width$}"))
                    .collect::<Vec<_>>()
                    .join("  ")
            )
        })
        .collect()
}

struct Table {
    out: String,
}

impl Table {
    fn section(&mut self, title: &str) {
        let _ = writeln!(self.out, "\n{title}");
    }
    fn row(&mut self, key: &str, value: impl AsRef<str>) {
        let _ = writeln!(self.out, "  {key:<34} {}", value.as_ref());
    }
    fn rows(&mut self, key: &str, values: Vec<String>) {
        for (i, v) in values.iter().enumerate() {
            self.row(if i == 0 { key } else { "" }, v);
        }
    }
}

/// The `rcons analyze` report.
pub fn analysis(a: &Analysis, source: &str) -> String {
    let mut t = Table {
        out: format!("rcons analyze: {source}\n"),
    };
    let ag = &a.agents;
    t.section("Agents");
    t.row("states n, inputs m", format!("{}, {}", ag.states, ag.inputs));
    t.row("eigenvalues of A", list(&ag.eigenvalues));
    t.row(
        "Mahler measure M(A)",
        format!(
            "{}   (entropy log₂ M(A) = {} bits)",
            num(ag.mahler_measure),
            num(ag.topological_entropy)
        ),
    );
    t.row("stabilizable (A, B)", yes(ag.stabilizable));

    let g = &a.graph;
    t.section("Graph");
    t.row(
        "topology",
        format!(
            "{}, {} agents, {} edges, {} directed links",
            g.topology, g.agents, g.edges, g.links
        ),
    );
    if !g.pinned.is_empty() {
        t.row("pinned followers", list(&g.pinned));
    }
    let which = if g.topology == "leader-follower" {
        "of L₁"
    } else {
        "of L"
    };
    match (g.lambda_min, g.lambda_max) {
        (Some(lo), Some(hi)) => {
            t.row(
                &format!("λ_min, λ_max {which}"),
                format!("{}, {}", num(lo), num(hi)),
            );
            t.row(
                "eigenratio",
                format!(
                    "{}   ({})",
                    opt(g.eigenratio, "-"),
                    g.spectrum_method.unwrap_or("")
                ),
            );
        }
        _ => t.row("spectrum", g.spectrum_error.as_deref().unwrap_or("not available")),
    }
    if let Some(nf) = &g.noise_free {
        t.row(
            "noise-free consensusable",
            format!(
                "{}   ((1−r)/(1+r) = {} vs 1/M(A) = {}, r = λ_min/λ_max)",
                yes(nf.holds),
                num(nf.lhs),
                num(nf.rhs)
            ),
        );
    }

    let c = &a.channels;
    t.section("Channels");
    t.row("coupling", c.coupling);
    for m in &c.models {
        let params = match m.model {
            ChannelModel::Gaussian { variance } => format!("variance {}", num(variance)),
            ChannelModel::Dropout { delivery } => format!("delivery q = {}", num(delivery)),
            ChannelModel::Uniform { half_width } => format!("half width {}", num(half_width)),
            ChannelModel::Rice { k_factor, omega } => format!("K = {}, Ω = {}", num(k_factor), num(omega)),
            ChannelModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => format!(
                "p_gb {}, p_bg {}, loss {} / {}",
                num(p_good_to_bad),
                num(p_bad_to_good),
                num(loss_good),
                num(loss_bad)
            ),
        };
        t.row(
            &format!("model ({} links)", m.links),
            format!(
                "{} ({params}) ≙ μ = {}, σ² = {}{}",
                m.model.name(),
                num(m.mean),
                num(m.variance),
                if m.white {
                    ""
                } else {
                    ", not white (stationary values)"
                }
            ),
        );
    }
    t.row(
        "link variances σ_ij²",
        format!("{} .. {}", num(c.link_variance_min), num(c.link_variance_max)),
    );
    t.row("σ²_max", num(c.sigma2_max));
    t.row("input variance ϱ²", num(c.input_variance_max));

    let d = &a.design;
    t.section("Design");
    t.row("α", format!("{}   ({})", num(d.alpha), d.alpha_rule));
    if d.effective_alpha != d.alpha {
        t.row("effective α·μ (theorems)", num(d.effective_alpha));
    }
    t.row("δ", format!("{}   ({})", num(d.delta), d.delta_rule));
    t.rows("Q", matrix(&d.q));
    match &d.p {
        Some(p) => t.rows("P (MARE, R = 0, γ = 1 − δ²)", matrix(p)),
        None => t.row("P (MARE)", d.mare_note.clone().unwrap_or_default()),
    }
    match d.gain_rule {
        "mare" => t.rows("K = −(BᵀPB)⁻¹BᵀPA", matrix(&d.k)),
        rule => {
            t.rows(&format!("K ({rule})"), matrix(&d.k));
            if let Some(mk) = &d.mare_k {
                t.rows("MARE gain −(BᵀPB)⁻¹BᵀPA", matrix(mk));
            }
            if let Some(note) = d.gain_note {
                t.row("theorems", note);
            }
        }
    }
    if let (Some(r), Some(it)) = (d.mare_residual, d.mare_iterations) {
        t.row(
            "MARE relative residual",
            format!("{}   ({it} iterations)", num(r)),
        );
    }

    let s = &a.sufficient;
    match s.theorem {
        Some(n) => {
            t.section(&format!(
                "Sufficient condition (Theorem {n}{})",
                if n == 3 { ", corrected: λ squared" } else { "" }
            ));
            t.row("LHS  max (αλ−1)² + α²σ²λ^p", opt(s.lhs, "-"));
            t.row("RHS  1/M(A)²", opt(s.rhs, "-"));
            t.row("condition holds", yes(s.holds.unwrap_or(false)));
            if let Some([lo, hi]) = s.delta_interval {
                let interval = if lo < hi {
                    format!("[{}, {})", num(lo), num(hi))
                } else {
                    format!("empty ({} >= {})", num(lo), num(hi))
                };
                t.row("δ interval [√LHS, 1/M(A))", interval);
            }
            t.row("δ certifies K", yes(s.certified.unwrap_or(false)));
            t.row("max σ²_max, this α", tolerated(s.max_sigma2_max, "the condition"));
            t.row(
                "max σ²_max, best α",
                opt(s.max_sigma2_max_optimal_alpha, "unbounded (M(A) = 1)"),
            );
            t.row(
                "max σ²_max, concons1n",
                opt(
                    s.max_sigma2_max_remark2,
                    if n == 3 {
                        "— (Theorems 1–2 only)"
                    } else {
                        "unbounded (M(A) = 1)"
                    },
                ),
            );
            t.row(
                "certified σ²_max, this K",
                tolerated(s.certified_sigma2_max, "the certificate of this K (δ̆)"),
            );
            t.row(
                "optimal α, Remark 2 α",
                format!("{}, {}", opt(s.optimal_alpha, "-"), opt(s.remark2_alpha, "-")),
            );
        }
        None => {
            t.section("Sufficient condition");
            t.row("theorem", format!("none: {}", s.reason.as_deref().unwrap_or("")));
        }
    }
    exact_section(&mut t, a);
    switching_section(&mut t, a);
    let _ = writeln!(t.out, "\nVerdict: {}", a.verdict);
    t.out
}

/// The exact analysis of a Markov-switching network.
fn switching_section(t: &mut Table, a: &Analysis) {
    let Some(e) = &a.switching else { return };
    t.section("Exact analysis, Markov switching (coupled second moments)");
    let modes: Vec<String> = e
        .modes
        .iter()
        .zip(&e.stationary)
        .map(|(m, p)| format!("{m} {p:.4}"))
        .collect();
    t.row("modes, stationary probability", modes.join(", "));
    for w in &e.warnings {
        t.row("warning", w);
    }
    if let Some(why) = &e.skipped {
        t.row("skipped", why);
        return;
    }
    let verdict = match e.mean_square_stable {
        Some(true) => format!("yes (ρ = {:.6})", e.rho),
        Some(false) => format!("NO (ρ = {:.6})", e.rho),
        None => format!("undecided (ρ ≈ {:.9})", e.rho),
    };
    t.row("mean-square consensus", verdict);
    let upper = e
        .rho_upper
        .map_or("not shown".to_string(), |u| format!("{u:.10}"));
    t.row("ρ bracket (verified)", format!("[{:.10}, {upper}]", e.rho_lower));
    let s_star = match (e.s_star, e.s_star_unbounded) {
        (_, true) => "unbounded (ρ < 1 checked at a scale of 1e6)".to_string(),
        (Some(v), _) if e.s_star_bracket.is_some() => format!("{v:.6}"),
        (Some(0.0), _) => "≈ 0 (an estimate: even without channel noise ρ̂ ≥ 1, not checked)".to_string(),
        (Some(v), _) => format!("≈ {v:.6} (an estimate: no bracket checked)"),
        (None, _) => "not found".to_string(),
    };
    t.row("critical variance scale s*", s_star);
    if let Some([lo, hi]) = e.s_star_bracket {
        t.row("s* bracket (verified)", format!("[{lo:.9}, {hi:.9}]"));
    }
    if let Some(v) = &e.certificate {
        let what = if v.holds {
            format!(
                "{} (checked: margin {:.3e}; --certificate writes it)",
                v.kind,
                v.margin.unwrap_or(f64::NAN)
            )
        } else {
            format!("{}: did NOT check ({})", v.kind, v.statement)
        };
        t.row("certificate", what);
    }
    if let Some(c) = &e.critical_transition {
        let ends = |v: Option<bool>| match v {
            Some(true) => "consensus",
            Some(false) => "no consensus",
            None => "undecided",
        };
        let what = match (c.value, c.bracket) {
            (Some(v), Some([a, b])) => format!("{v:.9} (verified bracket [{a:.9}, {b:.9}])"),
            (Some(v), None) => format!("{v:.9} (bracket not verified)"),
            (None, _) => format!(
                "none in [{}, {}]: {} at both ends",
                c.range[0],
                c.range[1],
                ends(c.stable_at_ends[0])
            ),
        };
        t.row(&format!("critical p[{}][{}]", c.from, c.to), what);
    }
    let how = if e.method == "noise coordinates" {
        "noise coordinates, the modes' Laplacians commute; "
    } else {
        "dense, "
    };
    let what = if e.method == "noise coordinates" {
        "applications of M(θ) and of the operator"
    } else {
        "applications of the operator"
    };
    t.row(
        "time",
        format!(
            "{:.3} s ({how}(N − 1)·n = {}, {} {what})",
            e.seconds, e.dimension, e.iterations
        ),
    );
}

/// The exact analysis beside the theorem, one row per question.
fn exact_section(t: &mut Table, a: &Analysis) {
    let Some(e) = &a.exact else { return };
    let s = &a.sufficient;
    let theorem = s
        .theorem
        .map_or("no theorem".to_string(), |n| format!("Theorem {n}"));
    t.section(&format!(
        "Exact mean-square analysis          {:<26} {theorem}",
        "exact"
    ));
    if e.skipped {
        t.row("skipped", e.reason.as_deref().unwrap_or(""));
        return;
    }
    let pair = |t: &mut Table, key: &str, left: String, right: String| {
        t.row(key, format!("{left:<26} {right}"));
    };
    let holds = s.holds.unwrap_or(false);
    pair(
        t,
        "mean-square consensus",
        match (e.mean_square_stable, e.spectral_radius) {
            (Some(true), Some(r)) => format!("yes (ρ = {})", near_one(r)),
            (Some(false), Some(r)) => format!("no (ρ = {})", near_one(r)),
            (None, Some(_)) => "undecided (ρ ≈ 1)".into(),
            _ => "-".into(),
        },
        match s.theorem {
            None => "-".into(),
            Some(_) if s.gain_note.is_some() => "not for this gain".into(),
            Some(_) if holds => "guaranteed".into(),
            Some(_) => "not guaranteed".into(),
        },
    );
    if let Some([lo, hi]) = e.spectral_radius_bracket {
        // Outward rounding to 10 significant digits: the printed bracket
        // still contains the verified one.
        t.row(
            "ρ bracket (verified)",
            format!("[{}, {}]", outward(lo, false), outward(hi, true)),
        );
    }
    t.row("ρ(T₀) of the mean dynamics", opt(e.mean_radius, "-"));
    pair(
        t,
        "largest σ²_max for this design",
        opt(e.critical_sigma2_max, "unbounded"),
        opt(s.certified_sigma2_max, "-"),
    );
    t.row("critical variance scale s*", opt(e.critical_scale, "unbounded"));
    t.row("conservatism (exact / certified)", opt(e.conservatism, "-"));
    if let Some(q) = e.critical_delivery {
        t.row(
            "critical delivery probability",
            opt(q, "none (unstable even at q = 1)"),
        );
    }
    if let Some(b) = &e.best_alpha {
        let edge = |at: bool| {
            if at {
                "   (end of the range scanned, α/30 .. 30α)"
            } else {
                ""
            }
        };
        t.row(
            "α minimising ρ",
            format!(
                "{} (ρ = {}){}",
                num(b.alpha_min_radius),
                num(b.min_radius),
                edge(b.min_radius_at_edge)
            ),
        );
        t.row(
            "α maximising s*",
            format!(
                "{} (s* = {}){}",
                num(b.alpha_max_scale),
                opt(b.max_scale, "unbounded"),
                edge(b.max_scale_at_edge)
            ),
        );
        if let (Some(a2), Some(r2), Some(s2)) = (b.remark2_alpha, b.remark2_radius, b.remark2_scale) {
            t.row(
                "at Remark 2's α",
                format!("{}: ρ = {}, s* = {}", num(a2), num(r2), num(s2)),
            );
        }
    } else if let Some(note) = &e.best_alpha_note {
        t.row("best α", note);
    }
    if let Some(c) = &e.certificate {
        let full = match &c.full_check {
            Some(v) if v.holds => format!("   (checked in the state space: {})", v.kind),
            Some(_) => "   (reduced only: the full certificate did not check in double precision)".into(),
            None => "   (reduced: M(1) by Collatz–Wielandt)".into(),
        };
        t.row("certificate", format!("{}{full}", c.kind));
    }
    if let Some(b) = e.critical_scale_bracket
        && b[1].is_finite()
    {
        t.row(
            "s* bracket (verified)",
            format!("[{}, {}]", outward(b[0], false), outward(b[1], true)),
        );
    }
    t.row(
        "time",
        format!("{:.3} s ({})", e.seconds.unwrap_or(0.0), e.method.unwrap_or("-")),
    );
}

/// The `rcons riccati` report.
pub fn riccati(s: &MareSolution, gamma: f64) -> String {
    let mut t = Table { out: String::new() };
    t.row("γ", num(gamma));
    t.rows("P", matrix(&robust_consensus::linalg::to_rows(s.p.as_ref())));
    t.rows(
        "K = −(BᵀPB + R)⁻¹BᵀPA",
        matrix(&robust_consensus::linalg::to_rows(s.k.as_ref())),
    );
    t.row("relative residual", num(s.residual));
    t.row("max |residual entry|", num(s.residual_max));
    t.row("iterations", s.iterations.to_string());
    t.out
}

/// The readable summary of `rcons simulate`.
pub fn simulation<S: serde::Serialize>(s: &robust_consensus::simulation::output::Summary<S>) -> String {
    let mut t = Table { out: String::new() };
    t.section("Monte Carlo");
    t.row(
        "runs × steps",
        format!("{} × {}   (seed {})", s.runs, s.steps, s.seed),
    );
    t.row("initial states", s.x0.clone());
    t.row("noise sampling", s.noise_sampling);
    t.row(
        "diverged runs",
        match s.first_divergence_step {
            Some(k) => format!("{} (first at step {k})", s.diverged_runs),
            None => "0".into(),
        },
    );
    t.row("D(0)", num(s.mean_square_initial));
    t.row(
        &format!("D({})", s.steps),
        format!(
            "{}   95 % interval [{}, {}], plain s.e. {}",
            num(s.mean_square_final),
            num(s.mean_square_final_interval[0]),
            num(s.mean_square_final_interval[1]),
            num(s.mean_square_final_std_error)
        ),
    );
    t.row("empirical decay rate of D(k)", opt(s.decay_rate, "-"));
    if let Some(rho) = s.exact_spectral_radius {
        t.row("exact spectral radius ρ", num(rho));
    }
    t.row(
        "throughput",
        format!(
            "{:.3e} link updates/s ({} threads, {:.3} s)",
            s.link_updates_per_second, s.threads, s.wall_seconds
        ),
    );
    for note in &s.notes {
        t.row("note", note);
    }
    t.row("files", s.files.first().map_or("", |f| f.as_str()));
    for f in s.files.iter().skip(1) {
        t.row("", f);
    }
    t.out
}

/// The table of `rcons design`: the MARE gain and the exact-optimal one
/// side by side.
pub fn design(
    o: &robust_consensus::design::optimal::OptimalGain,
    mare: &robust_consensus::analysis::Analysis,
    certified: Option<f64>,
    source: &str,
) -> String {
    use robust_consensus::design::optimal::GainFigures;
    let mut out = format!(
        "rcons design: {source}\n\nObjective: {} (α = {} kept; K = F/α)\n\n",
        o.objective,
        num(o.alpha)
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), num);
    // One row of K (the rows of a multi-input gain are printed below).
    let gain = |g: &GainFigures| {
        g.k.first()
            .map(|r| {
                format!(
                    "[{}]",
                    r.iter().map(|v| format!("{v:.6}")).collect::<Vec<_>>().join(", ")
                )
            })
            .unwrap_or_default()
    };
    let delivery = |g: &GainFigures| match g.critical_delivery {
        None => "-".to_string(),
        Some(None) => "none (q = 1 fails)".to_string(),
        Some(Some(q)) => num(q),
    };
    // With no optimum, the second column has nothing to show but that.
    let none = o.unbounded.is_some();
    let second = |v: String| if none { "-".to_string() } else { v };
    let rows: Vec<(&str, String, String)> = vec![
        (
            if o.mare.k.len() > 1 {
                "gain K, first row"
            } else {
                "gain K"
            },
            gain(&o.mare),
            second(gain(&o.optimal)),
        ),
        (
            "s* (critical variance scale)",
            opt(o.mare.critical_scale),
            if none {
                "unbounded (no optimum)".into()
            } else {
                opt(o.optimal.critical_scale)
            },
        ),
        (
            "ρ at the scenario's variances",
            num(o.mare.spectral_radius),
            second(num(o.optimal.spectral_radius)),
        ),
        (
            "ρ(T₀), noise-free",
            num(o.mare.mean_radius),
            second(num(o.optimal.mean_radius)),
        ),
        (
            "critical σ²_max",
            opt(o.mare.critical_sigma2_max),
            second(opt(o.optimal.critical_sigma2_max)),
        ),
        (
            "critical delivery",
            delivery(&o.mare),
            second(delivery(&o.optimal)),
        ),
        (
            "theorem's certified σ²_max",
            match (mare.sufficient.theorem, certified) {
                (Some(t), Some(c)) => format!("{} (Theorem {t})", num(c)),
                (Some(t), None) => format!("not certified (Theorem {t})"),
                (None, _) => "no theorem".into(),
            },
            "- (theorems certify the MARE gain only)".into(),
        ),
    ];
    let w0 = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(0);
    let w1 = rows.iter().map(|r| r.1.chars().count()).max().unwrap_or(0).max(9);
    out.push_str(&format!(
        "  {:w0$}  {:w1$}  {}\n",
        "", "MARE gain", "exact-optimal"
    ));
    for (k, a, b) in &rows {
        let pad0 = w0 - k.chars().count();
        let pad1 = w1 - a.chars().count();
        out.push_str(&format!(
            "  {k}{}  {a}{}  {b}\n",
            " ".repeat(pad0),
            " ".repeat(pad1)
        ));
    }
    out.push('\n');
    if o.mare.k.len() > 1 {
        for (name, g) in [("MARE gain", &o.mare), ("exact-optimal gain", &o.optimal)] {
            if name != "MARE gain" && none {
                continue;
            }
            out.push_str(&format!("{name} K ({} × {}):\n", g.k.len(), g.k[0].len()));
            for r in &g.k {
                out.push_str(&format!(
                    "  [{}]\n",
                    r.iter()
                        .map(|v| format!("{v:10.6}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                ));
            }
        }
        out.push('\n');
    }
    if let Some(why) = &o.unbounded {
        out.push_str(&format!("Unbounded: {why}\n"));
    } else {
        if let Some(r) = o.ratio {
            out.push_str(&format!("Robustness gained ({}): {}×\n", o.objective, num(r)));
        }
        if let Some(c) = &o.local_check {
            out.push_str(&format!(
                "Local optimality: {} ({} probes at a relative step of {:e}; best improvement {:.3e})\n",
                if c.holds { "holds" } else { "FAILS" },
                c.probes,
                c.step,
                c.best_improvement
            ));
        }
    }
    out.push_str(&format!(
        "Search: {} iterations (Nelder–Mead; L-BFGS beyond four gain entries), {} evaluations of the exact analysis\n",
        o.iterations, o.evaluations
    ));
    out
}

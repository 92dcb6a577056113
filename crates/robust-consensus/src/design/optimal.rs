//! The exact-optimal gain (`gain = "exact-optimal"`): the effective gain
//! `F = αK ∈ ℝᵐˣⁿ` that optimises an exact mean-square figure of the
//! network, found by Nelder–Mead (argmin) over the `m·n` entries of `F`.
//!
//! α and `K` act on the links only through their product, so the design
//! freedom is `F`; the report splits it as `α` (kept at the design's α, the
//! normalisation) and `K* = F*/α`.
//!
//! # Objectives (minimised)
//!
//! * `critical-scale`: `−s*(F)`, s* the common factor on every channel
//!   variance that the network tolerates ([`Exact::critical_scale`]); where
//!   the noise-free network does not reach consensus (`ρ(T₀) ≥ 1`) the value
//!   is `ρ(T₀) − 1 ≥ 0`, worse than every stabilising gain and pointing back
//!   to them.
//! * `decay`: `ρ(T(F))` at the scenario's variances.
//! * `delivery`: the critical delivery probability `q*(F)` of dropout links
//!   ([`critical_delivery`]); `1 + ρ(T₀)` where even `q = 1` fails.
//!
//! # Starts, stopping, checks
//!
//! Up to four gain entries (`m·n ≤ 4`): Nelder–Mead from five
//! deterministic starts, the MARE gain `F₀ = αK_MARE`, `F₀/2`, `2F₀` and two
//! perturbations `F₀ ∘ (1 + u/2)` with `u` uniform in `[−1, 1]` from a
//! fixed seed; on networks of more than 64 agents, where one evaluation of
//! the exact analysis takes a tenth of a second or more, the MARE start
//! alone (the decay objective on regular6-200 took 3.7 min from five
//! starts). More entries (a drone's 18): Nelder–Mead needs thousands of
//! evaluations there, so L-BFGS (argmin, backtracking Armijo line search) on
//! forward-difference gradients (step `1e-6` relative; the exact analysis
//! is accurate to about `1e-11`) from the MARE gain, at most 60
//! iterations, then once more from its best point with the memory
//! cleared. The line search backtracks by halves and gives up after 24
//! trial points (the run then ends with its best point): the decay
//! objective is nonsmooth where it is pinned at the mean decay
//! `max_k ρ(A + λ_k BF)²`, several eigenvalues active at once (on the
//! drone example ρ(T) and ρ(T₀) agree to 1e-5 at the optimum), and there a
//! forward-difference direction need not descend; the default contraction
//! of 0.9 spent 274 evaluations on one such failed search. At such a kink
//! the local check below can fail: the result is then reported as a
//! point L-BFGS could not improve, not as a verified local optimum. The
//! analytic gradient from the Perron pair is not used yet.
//! The `m·n` evaluations of a forward-difference gradient and the probes of
//! the local check are independent: on networks of up to 64 agents (outside
//! a pool of threads, i.e. not in a sweep) they run side by side, one
//! one-thread pool per core, each evaluation on one thread as before, so
//! the values and the result are the same bits. Each runs Nelder–Mead (initial simplex steps of 10 %
//! of each entry, or of `‖F₀‖/√(mn)` for a zero entry) until the standard
//! deviation of the simplex values falls below `1e-13·(1 + |f|)`; the best
//! is restarted with a fresh simplex (steps of 1 %) until a restart
//! improves it by less than `1e-12` relative. The local-optimality check
//! evaluates `f` at `F*` moved by a relative step of `1e-4` along `±` each
//! coordinate (an absolute `1e-4·‖F*‖/√(mn)` for a zero entry) and along
//! `±` four random unit directions (norm `1e-4·‖F*‖`): it holds when none
//! improves `f` by more than `1e-9·(1 + |f|)`.
//!
//! # Unbounded objectives
//!
//! For `M(A) = 1` the noise enters `s*` at second order in `F` and the mean
//! decay at first, so on many networks `s*(tF) → ∞` as `t → 0`: a vanishing
//! gain tolerates any variance (the paper's Remark 4, for the theorems'
//! margins). Before optimising, `f` is evaluated along the ray `2⁻ʲF₀`,
//! `j = 1..8`; when it improves at every halving and by a factor of 8 in
//! all (s* or `1/q*`), the objective is reported unbounded (no optimum
//! exists; the gain stays the MARE's) instead of letting the search run to
//! `F = 0`.

use argmin::core::{CostFunction, Error as ArgminError, Executor, Gradient, IterState, State};
use argmin::solver::linesearch::BacktrackingLineSearch;
use argmin::solver::linesearch::condition::ArmijoCondition;
use argmin::solver::neldermead::NelderMead;
use argmin::solver::quasinewton::LBFGS;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::Design;
use crate::exact::{Exact, critical_delivery, model_of};
use crate::linalg::{Matrix, to_rows};
use crate::scenario::{Objective, Scenario};

/// The exact figures of one gain.
#[derive(Debug, Clone, Serialize)]
pub struct GainFigures {
    /// `K` as rows (the agents apply `αK`).
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
    /// `ρ(T₀)`, the noise-free decay.
    pub mean_radius: f64,
    /// ρ(T) at the scenario's variances.
    pub spectral_radius: f64,
    /// s* (null: unbounded, no noise; 0 when `ρ(T₀) ≥ 1`).
    pub critical_scale: Option<f64>,
    /// `s*·σ²_max`.
    pub critical_sigma2_max: Option<f64>,
    /// The critical delivery probability (null when `q = 1` fails; absent
    /// unless the channels are dropout or the objective is `delivery`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critical_delivery: Option<Option<f64>>,
}

/// The local-optimality check of the result (module docs).
#[derive(Debug, Clone, Serialize)]
pub struct LocalCheck {
    /// No probe improved the objective.
    pub holds: bool,
    /// The relative step.
    pub step: f64,
    /// Probes evaluated.
    pub probes: usize,
    /// The largest improvement found (≤ 0 when none).
    pub best_improvement: f64,
}

/// The result of the optimisation.
#[derive(Debug, Clone, Serialize)]
pub struct OptimalGain {
    /// The objective.
    pub objective: &'static str,
    /// α (kept: the normalisation; `K* = F*/α`).
    pub alpha: f64,
    /// The figures of `K*`.
    pub optimal: GainFigures,
    /// The figures of the MARE gain.
    pub mare: GainFigures,
    /// Robustness gained: `s*(K*)/s*(MARE)` (critical-scale),
    /// `ρ(MARE)/ρ(K*)` (decay), `q*(MARE)/q*(K*)` (delivery); null where
    /// a figure is missing.
    pub ratio: Option<f64>,
    /// Optimiser iterations (Nelder–Mead, or L-BFGS beyond four entries)
    /// over all starts and restarts.
    pub iterations: u64,
    /// Objective evaluations (the checks included).
    pub evaluations: usize,
    /// The local-optimality check.
    pub local_check: Option<LocalCheck>,
    /// Set when the objective has no optimum (module docs): the gain is
    /// then the MARE's.
    pub unbounded: Option<String>,
}

/// The objective of a scenario as a function of `F = αK` (row-major).
struct Problem<'a> {
    s: &'a Scenario,
    template: &'a Design,
    objective: Objective,
    m: usize,
    n: usize,
    evaluations: std::cell::Cell<usize>,
    /// A point this close to `F = 0` stops the search (module docs).
    collapse_norm: f64,
    collapsed: std::cell::Cell<bool>,
    last: std::cell::RefCell<Option<(Vec<f64>, f64)>>,
    /// One-thread pools that evaluate batches of points side by side
    /// ([`Problem::values`]); empty: one point after the other.
    lanes: Vec<rayon::ThreadPool>,
}

/// What one evaluation needs: shared by the threads of a batch.
#[derive(Clone, Copy)]
struct Evaluator<'a> {
    s: &'a Scenario,
    template: &'a Design,
    objective: Objective,
    m: usize,
    n: usize,
}

impl Problem<'_> {
    fn evaluator(&self) -> Evaluator<'_> {
        Evaluator {
            s: self.s,
            template: self.template,
            objective: self.objective,
            m: self.m,
            n: self.n,
        }
    }

    fn design_of(&self, f: &[f64]) -> Design {
        self.evaluator().design_of(f)
    }

    fn exact_of(&self, f: &[f64]) -> Option<Exact> {
        self.evaluator().exact_of(f)
    }

    /// The objective at every point of a batch (forward differences, the
    /// local check), on the [`Problem::lanes`] side by side: point `i` on
    /// lane `i mod lanes`, each evaluation on one thread as in a sequential
    /// run, so the values are the same bits either way.
    fn values(&self, points: &[Vec<f64>]) -> Vec<f64> {
        self.evaluations.set(self.evaluations.get() + points.len());
        let ev = self.evaluator();
        if self.lanes.len() < 2 || points.len() < 2 {
            return points.iter().map(|p| ev.value(p)).collect();
        }
        let k = self.lanes.len();
        let mut out = vec![f64::NAN; points.len()];
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .lanes
                .iter()
                .enumerate()
                .map(|(t, pool)| {
                    scope.spawn(move || {
                        pool.install(|| {
                            (t..points.len())
                                .step_by(k)
                                .map(|i| (i, ev.value(&points[i])))
                                .collect::<Vec<_>>()
                        })
                    })
                })
                .collect();
            for h in handles {
                match h.join() {
                    Ok(part) => part.into_iter().for_each(|(i, v)| out[i] = v),
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
        });
        out
    }
}

impl Evaluator<'_> {
    fn design_of(&self, f: &[f64]) -> Design {
        let mut d = self.template.clone();
        d.alpha = 1.0;
        d.k = Matrix::from_fn(self.m, self.n, |i, j| f[i * self.n + j]);
        d
    }

    fn exact_of(&self, f: &[f64]) -> Option<Exact> {
        model_of(self.s, &self.s.channels, &self.design_of(f))
            .ok()
            .map(Exact::new)
    }

    /// The objective (minimised; module docs).
    fn value(&self, f: &[f64]) -> f64 {
        if f.iter().any(|v| !v.is_finite()) {
            return f64::INFINITY;
        }
        let Some(ex) = self.exact_of(f) else {
            return f64::INFINITY;
        };
        match self.objective {
            Objective::CriticalScale => {
                if ex.mean_radius >= 1.0 {
                    return ex.mean_radius - 1.0;
                }
                match ex.phi(1.0, None) {
                    Some((red, _)) => match ex.critical_scale(&red) {
                        Some(s) => -s,
                        None => f64::NEG_INFINITY,
                    },
                    None => 0.0,
                }
            }
            Objective::Decay => ex.spectral_radius().value,
            Objective::Delivery => {
                if ex.mean_radius >= 1.0 {
                    return 1.0 + ex.mean_radius;
                }
                match critical_delivery(self.s, &self.design_of(f)) {
                    Some(q) => q,
                    None => 1.0 + ex.mean_radius,
                }
            }
        }
    }
}

impl Problem<'_> {
    /// The objective, the last point's value reused (L-BFGS asks for the
    /// cost and then the gradient at the same point).
    fn value(&self, f: &[f64]) -> f64 {
        if let Some((p, v)) = self.last.borrow().as_ref()
            && p.as_slice() == f
        {
            return *v;
        }
        self.evaluations.set(self.evaluations.get() + 1);
        let v = self.evaluator().value(f);
        *self.last.borrow_mut() = Some((f.to_vec(), v));
        v
    }

    fn figures(&self, f: &[f64], alpha: f64, sigma2_max: f64, delivery: bool) -> GainFigures {
        let d = self.design_of(f);
        let k = to_rows(crate::linalg::scale(d.k.as_ref(), 1.0 / alpha).as_ref());
        let ex = self.exact_of(f);
        let (mean_radius, rho, scale) = match &ex {
            Some(ex) => {
                let rho = ex.spectral_radius().value;
                let scale = if ex.mean_radius >= 1.0 {
                    Some(0.0)
                } else {
                    match ex.phi(1.0, None) {
                        Some((red, _)) => ex.critical_scale(&red),
                        None => Some(0.0),
                    }
                };
                (ex.mean_radius, rho, scale)
            }
            None => (f64::NAN, f64::NAN, Some(0.0)),
        };
        GainFigures {
            k,
            mean_radius,
            spectral_radius: rho,
            critical_scale: scale,
            critical_sigma2_max: scale.map(|s| s * sigma2_max),
            critical_delivery: delivery.then(|| critical_delivery(self.s, &d)),
        }
    }
}

/// Nelder–Mead's cost function over `F` (argmin).
struct Cost<'a, 'b>(&'a Problem<'b>);

impl CostFunction for Cost<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> Result<f64, ArgminError> {
        if p.iter().map(|t| t * t).sum::<f64>().sqrt() < self.0.collapse_norm {
            self.0.collapsed.set(true);
            return Err(ArgminError::msg("the gain vanishes"));
        }
        let v = self.0.value(p);
        // Nelder–Mead needs ordered values: +∞ for an invalid point is fine,
        // −∞ (unbounded s*) cannot occur once the ray check has passed.
        Ok(if v.is_nan() { f64::INFINITY } else { v })
    }
}

/// The objective's gradient by forward differences, step `1e-6·|xᵢ|`
/// (`1e-6·scale` for a zero entry), for L-BFGS on larger problems (module
/// docs).
struct Smooth<'a, 'b> {
    problem: &'a Problem<'b>,
    scale: f64,
    /// Trial points since the last gradient (the line search's).
    trials: std::cell::Cell<usize>,
}

impl CostFunction for Smooth<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> Result<f64, ArgminError> {
        let t = self.trials.get() + 1;
        self.trials.set(t);
        if t > LINE_SEARCH_TRIALS {
            // Ends this L-BFGS run with its best point (module docs).
            return Err(ArgminError::msg("the line search found no decrease"));
        }
        Cost(self.problem).cost(p)
    }
}

impl Gradient for Smooth<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Self::Param) -> Result<Vec<f64>, ArgminError> {
        self.trials.set(0);
        let f0 = Cost(self.problem).cost(p)?;
        let mut points = Vec::with_capacity(p.len());
        let mut steps = Vec::with_capacity(p.len());
        for i in 0..p.len() {
            let h = 1e-6 * if p[i] != 0.0 { p[i].abs() } else { self.scale };
            let mut q = p.clone();
            q[i] += h;
            steps.push(q[i] - p[i]);
            if q.iter().map(|t| t * t).sum::<f64>().sqrt() < self.problem.collapse_norm {
                self.problem.collapsed.set(true);
                return Err(ArgminError::msg("the gain vanishes"));
            }
            points.push(q);
        }
        // The m·n evaluations side by side (Problem::values); NaN as +∞,
        // as Cost does.
        let values = self.problem.values(&points);
        let g: Vec<f64> = values
            .iter()
            .zip(&steps)
            .map(|(v, h)| (if v.is_nan() { f64::INFINITY } else { *v } - f0) / h)
            .collect();
        if g.iter().any(|v| !v.is_finite()) {
            return Err(ArgminError::msg("the objective is not finite near this gain"));
        }
        Ok(g)
    }
}

/// The iteration cap of L-BFGS (each iteration costs `m·n + 1` or more
/// evaluations of the exact analysis).
const LBFGS_ITERATIONS: u64 = 60;

/// L-BFGS runs after the first, each from the best point so far, while
/// they improve it by more than `1e-12` relative.
const LBFGS_RESTARTS: usize = 1;

/// The most trial points of one backtracking line search (contraction
/// 1/2: steps down to `2⁻²⁴` of the first, module docs).
const LINE_SEARCH_TRIALS: usize = 24;

/// The best point of a finished run with its value and the iterations;
/// the start `x0` (value `f0`) when the run found nothing better.
fn best_of<G>(st: &IterState<Vec<f64>, G, (), (), (), f64>, x0: &[f64], f0: f64) -> (Vec<f64>, f64, u64) {
    let v = st.get_best_cost();
    match st.get_best_param() {
        Some(best) if v <= f0 => (best.clone(), v, st.get_iter()),
        _ => (x0.to_vec(), f0, st.get_iter()),
    }
}

/// One L-BFGS run from `x0` (forward-difference gradients): the best
/// point, its value, iterations.
fn lbfgs(problem: &Problem<'_>, x0: &[f64], scale: f64) -> (Vec<f64>, f64, u64) {
    let f0 = problem.value(x0);
    // Backtracking (Armijo) asks for values only, not gradients, at its
    // trial steps: More–Thuente spent about 140 evaluations an iteration
    // on a drone's 18 entries.
    let Ok(armijo) = ArmijoCondition::new(1e-4) else {
        return (x0.to_vec(), f0, 0);
    };
    let Ok(line_search) = BacktrackingLineSearch::new(armijo).rho(0.5) else {
        return (x0.to_vec(), f0, 0);
    };
    let solver = LBFGS::new(line_search, 7)
        .with_tolerance_grad(1e-10)
        .and_then(|s| s.with_tolerance_cost(1e-13 * (1.0 + f0.abs().min(1e300))));
    let Ok(solver) = solver else {
        return (x0.to_vec(), f0, 0);
    };
    let smooth = Smooth {
        problem,
        scale,
        trials: std::cell::Cell::new(0),
    };
    let run = Executor::new(smooth, solver)
        .configure(|state| state.param(x0.to_vec()).max_iters(LBFGS_ITERATIONS))
        .run();
    match run {
        Ok(res) => best_of(res.state(), x0, f0),
        Err(_) => (x0.to_vec(), f0, 0),
    }
}

/// One Nelder–Mead run from `x0` with simplex steps `rel` of each entry
/// (`floor` for a zero entry): the best point, its value, iterations.
fn nelder_mead(problem: &Problem<'_>, x0: &[f64], rel: f64, floor: f64) -> (Vec<f64>, f64, u64) {
    let mut simplex = vec![x0.to_vec()];
    for i in 0..x0.len() {
        let mut p = x0.to_vec();
        let h = if x0[i] != 0.0 { rel * x0[i].abs() } else { floor };
        p[i] += h;
        simplex.push(p);
    }
    let f0 = problem.value(x0);
    let tol = 1e-13 * (1.0 + f0.abs().min(1e300));
    let solver = match NelderMead::new(simplex).with_sd_tolerance(tol) {
        Ok(s) => s,
        Err(_) => return (x0.to_vec(), f0, 0),
    };
    let run = Executor::new(Cost(problem), solver)
        .configure(|state| state.max_iters(400 * x0.len() as u64))
        .run();
    match run {
        Ok(res) => best_of(res.state(), x0, f0),
        Err(_) => (x0.to_vec(), f0, 0),
    }
}

/// The exact-optimal gain for the scenario's objective, from the MARE
/// design `d` (its α kept; module docs). `sigma2_max` scales s* into the
/// reported critical σ²_max.
pub fn optimise(s: &Scenario, d: &Design, objective: Objective, sigma2_max: f64) -> OptimalGain {
    // Small networks: one thread (the parallel products and the pool's
    // hand-offs cost more than they save there: 3.7 ms against 0.4 ms an
    // evaluation on the paper's example, measured). Not from a worker of a
    // pool (a sweep's points): a worker that waits for another pool runs
    // its own pool's jobs meanwhile, other points, each of which would wait
    // the same way, nested until the stack overflows (seen on a sweep of
    // 884 exact-optimal points); there the points already fill the cores.
    // The batches of a gradient or of the local check then run on one
    // one-thread pool per core side by side ([`Problem::values`]).
    // Larger networks from outside a pool: on a worker of a pool of all
    // cores, so that each evaluation's many parallel loops are joins inside
    // the pool rather than jobs injected from outside, each of which puts
    // the calling thread to sleep and wakes it again.
    if rayon::current_thread_index().is_none() {
        let cores = rayon::current_num_threads();
        let small = s.graph.agents() <= SEQUENTIAL_AGENTS;
        let one_thread = || rayon::ThreadPoolBuilder::new().num_threads(1).build().ok();
        let pool = if small {
            one_thread()
        } else {
            rayon::ThreadPoolBuilder::new().num_threads(cores).build().ok()
        };
        if let Some(pool) = pool {
            let lanes: Vec<rayon::ThreadPool> = if small {
                (0..cores).filter_map(|_| one_thread()).collect()
            } else {
                Vec::new()
            };
            return pool.install(|| optimise_here(s, d, objective, sigma2_max, lanes));
        }
    }
    optimise_here(s, d, objective, sigma2_max, Vec::new())
}

/// Networks up to this many agents are optimised on one thread.
const SEQUENTIAL_AGENTS: usize = 64;

fn optimise_here(
    s: &Scenario,
    d: &Design,
    objective: Objective,
    sigma2_max: f64,
    lanes: Vec<rayon::ThreadPool>,
) -> OptimalGain {
    let (m, n) = (d.k.nrows(), d.k.ncols());
    let alpha = d.alpha;
    let f0: Vec<f64> = (0..m * n).map(|i| alpha * d.k[(i / n, i % n)]).collect();
    let norm0 = f0.iter().map(|v| v * v).sum::<f64>().sqrt();
    let problem = Problem {
        s,
        template: d,
        objective,
        m,
        n,
        evaluations: std::cell::Cell::new(0),
        collapse_norm: COLLAPSE * norm0,
        collapsed: std::cell::Cell::new(false),
        last: std::cell::RefCell::new(None),
        lanes,
    };
    let floor = (norm0 / ((m * n) as f64).sqrt()).max(1e-12);
    let delivery = objective == Objective::Delivery || s.channels.is_dropout();
    let v0 = problem.value(&f0);
    let mut out = OptimalGain {
        objective: objective.name(),
        alpha,
        optimal: problem.figures(&f0, alpha, sigma2_max, delivery),
        mare: problem.figures(&f0, alpha, sigma2_max, delivery),
        ratio: None,
        iterations: 0,
        evaluations: 0,
        local_check: None,
        unbounded: None,
    };
    // Nothing to optimise: no noise (s* = ∞).
    if v0 == f64::NEG_INFINITY {
        out.unbounded =
            Some("s* is unbounded already for the MARE gain: no channel has a variance to scale".into());
        out.evaluations = problem.evaluations.get();
        return out;
    }
    // The ray 2⁻ʲF₀ (module docs).
    if let Some(note) = unbounded_ray(&problem, &f0, v0, "αK_MARE") {
        out.unbounded = Some(note);
        out.evaluations = problem.evaluations.get();
        return out;
    }
    // Starts (module docs).
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    // Small problems: Nelder–Mead from five starts; more than four gain
    // entries: L-BFGS on forward differences from the MARE gain, then
    // Nelder–Mead restarts (module docs).
    let small = m * n <= 4;
    let mut starts = vec![f0.clone()];
    if small && s.graph.agents() <= SEQUENTIAL_AGENTS {
        starts.push(f0.iter().map(|v| 0.5 * v).collect());
        starts.push(f0.iter().map(|v| 2.0 * v).collect());
        for _ in 0..2 {
            starts.push(
                f0.iter()
                    .map(|v| v * (1.0 + 0.5 * rng.random_range(-1.0..1.0)))
                    .collect(),
            );
        }
    }
    let mut best = (f0.clone(), v0);
    let mut iterations = 0;
    for x in &starts {
        let (p, v, it) = if small {
            nelder_mead(&problem, x, 0.1, floor)
        } else {
            lbfgs(&problem, x, floor)
        };
        iterations += it;
        if v < best.1 {
            best = (p, v);
        }
    }
    // Restarts from the best: small problems with a fresh, smaller simplex
    // (Nelder–Mead in 18 dimensions takes thousands of evaluations), larger
    // ones with a fresh L-BFGS (its memory cleared: it stops at a kink,
    // module docs).
    for _ in 0..if small { 20 } else { LBFGS_RESTARTS } {
        let (p, v, it) = if small {
            nelder_mead(&problem, &best.0, 0.01, 0.01 * floor)
        } else {
            lbfgs(&problem, &best.0, floor)
        };
        iterations += it;
        let gain = best.1 - v;
        if v < best.1 {
            best = (p, v);
        }
        // (a NaN gain stops too)
        if gain.is_nan() || gain <= 1e-12 * (1.0 + best.1.abs()) {
            break;
        }
    }
    // A search that ran towards F = 0, or a result that still improves
    // along its own ray: no optimum (module docs).
    let note = if problem.collapsed.get() {
        Some(format!(
            "the objective has no optimum: the search ran towards F = 0 (‖F‖ below {COLLAPSE:e}·‖αK_MARE‖; {} at the best point before); \
             a vanishing gain tolerates ever more noise (M(A) = {}; Remark 4). The gain stays the MARE's",
            objective_figure(objective, best.1),
            s.agent.mahler_measure()
        ))
    } else {
        unbounded_ray(&problem, &best.0, best.1, "F*")
    };
    if let Some(note) = note {
        out.unbounded = Some(note);
        out.iterations = iterations;
        out.evaluations = problem.evaluations.get();
        return out;
    }
    out.local_check = Some(local_check(&problem, &best.0, best.1, &mut rng));
    out.optimal = problem.figures(&best.0, alpha, sigma2_max, delivery);
    out.iterations = iterations;
    out.ratio = match objective {
        Objective::CriticalScale => match (out.optimal.critical_scale, out.mare.critical_scale) {
            (Some(a), Some(b)) if b > 0.0 => Some(a / b),
            _ => None,
        },
        Objective::Decay => (out.optimal.spectral_radius > 0.0)
            .then(|| out.mare.spectral_radius / out.optimal.spectral_radius),
        Objective::Delivery => match (out.optimal.critical_delivery, out.mare.critical_delivery) {
            (Some(Some(a)), Some(Some(b))) if a > 0.0 => Some(b / a),
            _ => None,
        },
    };
    out.evaluations = problem.evaluations.get();
    out
}

/// How close to `F = 0` (relative to `‖αK_MARE‖`) the search may go before
/// the objective is declared unbounded.
const COLLAPSE: f64 = 1e-6;

/// Whether the objective improves at every halving along `2⁻ʲx`,
/// `j = 1..8`, and by a factor of 8 in all (s* up, or q* down): the note
/// saying so (module docs). Not for `decay`, which is bounded.
fn unbounded_ray(problem: &Problem<'_>, x: &[f64], v: f64, name: &str) -> Option<String> {
    if problem.objective == Objective::Decay {
        return None;
    }
    let mut prev = v;
    for j in 1..=8 {
        let t = 0.5f64.powi(j);
        let vj = problem.value(&x.iter().map(|u| t * u).collect::<Vec<_>>());
        if vj.is_nan() || vj >= prev {
            return None;
        }
        prev = vj;
    }
    let grew = match problem.objective {
        Objective::CriticalScale => v < 0.0 && prev <= 8.0 * v,
        _ => prev > 0.0 && v >= 8.0 * prev,
    };
    grew.then(|| {
        format!(
            "the objective has no optimum: along F = 2⁻ʲ·{name} it improves at every halving ({} at j = 0, {} at j = 8); \
             a vanishing gain tolerates ever more noise (M(A) = {}; Remark 4). The gain stays the MARE's",
            objective_figure(problem.objective, v),
            objective_figure(problem.objective, prev),
            problem.s.agent.mahler_measure()
        )
    })
}

/// The objective's value as its figure: s*, ρ or q*.
fn objective_figure(objective: Objective, v: f64) -> String {
    match objective {
        Objective::CriticalScale => format!("s* = {:.6}", -v),
        Objective::Decay => format!("ρ = {v:.6}"),
        Objective::Delivery => format!("q* = {v:.6}"),
    }
}

/// The local-optimality check (module docs).
fn local_check(problem: &Problem<'_>, x: &[f64], v: f64, rng: &mut ChaCha8Rng) -> LocalCheck {
    const STEP: f64 = 1e-4;
    let d = x.len();
    let norm = x.iter().map(|t| t * t).sum::<f64>().sqrt().max(1e-300);
    let tol = 1e-9 * (1.0 + v.abs());
    let mut points = Vec::with_capacity(2 * d + 8);
    let mut probe = |p: Vec<f64>| points.push(p);
    for i in 0..d {
        let h = if x[i] != 0.0 {
            STEP * x[i].abs()
        } else {
            STEP * norm / (d as f64).sqrt()
        };
        for sign in [1.0, -1.0] {
            let mut p = x.to_vec();
            p[i] += sign * h;
            probe(p);
        }
    }
    for _ in 0..4 {
        let u: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let un = u.iter().map(|t| t * t).sum::<f64>().sqrt().max(1e-300);
        for sign in [1.0, -1.0] {
            probe(
                x.iter()
                    .zip(&u)
                    .map(|(xi, ui)| xi + sign * STEP * norm * ui / un)
                    .collect(),
            );
        }
    }
    // All probes side by side (Problem::values).
    let best_improvement = problem
        .values(&points)
        .iter()
        .fold(f64::NEG_INFINITY, |b, fp| b.max(v - fp));
    LocalCheck {
        holds: best_improvement <= tol,
        step: STEP,
        probes: points.len(),
        best_improvement,
    }
}

"""robust_consensus: mean-square consensus of multi-agent systems over
stochastic uncertain channels (Li & Chen), from NumPy.

Agents ``x_i(k+1) = A x_i(k) + B u_i(k)`` run the protocol
``u_i = α Σ_j a_ij (1 + Δ_ij(k)) K (x_i − x_j)`` over links that multiply
what they carry by ``1 + Δ_ij(k)``, a white noise of variance ``σ_ij²``.
The gain comes from the modified algebraic Riccati equation (MARE, the
paper's eq. (7)); the exact analysis decides mean-square consensus
(necessary and sufficient) from the second-moment operator; the Monte
Carlo simulates the channel models.

The functions follow python-control's conventions: NumPy arrays in and
out (nested lists accepted), keyword arguments, results that unpack like
tuples where python-control returns tuples (``P, K = mare(A, B, Q)``).

>>> import robust_consensus as rc
>>> P, K = rc.mare([[1, 1], [0, 1]], [[0], [1]], 3 * np.eye(2), delta=0.9)
>>> s = rc.Scenario.paper()
>>> rc.exact(s).rho                     # spectral radius of the operator
>>> sim = rc.simulate(s, runs=200, seed=1)
>>> sim.mean_square, sim.exact          # D(k) estimated, and exact

Long calls (``analyze``, ``exact``, ``simulate``, ``sweep``, ``design``)
release the GIL, so other Python threads run meanwhile, and answer Ctrl-C
with ``KeyboardInterrupt`` within about 50 ms (a simulation or sweep then
stops; an exact analysis finishes in the background and is dropped).
"""

from __future__ import annotations

import csv
import io
import json
import os
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from ._core import Scenario
from ._errors import (
    ArgumentError,
    ArgumentTypeError,
    DeltaTooLarge,
    NoConvergence,
    NotCovered,
    NotStabilizable,
    RiccatiError,
    RobustConsensusError,
    ScenarioError,
)

__version__: str = _core.__version__

__all__ = [
    "Scenario",
    "mare",
    "MareResult",
    "analyze",
    "exact",
    "ExactResult",
    "simulate",
    "SimulationResult",
    "sweep",
    "Table",
    "design",
    "critical_transition",
    "RobustConsensusError",
    "ArgumentError",
    "ArgumentTypeError",
    "ScenarioError",
    "RiccatiError",
    "NotStabilizable",
    "DeltaTooLarge",
    "NoConvergence",
    "NotCovered",
]

ArrayLike = Union[np.ndarray, Sequence[Sequence[float]], Sequence[float], float]
ScenarioLike = Union[Scenario, str, "os.PathLike[str]"]
Progress = Callable[[int, int], Any]


# --------------------------------------------------------------------------
# arguments


def _matrix(name: str, x: Any, square: bool = False) -> np.ndarray:
    """``x`` as a C-contiguous float64 matrix, or an ArgumentError naming
    ``name``: ragged lists, 1-D or 3-D arrays, complex, boolean, object or
    string dtypes, NaN and infinities are refused. A scalar is a 1×1
    matrix."""
    if x is None:
        raise ArgumentError(f"{name}: a matrix is required, got None", argument=name)
    try:
        a = x if isinstance(x, np.ndarray) else np.asarray(x)
    except (ValueError, TypeError) as e:
        raise ArgumentError(
            f"{name}: not a matrix (a ragged list? every row must have the same length): {e}", argument=name
        ) from None
    kind = a.dtype.kind
    if kind == "O":
        raise ArgumentError(
            f"{name}: not a matrix of numbers (a ragged list, or entries that are not numbers)", argument=name
        )
    if kind == "c":
        raise ArgumentTypeError(f"{name}: complex entries (dtype {a.dtype}); the matrices are real", argument=name)
    if kind == "b":
        raise ArgumentTypeError(f"{name}: boolean entries; give real numbers", argument=name)
    if kind not in "iuf":
        raise ArgumentTypeError(f"{name}: dtype {a.dtype} is not a real number type", argument=name)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim != 2:
        hint = " (write a column as [[0.0], [1.0]])" if a.ndim == 1 else ""
        raise ArgumentError(
            f"{name}: must be a 2-D array (a matrix), found a {a.ndim}-D array of shape {a.shape}{hint}",
            argument=name,
        )
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ArgumentError(f"{name}: is empty (shape {a.shape})", argument=name)
    a = np.ascontiguousarray(a, dtype=np.float64)
    finite = np.isfinite(a)
    if not finite.all():
        i, j = np.argwhere(~finite)[0]
        raise ArgumentError(f"{name}: entry [{i}, {j}] is {a[i, j]} (NaN or infinite)", argument=name)
    if square and a.shape[0] != a.shape[1]:
        raise ArgumentError(f"{name}: must be square, found {a.shape[0]}×{a.shape[1]}", argument=name)
    return a


def _number(name: str, x: Any) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise ArgumentTypeError(f"{name}: must be a real number, got {type(x).__name__}", argument=name)
    v = float(x)
    if not np.isfinite(v):
        raise ArgumentError(f"{name}: must be finite, got {v}", argument=name)
    return v


def _count(name: str, x: Any, minimum: int = 1) -> Optional[int]:
    if x is None:
        return None
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
        raise ArgumentTypeError(f"{name}: must be an integer, got {type(x).__name__}", argument=name)
    v = int(x)
    if v < minimum:
        raise ArgumentError(f"{name}: must be at least {minimum}, got {v}", argument=name)
    return v


def _scenario(s: Any) -> Scenario:
    if isinstance(s, Scenario):
        return s
    if isinstance(s, (str, os.PathLike)):
        return Scenario.from_file(os.fspath(s))
    raise ArgumentTypeError(
        f"scenario: expected a Scenario (or the path of a scenario file), got {type(s).__name__}",
        argument="scenario",
    )


def _arrays(obj: Any) -> Any:
    """JSON values with every matrix (a list of equal-length lists of
    numbers) as a NumPy array."""
    if isinstance(obj, dict):
        return {k: _arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        if (
            obj
            and all(isinstance(r, list) and r for r in obj)
            and len({len(r) for r in obj}) == 1
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for r in obj for v in r)
        ):
            return np.array(obj, dtype=np.float64)
        return [_arrays(v) for v in obj]
    return obj


# --------------------------------------------------------------------------
# the MARE


class MareResult:
    """The solution of a MARE: unpacks as ``P, K = mare(...)`` like
    ``control.dare``; also ``.residual`` (relative), ``.residual_max``
    (largest absolute entry of ``g_γ(P) − P``), ``.iterations`` and
    ``.gamma``."""

    __slots__ = ("P", "K", "residual", "residual_max", "iterations", "gamma")

    def __init__(self, P: np.ndarray, K: np.ndarray, residual: float, residual_max: float, iterations: int, gamma: float):
        self.P = P
        self.K = K
        self.residual = residual
        self.residual_max = residual_max
        self.iterations = iterations
        self.gamma = gamma

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.P, self.K))

    def __len__(self) -> int:
        return 2

    def __getitem__(self, i: int) -> np.ndarray:
        return (self.P, self.K)[i]

    def __repr__(self) -> str:
        return (
            f"MareResult(P={self.P!r}, K={self.K!r}, residual={self.residual:.3e}, "
            f"iterations={self.iterations}, gamma={self.gamma})"
        )


def mare(
    A: ArrayLike,
    B: ArrayLike,
    Q: ArrayLike,
    *,
    delta: Optional[float] = None,
    gamma: Optional[float] = None,
    R: Optional[ArrayLike] = None,
) -> MareResult:
    """Solve the modified algebraic Riccati equation (the paper's eq. (7))

        P = AᵀPA + Q − γ · AᵀPB (BᵀPB + R)⁻¹ BᵀPA,   γ = 1 − δ̆²,

    for its stabilising solution ``P ≻ 0`` and the gain
    ``K = −(BᵀPB + R)⁻¹ BᵀPA`` of the protocol ``u = α Σ a_ij K (x_i − x_j)``.

    Give ``delta`` (δ̆, the paper's parameter) or ``gamma`` (γ ∈ (0, 1]),
    not both; neither means γ = 1, the ordinary DARE (then ``P`` equals
    ``scipy.linalg.solve_discrete_are(A, B, Q, R)``). ``R`` defaults to the
    zero matrix, as in the paper. Note the sign: python-control's ``dare``
    returns ``G`` with ``u = −G x``; here ``K = −G``.

    Returns a :class:`MareResult` (``P, K = mare(...)``).

    Raises :class:`ArgumentError` for a bad matrix (named), and
    :class:`NotStabilizable` (``.eigenvalue``), :class:`DeltaTooLarge`
    (``.delta``, ``.limit`` = 1/M(A), Lemma 2) or :class:`NoConvergence`
    when the MARE has no stabilising solution.
    """
    a = _matrix("A", A, square=True)
    b = _matrix("B", B)
    q = _matrix("Q", Q, square=True)
    n, m = a.shape[0], b.shape[1]
    if b.shape[0] != n:
        raise ArgumentError(f"B: must have {n} rows (as A), found {b.shape[0]}×{b.shape[1]}", argument="B")
    if q.shape[0] != n:
        raise ArgumentError(f"Q: must be {n}×{n} (as A), found {q.shape[0]}×{q.shape[1]}", argument="Q")
    if R is None:
        r = np.zeros((m, m))
    else:
        r = _matrix("R", R, square=True)
        if r.shape[0] != m:
            raise ArgumentError(f"R: must be {m}×{m} (B has {m} columns), found {r.shape[0]}×{r.shape[1]}", argument="R")
    if delta is not None and gamma is not None:
        raise ArgumentError("delta, gamma: give one of them (γ = 1 − δ̆²), not both", argument="delta")
    if delta is not None:
        d = _number("delta", delta)
        if not 0.0 <= d < 1.0:
            raise ArgumentError(f"delta: must lie in [0, 1), got {d}", argument="delta")
        g = 1.0 - d * d
    elif gamma is not None:
        g = _number("gamma", gamma)
    else:
        g = 1.0
    out = _core.mare(a, b, q, r, g)
    return MareResult(out["P"], out["K"], out["residual"], out["residual_max"], out["iterations"], out["gamma"])


# --------------------------------------------------------------------------
# analysis


def analyze(scenario: ScenarioLike, *, exact: bool = True, best_alpha: Optional[bool] = None) -> Dict[str, Any]:
    """The analysis of ``rcons analyze --json`` as a dict, matrices as
    NumPy arrays: agents (Mahler measure M(A), stabilizability), graph
    (λ_min, λ_max of the Laplacian), channels (σ²_max), the design (α, δ̆,
    P, K), the paper's Theorems 1–3 (``sufficient``), and with
    ``exact=True`` the exact mean-square analysis (``exact``).

    ``best_alpha``: None computes the best α for networks of up to 12
    agents (the CLI's default), True always, False never.
    """
    s = _scenario(scenario)
    text = _core.analyze(s, bool(exact), None if best_alpha is None else bool(best_alpha))
    return _arrays(json.loads(text))


def critical_transition(scenario: ScenarioLike, i: int, j: int) -> Dict[str, Any]:
    """The transition probability ``p_ij`` of a Markov-switching scenario
    (modes numbered from 1, as in ``markov.transition[i][j]``) at which
    mean-square consensus is lost or gained, over ``[0, p_ij + p_ii]``
    with the row kept stochastic by ``p_ii`` (``rcons analyze
    --critical-transition i,j``): ``value`` (None where both ends of the
    range are on the same side), its verified ``bracket`` (consensus
    checked on one side, none on the other; None where the checks did not
    hold), the ``range`` and ``stable_at_ends`` (a checked verdict at
    ``p_ij = 0`` and at the top of the range, None where undecided). The
    protocol is the scenario's design (α, K)."""
    s = _scenario(scenario)
    ii, jj = _count("i", i), _count("j", j)
    if ii is None or jj is None:
        raise ArgumentTypeError("i, j: the mode numbers are integers from 1", argument="i" if ii is None else "j")
    return _arrays(json.loads(_core.critical_transition(s, ii, jj)))


class ExactResult:
    """The exact mean-square analysis of a scenario.

    Mean-square consensus holds exactly when ρ, the spectral radius of the
    second-moment operator T on the disagreement, is below 1; ``rho`` lies
    in the verified ``rho_bracket``. ``critical_scale`` (s*) is the largest
    common factor on all channel variances that keeps ρ < 1, with its
    ``critical_scale_bracket``; ``critical_sigma2_max`` is s*·σ²_max, the
    channel variance the design tolerates, to compare with the theorem's
    certified σ²_max (``conservatism`` is their ratio); ``critical_delivery``
    is the smallest delivery probability that keeps consensus on dropout
    links (None otherwise). ``stable`` is True, False or None (undecided).
    ``report`` holds the whole ``exact`` section of :func:`analyze`.
    """

    def __init__(self, scenario: Scenario, report: Dict[str, Any]):
        self.scenario = scenario
        self.report = report
        self.rho: Optional[float] = report.get("spectral_radius")
        br = report.get("spectral_radius_bracket")
        self.rho_bracket: Optional[Tuple[float, float]] = tuple(br) if br else None  # type: ignore[assignment]
        self.stable: Optional[bool] = report.get("mean_square_stable")
        self.mean_radius: Optional[float] = report.get("mean_radius")
        self.critical_scale: Optional[float] = report.get("critical_scale")
        cb = report.get("critical_scale_bracket")
        self.critical_scale_bracket: Optional[Tuple[float, float]] = tuple(cb) if cb else None  # type: ignore[assignment]
        self.critical_sigma2_max: Optional[float] = report.get("critical_sigma2_max")
        self.critical_delivery: Optional[float] = report.get("critical_delivery")
        self.conservatism: Optional[float] = report.get("conservatism")
        self.certificate: Optional[Dict[str, Any]] = report.get("certificate")
        self.method: Optional[str] = report.get("method")

    @property
    def s_star(self) -> Optional[float]:
        """s*, the same as ``critical_scale``."""
        return self.critical_scale

    def trajectory(self, steps: int, x0: Optional[ArrayLike] = None) -> np.ndarray:
        """The exact ``D(k) = E Σ_i ‖x_i(k) − x̄(k)‖²`` (the disagreement the
        simulation estimates), ``k = 0..steps``, from the second-moment
        recursion, starting from ``x0`` (``N × n``) or from the scenario's
        initial states (a random start: its covariance)."""
        t = _count("steps", steps)
        if t is None:
            raise ArgumentTypeError("steps: an integer number of steps is required", argument="steps")
        x = None if x0 is None else _matrix("x0", x0)
        return _core.trajectory(self.scenario, t, x)

    def __repr__(self) -> str:
        return (
            f"ExactResult(rho={self.rho}, stable={self.stable}, critical_scale={self.critical_scale}, "
            f"critical_sigma2_max={self.critical_sigma2_max})"
        )


def exact(scenario: ScenarioLike) -> ExactResult:
    """The exact mean-square analysis (necessary and sufficient): ρ with
    its bracket and certificate, s*, the critical σ²_max, the critical
    delivery probability and the theorem's conservatism. Raises
    :class:`NotCovered` where the exact analysis does not apply."""
    s = _scenario(scenario)
    report = json.loads(_core.analyze(s, True, False)).get("exact") or {}
    if report.get("skipped"):
        raise NotCovered(f"the exact analysis does not cover this scenario: {report.get('reason')}")
    return ExactResult(s, _arrays(report))


# --------------------------------------------------------------------------
# Monte Carlo


class SimulationResult:
    """A Monte Carlo run set, as arrays (``T`` steps, ``N`` agents of ``n``
    states):

    * ``mean_square`` (T + 1,): the estimate of ``D(k)``;
    * ``std_error`` (T + 1,): its plain standard error;
    * ``interval`` (T + 1, 2): the batch-means 95 % interval (read this one:
      multiplicative noise makes ``D`` heavy-tailed);
    * ``alive`` (T + 1,): runs not diverged at each step;
    * ``exact`` (T + 1,) or None: the exact ``D(k)`` (for ``N·n ≤ 200``);
    * ``mean_relative`` (len(relative_steps), N, n): the mean over the runs
      of ``x_i(k) − x_1(k)`` at the steps ``relative_steps`` (every step,
      unless ``(T + 1)·N·n`` exceeds 500 000: then every s-th, as the CLI
      records them);
    * ``runs`` (K, T + 1, N, n) or None: the sample paths of the first
      ``save_runs`` runs (NaN after a divergence);
    * ``mode_occupancy`` (T + 1, S) or None: for a Markov-switching network
      (``[markov]``), the fraction of the runs alive in each mode;
    * ``info``: runs, steps, seed, kernel, divergences, decay rate, timing.

    The numbers are those of ``rcons simulate`` for the same scenario and
    seed, bit for bit, for any thread count.
    """

    def __init__(self, d: Dict[str, Any]):
        self.mean_square: np.ndarray = d["mean_square"]
        self.std_error: np.ndarray = d["std_error"]
        self.interval: np.ndarray = d["interval"]
        self.alive: np.ndarray = d["alive"]
        self.exact: Optional[np.ndarray] = d["exact"]
        self.mean_relative: np.ndarray = d["mean_relative"]
        self.relative_steps: np.ndarray = d["relative_steps"]
        self.runs: Optional[np.ndarray] = d["runs"]
        self.mode_occupancy: Optional[np.ndarray] = d["mode_occupancy"]
        self.info: Dict[str, Any] = d["info"]

    @property
    def steps(self) -> np.ndarray:
        """The steps ``0..T``."""
        return np.arange(len(self.mean_square))

    def __repr__(self) -> str:
        i = self.info
        return (
            f"SimulationResult(runs={i['runs']}, steps={i['steps']}, seed={i['seed']}, "
            f"D(T)={self.mean_square[-1]:.6g}, kernel={i['noise_sampling']!r})"
        )


def simulate(
    scenario: ScenarioLike,
    *,
    runs: Optional[int] = None,
    steps: Optional[int] = None,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    save_runs: int = 0,
    progress: Optional[Progress] = None,
) -> SimulationResult:
    """Monte Carlo of the protocol over the scenario's channel models (the
    paper's Fig. 4–5): ``runs`` independent runs of ``steps`` steps from
    ``seed`` (each defaults to the scenario's ``[simulation]``), on
    ``threads`` threads (default: all cores; the result does not depend on
    it). ``save_runs`` keeps the sample paths of the first runs.
    ``progress(done, total)`` is called with the runs completed.

    Returns a :class:`SimulationResult`. Releases the GIL; Ctrl-C stops the
    runs and raises ``KeyboardInterrupt``.
    """
    s = _scenario(scenario)
    r = _count("runs", runs)
    t = _count("steps", steps)
    th = _count("threads", threads)
    k = _count("save_runs", save_runs, minimum=0) or 0
    if seed is not None:
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise ArgumentTypeError(f"seed: must be an integer, got {type(seed).__name__}", argument="seed")
        if not 0 <= int(seed) < 2**64:
            raise ArgumentError(f"seed: must lie in [0, 2**64), got {seed}", argument="seed")
    if progress is not None and not callable(progress):
        raise ArgumentTypeError("progress: must be callable as progress(done, total)", argument="progress")
    d = _core.simulate(s, r, t, None if seed is None else int(seed), th, k, progress)
    return SimulationResult(d)


# --------------------------------------------------------------------------
# sweeps and design


class Table(dict):
    """A sweep's ``results.csv`` as columns: ``{name: array}``, one entry
    per point in point order (numbers as float arrays, empty cells NaN;
    text columns as arrays of str)."""

    def to_pandas(self) -> Any:
        """The table as a ``pandas.DataFrame`` (needs pandas)."""
        try:
            import pandas as pd  # type: ignore[import-not-found,import-untyped,unused-ignore]
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Table.to_pandas() needs pandas: pip install pandas") from e
        return pd.DataFrame(dict(self))


def _column(values: List[str]) -> np.ndarray:
    """A column of ``results.csv``: numbers as float (empty cells NaN),
    ``true``/``false`` as bool (object with None where a cell is empty),
    anything else as str."""
    if values and all(v in ("true", "false", "") for v in values) and any(v != "" for v in values):
        if "" in values:
            return np.array([None if v == "" else v == "true" for v in values], dtype=object)
        return np.array([v == "true" for v in values], dtype=bool)
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=np.float64)
    except ValueError:
        return np.array(values, dtype=str)


def sweep(scenario: ScenarioLike, *, threads: Optional[int] = None, progress: Optional[Progress] = None) -> Table:
    """Every point of the scenario's ``[sweep]`` section (the axes of ``rcons
    sweep``), analysed and optionally simulated, in memory: a
    :class:`Table` with one column per ``results.csv`` column.
    ``progress(done, total)`` is called with the points completed.
    Releases the GIL; Ctrl-C raises ``KeyboardInterrupt``."""
    s = _scenario(scenario)
    th = _count("threads", threads)
    if progress is not None and not callable(progress):
        raise ArgumentTypeError("progress: must be callable as progress(done, total)", argument="progress")
    header, rows = _core.sweep(s, th, progress)
    names = next(csv.reader([header]))
    cells = list(csv.reader(io.StringIO("\n".join(rows)))) if rows else []
    return Table({name: _column([r[i] for r in cells]) for i, name in enumerate(names)})


def design(scenario: ScenarioLike, *, objective: Optional[str] = None) -> Dict[str, Any]:
    """The exact-optimal gain beside the MARE gain (``rcons design
    --json``): ``optimal_gain`` holds K*, α*, s*, ρ and the critical
    delivery for K* and for the MARE gain, the ratio (robustness gained),
    iterations, evaluations and the local-optimality check; ``theorem`` and
    ``mare_certified_sigma2_max`` the paper's certificate for the MARE gain.
    ``objective``: ``"critical-scale"`` (maximise s*, default),
    ``"decay"`` (minimise ρ) or ``"delivery"`` (minimise the critical
    delivery probability)."""
    s = _scenario(scenario)
    if objective is not None and not isinstance(objective, str):
        raise ArgumentTypeError("objective: must be a str", argument="objective")
    return _arrays(json.loads(_core.design(s, objective)))

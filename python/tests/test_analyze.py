"""`analyze` and `exact` from Python against `rcons analyze --json`."""

import json

import numpy as np
import pytest

import robust_consensus as rc
from conftest import EXAMPLES, plain

# Scenario files of examples/ whose analysis takes minutes (an 18-entry
# gain optimised; the exact analysis of 1000 drones) or tens of seconds (the
# benchmark sizes of the exact analysis: switching networks of 100 to 300
# agents, a directed chain of 50 double integrators, 1000 agents): compared without
# the exact analysis, or (the optimiser) not at all. The same paths are
# compared with the exact analysis on the smaller examples
# (markov/jammed-ring, directed, regular6/drones-200, regular6-200);
# tests/design.rs and the README's figures cover the large ones.
SLOW = {
    "regular6/drones-1000.toml": "--no-exact",
    "design/drones-20.toml": None,
    "markov/four-modes-100.toml": "--no-exact",
    "markov/jammed-ring-100.toml": "--no-exact",
    "markov/jammed-ring-200.toml": "--no-exact",
    "markov/jammed-ring-300.toml": "--no-exact",
    "markov/bursty-loss-300.toml": "--no-exact",
    "markov/thinned-ring-300.toml": "--no-exact",
    "markov/ring-rewired-300.toml": "--no-exact",
    "markov/random-regular-300.toml": "--no-exact",
    "markov/random-regular-300-four-modes.toml": "--no-exact",
    "directed-chain/chain-50-double.toml": "--no-exact",
    "regular6/regular6-1000.toml": "--no-exact",
}


def _scenarios():
    out = []
    for p in sorted(EXAMPLES.rglob("*.toml")):
        rel = p.relative_to(EXAMPLES).as_posix()
        if rel.startswith("riccati/"):
            continue  # a MARE problem for `rcons riccati`, not a scenario
        out.append(rel)
    return out


@pytest.mark.parametrize("rel", _scenarios())
def test_analyze_equals_the_cli(rel, rcons):
    if rel in SLOW and SLOW[rel] is None:
        pytest.skip("the exact-optimal design of 18 gain entries takes over a minute (tests/design.rs)")
    path = EXAMPLES / rel
    flags = [SLOW[rel]] if rel in SLOW else []
    cli = json.loads(rcons("analyze", path, "--json", *flags).stdout)
    s = rc.Scenario.from_file(str(path))
    py = rc.analyze(s, exact="--no-exact" not in flags)
    assert plain(py) == plain(cli)


def test_matrices_are_arrays():
    a = rc.analyze(rc.Scenario.paper(), exact=False)
    assert isinstance(a["design"]["P"], np.ndarray) and a["design"]["P"].shape == (2, 2)
    assert isinstance(a["design"]["K"], np.ndarray) and a["design"]["K"].shape == (1, 2)
    assert a["exact"] is None


def test_exact_of_the_paper(rcons_json):
    e = rc.exact(rc.Scenario.paper())
    cli = rcons_json("analyze", "--json")["exact"]
    assert e.rho == cli["spectral_radius"]
    assert e.rho_bracket[0] <= e.rho <= e.rho_bracket[1]
    assert e.stable is True
    assert e.critical_scale == cli["critical_scale"] == e.s_star
    # s*·σ²_max: the paper's example tolerates σ²_max up to 4.92 (README).
    assert e.critical_sigma2_max == pytest.approx(4.9238, abs=1e-3)
    assert e.conservatism == cli["conservatism"]
    assert e.critical_delivery is None
    assert e.certificate["kind"] == "lyapunov"


def test_exact_loop_over_variances():
    s = rc.Scenario.paper()
    rhos = [rc.exact(s.replace({"channel.variance": v})).rho for v in (0.0, 1.0, 1.5, 2.0, 3.0)]
    assert all(a < b for a, b in zip(rhos, rhos[1:]))
    # s* = 1.6413 at variance 1.5: the boundary is at variance 2.462.
    assert rc.exact(s.replace({"channel.variance": 2.4})).stable is True
    assert rc.exact(s.replace({"channel.variance": 2.55})).stable is False


def test_trajectory_matches_the_dense_recursion():
    # D(k) of the second-moment recursion, computed here from scratch for
    # a 3-agent path of scalar agents (an independent dense reference).
    toml = """
[agent]
A = [[1.1]]
B = [[1.0]]
[graph]
topology = "undirected"
agents = 3
family = "path"
[channel]
variance = 0.3
[protocol]
alpha = 0.4
gain = [[-0.8]]
[simulation]
x0 = [[1.0], [0.0], [-2.0]]
"""
    s = rc.Scenario.from_toml(toml)
    d = rc.exact(s).trajectory(20)
    a, k, alpha, var = 1.1, -0.8, 0.4, 0.3
    L = np.array([[1, -1, 0], [-1, 2, -1], [0, -1, 1]], dtype=float)
    links = [(0, 1), (1, 0), (1, 2), (2, 1)]  # i hears j
    F = a * np.eye(3) + alpha * k * L
    X = np.outer([1.0, 0.0, -2.0], [1.0, 0.0, -2.0])
    P = np.eye(3) - np.ones((3, 3)) / 3
    ref = []
    for _ in range(21):
        ref.append(np.trace(P @ X @ P))
        Xn = F @ X @ F.T
        for i, j in links:
            e = np.zeros(3)
            e[i], e[j] = 1.0, -1.0
            g = alpha * k * np.zeros((3, 3))
            g[i] = alpha * k * e
            Xn += var * g @ X @ g.T
        X = Xn
    np.testing.assert_allclose(d, ref, rtol=1e-10)
    d0 = rc.exact(s).trajectory(3, x0=[[0.0], [1.0], [0.0]])
    assert d0[0] == pytest.approx(2.0 / 3.0)


def test_exact_refuses_what_it_does_not_cover():
    s = rc.Scenario.paper().to_dict()
    s["channel"] = {"model": "gilbert-elliott", "p_good_to_bad": 0.1, "p_bad_to_good": 0.5}
    sc = rc.Scenario.from_dict(s)
    with pytest.raises(rc.NotCovered):
        rc.exact(sc)


def test_critical_transition_equals_the_cli(rcons, tmp_path):
    # The 20-agent jammed ring with a louder jammer: consensus is lost at
    # an entry probability of about 0.0135.
    text = (EXAMPLES / "markov/jammed-ring.toml").read_text().replace("variance = 1.5", "variance = 10.0")
    path = tmp_path / "jammer.toml"
    path.write_text(text)
    cli = json.loads(rcons("analyze", path, "--json", "--critical-transition", "1,2").stdout)
    want = cli["switching"]["critical_transition"]
    got = rc.critical_transition(str(path), 1, 2)
    assert plain(got) == plain(want)
    lo, hi = got["bracket"]
    assert lo <= got["value"] <= hi and 0.0 < lo < hi < 0.05
    assert got["stable_at_ends"] == [True, False]


def test_critical_transition_names_bad_modes():
    path = str(EXAMPLES / "markov/jammed-ring.toml")
    with pytest.raises(rc.ArgumentError, match="markov.transition"):
        rc.critical_transition(path, 1, 1)
    with pytest.raises(rc.ArgumentError, match="scenario"):
        rc.critical_transition(rc.Scenario.paper(), 1, 2)
    with pytest.raises(rc.ArgumentTypeError):
        rc.critical_transition(path, 1.0, 2)

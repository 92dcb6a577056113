"""`sweep` and `design` from Python against `rcons sweep` and `rcons design --json`."""

import csv
import json

import numpy as np
import pytest

import robust_consensus as rc
from conftest import EXAMPLES, plain


@pytest.mark.parametrize("name", ["paper-variance.toml", "paper-map.toml"])
def test_sweep_equals_results_csv(name, rcons, tmp_path):
    path = EXAMPLES / "sweeps" / name
    rcons("sweep", path, "--out", tmp_path / "out", "--quiet")
    with open(tmp_path / "out" / "results.csv") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    seen = []
    table = rc.sweep(rc.Scenario.from_file(str(path)), progress=lambda d, t: seen.append((d, t)))
    assert list(table) == header
    assert seen[-1] == (len(body), len(body))
    for i, h in enumerate(header):
        cells = [r[i] for r in body]
        col = table[h]
        assert len(col) == len(cells)
        for v, c in zip(col, cells):
            if c == "":
                assert v is None or (isinstance(v, float) and np.isnan(v))
            elif c in ("true", "false"):
                assert v == (c == "true")
            else:
                try:
                    assert float(v) == float(c)
                except ValueError:
                    assert v == c


def test_sweep_needs_axes():
    with pytest.raises(rc.ScenarioError) as e:
        rc.sweep(rc.Scenario.paper())
    assert e.value.field == "sweep"


def test_design_equals_the_cli(rcons_json):
    path = EXAMPLES / "design" / "unstable-cycle.toml"
    cli = rcons_json("design", path, "--json")
    py = rc.design(rc.Scenario.from_file(str(path)))

    assert plain(py) == plain(cli)
    assert py["optimal_gain"]["ratio"] >= 1.0 or py["optimal_gain"].get("unbounded")


def test_design_objective_is_checked():
    with pytest.raises(rc.ArgumentError) as e:
        rc.design(rc.Scenario.paper(), objective="fastest")
    assert e.value.argument == "objective"


def test_gain_as_a_replace_path_and_a_sweep_axis():
    s = rc.Scenario.from_file(str(EXAMPLES / "design" / "unstable-cycle.toml"))
    mare = rc.exact(s.replace({"protocol.gain": "mare"}))
    best = rc.exact(s.replace({"protocol.gain": "exact-optimal"}))
    # The README's figure: the optimised gain tolerates 3.29× the MARE gain's variance.
    assert best.critical_sigma2_max / mare.critical_sigma2_max == pytest.approx(3.29, abs=0.01)
    with pytest.raises(rc.ScenarioError) as e:
        s.replace({"protocol.gain": "best"})
    assert e.value.field == "protocol.gain"
    t = rc.sweep(rc.Scenario.from_file(str(EXAMPLES / "sweeps" / "design-variance.toml")))
    assert list(t["protocol.gain"][:2]) == ["mare", "exact-optimal"]
    assert t["critical_sigma2_max"][1] == pytest.approx(best.critical_sigma2_max, rel=1e-9)

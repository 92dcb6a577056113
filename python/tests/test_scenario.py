"""Scenarios from TOML, files, dicts; replace; errors naming the field."""

import numpy as np
import pytest

import robust_consensus as rc
from conftest import EXAMPLES

PAPER = rc.Scenario.paper()


def test_constructors_agree():
    a = rc.Scenario.from_toml(PAPER.to_toml())
    b = rc.Scenario.from_file(str(EXAMPLES / "paper.toml"))
    c = rc.Scenario.from_dict(PAPER.to_dict())
    for s in (a, b, c):
        assert (s.agents, s.states, s.inputs) == (6, 2, 1)
        assert rc.exact(s).rho == rc.exact(PAPER).rho


def test_from_dict_takes_arrays():
    d = PAPER.to_dict()
    d["agent"]["A"] = np.array([[1.0, 1.0], [0.0, 1.0]])
    d["simulation"]["x0"] = np.zeros((6, 2))
    d["channel"]["variance"] = np.float64(1.5)
    d["graph"]["agents"] = np.int64(6)
    s = rc.Scenario.from_dict(d)
    assert rc.exact(s).rho == rc.exact(PAPER).rho


def test_replace_uses_the_sweep_paths():
    s = PAPER.replace({"channel.variance": 2.0, "agent.A[1][2]": 0.5, "protocol.alpha": 0.2})
    d = s.to_dict()
    assert d["channel"]["variance"] == 2.0
    assert d["agent"]["A"][0][1] == 0.5
    assert d["protocol"]["alpha"] == 0.2
    # the original is unchanged
    assert PAPER.to_dict()["channel"]["variance"] == 1.5


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"channel.variance": -1.0}, "channel.variance"),
        ({"channel.varience": 1.0}, "channel.varience"),
        ({"agent.A[3][1]": 1.0}, "agent.A[3][1]"),
        ({"agent.A[0][1]": 1.0}, "agent.A[0][1]"),
        ({"graph.agents": 1.5}, "graph.agents"),
    ],
)
def test_replace_errors_name_the_field(changes, field):
    with pytest.raises(rc.ScenarioError) as e:
        PAPER.replace(changes)
    assert e.value.field == field, str(e.value)
    assert isinstance(e.value, ValueError)


def test_toml_errors():
    with pytest.raises(rc.ScenarioError) as e:
        rc.Scenario.from_toml(PAPER.to_toml().replace("variance = 1.5", "variance = nan"))
    assert e.value.field == "channel.variance" and e.value.line is not None
    with pytest.raises(rc.ScenarioError) as e:
        rc.Scenario.from_toml("[agent\nA = 1")
    assert e.value.field is None
    with pytest.raises(rc.ScenarioError) as e:
        rc.Scenario.from_toml(PAPER.to_toml().replace("[channel]", "[channel]\nvarianse = 1.0"))
    assert "varianse" in str(e.value)
    with pytest.raises(rc.ScenarioError):
        rc.Scenario.from_file("/nonexistent/scenario.toml")


def test_dict_errors():
    d = PAPER.to_dict()
    d["agent"]["A"] = [[1.0, 1.0], [0.0]]
    with pytest.raises(rc.ScenarioError) as e:
        rc.Scenario.from_dict(d)
    assert e.value.field.startswith("agent.A")
    # No line numbers of the TOML written from the dict.
    assert e.value.line is None and "line" not in str(e.value)
    d = PAPER.to_dict()
    d["agent"]["A"] = [[1.0, None], [0.0, 1.0]]
    with pytest.raises(rc.ArgumentError) as e:
        rc.Scenario.from_dict(d)
    assert e.value.argument == "agent.A[1][2]"
    with pytest.raises(rc.ArgumentError):
        rc.Scenario.from_dict([1, 2])


def test_delta_beyond_the_limit_names_the_field():
    d = PAPER.to_dict()
    d["agent"]["A"] = [[2.0, 1.0], [0.0, 1.0]]
    d["protocol"]["delta"] = 0.6  # 1/M(A) = 0.5: refused when the scenario is read
    with pytest.raises(rc.ScenarioError) as e:
        rc.Scenario.from_dict(d)
    assert e.value.field == "protocol.delta"


def test_scenario_argument_is_checked():
    with pytest.raises(rc.ArgumentError) as e:
        rc.analyze(42)
    assert e.value.argument == "scenario"
    # a path works too
    assert rc.exact(str(EXAMPLES / "paper.toml")).rho == rc.exact(PAPER).rho

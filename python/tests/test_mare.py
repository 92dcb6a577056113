"""The MARE from Python: the paper's P and K, SciPy's DARE on the DAREX
benchmark cases, and `rcons riccati --json`."""

import json

import numpy as np
import pytest
import scipy.linalg

import robust_consensus as rc
from conftest import EXAMPLES, ROOT

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.0], [1.0]])
Q = 3.0 * np.eye(2)


def test_paper_values():
    # Section 6: P = 10³·[0.0319 0.1521; 0.1521 1.4643], K = −[0.1038 1.1038]
    # with δ̆ = 0.9 (NOTES.md erratum 1), printed to four digits.
    P, K = rc.mare(A, B, Q, delta=0.9)
    np.testing.assert_allclose(P, 1e3 * np.array([[0.0319, 0.1521], [0.1521, 1.4643]]), atol=0.06)
    np.testing.assert_allclose(K, -np.array([[0.1038, 1.1038]]), atol=5e-5)
    res = rc.mare(A, B, Q, delta=0.9)
    assert res.gamma == pytest.approx(0.19)
    assert res.residual < 1e-12 and res.iterations > 0
    assert len(res) == 2 and res[0] is res.P


def test_lists_and_arrays_agree():
    a = rc.mare([[1, 1], [0, 1]], [[0], [1]], [[3, 0], [0, 3]], delta=0.9)
    b = rc.mare(A, B, Q, gamma=1 - 0.81)
    np.testing.assert_array_equal(a.P, b.P)
    np.testing.assert_array_equal(a.K, b.K)


def _darex():
    return json.loads((ROOT / "crates/robust-consensus/tests/data/darex.json").read_text())["cases"]


@pytest.mark.parametrize("case", _darex(), ids=lambda c: c["name"])
def test_darex_against_scipy(case):
    a, b, q, r = (np.array(case[k], dtype=float) for k in "ABQR")
    P, K = rc.mare(a, b, q, R=r)  # γ = 1: the DARE
    # The residual of the DARE, as DAREX asks.
    g = b.T @ P @ b + r
    res = a.T @ P @ a - P + q - a.T @ P @ b @ np.linalg.solve(g, b.T @ P @ a)
    assert np.abs(res).max() <= case["residual_tolerance"]
    X = scipy.linalg.solve_discrete_are(a, b, q, r)
    # SciPy's QZ solution is itself only as accurate as the conditioning
    # allows: compare relative to the solution's size.
    scale = max(1.0, np.linalg.norm(X))
    assert np.linalg.norm(P - X) <= 1e-6 * scale, np.linalg.norm(P - X) / scale
    np.testing.assert_allclose(K, -np.linalg.solve(g, b.T @ P @ a), rtol=1e-9, atol=1e-12)


def test_against_rcons_riccati(rcons_json):
    cli = rcons_json("riccati", EXAMPLES / "riccati/paper-mare.toml", "--json")
    res = rc.mare(A, B, Q, delta=0.9)
    np.testing.assert_array_equal(res.P, np.array(cli["P"]))
    np.testing.assert_array_equal(res.K, np.array(cli["K"]))
    assert res.residual == cli["residual"] and res.iterations == cli["iterations"]
    assert res.gamma == cli["gamma"]


def test_riccati_errors():
    with pytest.raises(rc.NotStabilizable) as e:
        rc.mare([[2.0, 0.0], [0.0, 1.0]], B, np.eye(2))
    assert e.value.eigenvalue == pytest.approx(2.0) and isinstance(e.value.eigenvalue, complex)
    assert isinstance(e.value, rc.RiccatiError)
    with pytest.raises(rc.DeltaTooLarge) as e:
        rc.mare([[2.0, 1.0], [0.0, 1.0]], B, np.eye(2), delta=0.6)  # 1/M(A) = 0.5
    assert e.value.delta == pytest.approx(0.6) and e.value.limit == pytest.approx(0.5)


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(A=[[1, 2], [3]]), "A"),  # ragged
        (dict(A=np.zeros((2, 2, 2))), "A"),  # 3-D
        (dict(A=[[1.0, np.nan], [0, 1]]), "A"),  # NaN
        (dict(A=np.ones((2, 3))), "A"),  # not square
        (dict(A=np.array([[1, 1], [0, 1]], dtype=complex)), "A"),  # dtype
        (dict(A=[["a", "b"], ["c", "d"]]), "A"),  # strings
        (dict(B=[0.0, 1.0]), "B"),  # 1-D
        (dict(B=[[0.0], [1.0], [2.0]]), "B"),  # wrong rows
        (dict(Q=np.eye(3)), "Q"),
        (dict(R=np.eye(2)), "R"),
        (dict(Q=[[1.0, 2.0], [0.0, 1.0]]), "Q"),  # not symmetric
        (dict(delta=1.5), "delta"),
        (dict(gamma=0.0), "gamma"),
        (dict(delta=0.5, gamma=0.5), "delta"),
        (dict(delta="0.5"), "delta"),
    ],
)
def test_bad_arguments_are_named(kwargs, argument):
    args = dict(A=A, B=B, Q=Q)
    extra = {k: v for k, v in kwargs.items() if k not in args}
    args.update({k: v for k, v in kwargs.items() if k in args})
    with pytest.raises(rc.ArgumentError) as e:
        rc.mare(args["A"], args["B"], args["Q"], **extra)
    assert e.value.argument == argument
    assert isinstance(e.value, ValueError)
    assert argument in str(e.value)


def test_wrong_dtype_is_a_type_error():
    with pytest.raises(TypeError):
        rc.mare(np.array([[1, 1], [0, 1]], dtype=complex), B, Q)

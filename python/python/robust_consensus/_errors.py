"""Exceptions of robust_consensus, carrying the data of the Rust errors.

Every class derives from :class:`RobustConsensusError`; the ones about
input also derive from :class:`ValueError` (or :class:`TypeError` for a
wrong dtype), so ``except ValueError`` catches bad input as it would in
NumPy or python-control.
"""

from __future__ import annotations

from typing import Any, Optional

__all__ = [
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


class RobustConsensusError(Exception):
    """Base class of the package's errors."""

    def __init__(self, message: str, **data: Any) -> None:
        super().__init__(message)
        self.message = message
        for key, value in data.items():
            setattr(self, key, value)


class ArgumentError(RobustConsensusError, ValueError):
    """A bad argument of a function: ``.argument`` names it (``"A"``,
    ``"x0"``, ``"runs"``, …)."""

    argument: str

    def __init__(self, message: str, argument: str = "", **data: Any) -> None:
        super().__init__(message, argument=argument, **data)


class ArgumentTypeError(ArgumentError, TypeError):
    """An argument of the wrong type or dtype (complex, strings, objects)."""


class ScenarioError(RobustConsensusError, ValueError):
    """An invalid scenario: ``.field`` is the dotted name of the field
    (``"channel.variance"``, ``"graph.edges[3]"``; None for a TOML syntax
    error) and ``.line`` its line in the TOML text (or None)."""

    field: Optional[str]
    line: Optional[int]

    def __init__(self, message: str, field: Optional[str] = None, line: Optional[int] = None, **data: Any) -> None:
        super().__init__(message, field=field, line=line, **data)


class RiccatiError(RobustConsensusError, ValueError):
    """The modified algebraic Riccati equation has no stabilising solution."""


class NotStabilizable(RiccatiError):
    """``(A, B)`` is not stabilizable: ``.eigenvalue`` (complex) is a mode
    with ``|λ| ≥ 1`` that ``B`` does not reach, ``.modulus`` its modulus."""

    eigenvalue: complex
    modulus: float


class DeltaTooLarge(RiccatiError):
    """``δ̆ ≥ 1/M(A)`` for single-input ``B``: ``.delta`` is δ̆ and ``.limit``
    is ``1/M(A)`` (the paper's Lemma 2)."""

    delta: float
    limit: float


class NoConvergence(RiccatiError):
    """The MARE iteration did not converge: ``.iterations`` and the last
    relative ``.residual``."""

    iterations: int
    residual: float


class NotCovered(RobustConsensusError):
    """The exact analysis does not cover the scenario (e.g. Gilbert–Elliott
    channels, which are not white)."""

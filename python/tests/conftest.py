"""Shared fixtures: the repository root, the rcons binary (built by
`cargo test --workspace --release` or `cargo build --release`), and a
runner that returns its stdout."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _rcons_path() -> pathlib.Path:
    env = os.environ.get("RCONS")
    if env:
        return pathlib.Path(env)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    path = target / "release" / "rcons"
    if not path.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "rcons"], cwd=ROOT, check=True)
    return path


@pytest.fixture(scope="session")
def rcons():
    path = _rcons_path()

    def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run([str(path), *map(str, args)], cwd=ROOT, capture_output=True, text=True, check=check)

    return run


@pytest.fixture(scope="session")
def rcons_json(rcons):
    def run(*args: str):
        return json.loads(rcons(*args).stdout)

    return run


def plain(x):
    """JSON-like values with arrays back as lists and timing fields
    (``seconds``) dropped, to compare Python results with the CLI's JSON."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, list):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x

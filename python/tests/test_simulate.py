"""`simulate` from Python: the CLI's numbers for the same seed, bit for
bit; thread counts; progress; the GIL released; Ctrl-C."""

import csv
import os
import signal
import threading
import time

import numpy as np
import pytest

import robust_consensus as rc
from conftest import EXAMPLES


def _csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    cols = {h: np.array([float(r[i]) if r[i] != "" else np.nan for r in body]) for i, h in enumerate(header)}
    return cols


def _same(a, b):
    # Bit for bit, NaN where the CLI leaves a cell empty.
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True), np.nanmax(np.abs(a - b))


CASES = [
    # (file, runs, steps, seed, save_runs): the lane kernel (aggregated
    # Gaussian), dropout, multi-input agents, leader-follower with the
    # scalar fallback kernel (Gilbert–Elliott is not), input channels.
    ("paper.toml", 100, 30, 7, 3),
    ("bench-ring-dropout.toml", 16, 20, 3, 0),
    ("bench-drones.toml", 9, 10, 5, 0),
    ("leader-follower.toml", 40, 25, 11, 2),
    ("input-channels.toml", 30, 25, 2, 0),
]


@pytest.mark.parametrize("name, runs, steps, seed, save", CASES, ids=[c[0] for c in CASES])
def test_simulate_equals_the_cli(name, runs, steps, seed, save, rcons, tmp_path):
    path = EXAMPLES / name
    out = tmp_path / "out"
    args = ["simulate", path, "--runs", runs, "--steps", steps, "--seed", seed, "--out", out, "--quiet"]
    if save:
        args += ["--save-runs", save]
    rcons(*args)
    sim = rc.simulate(rc.Scenario.from_file(str(path)), runs=runs, steps=steps, seed=seed, save_runs=save)
    ms = _csv(out / "mean_square.csv")
    _same(sim.mean_square, ms["mean_square"])
    _same(sim.std_error, ms["std_error"])
    _same(sim.interval[:, 0], ms["interval_low"])
    _same(sim.interval[:, 1], ms["interval_high"])
    _same(sim.alive, ms["runs"])
    if "exact" in ms:
        _same(sim.exact, ms["exact"])
    else:
        assert sim.exact is None
    rel = _csv(out / "mean_relative.csv")
    s = rc.Scenario.from_file(str(path))
    n_rec = len(sim.relative_steps)
    assert sim.mean_relative.shape == (n_rec, s.agents, s.states)
    _same(sim.mean_relative.reshape(-1), rel["mean"])
    _same(np.repeat(sim.relative_steps, s.agents * s.states), rel["step"])
    if save:
        r = _csv(out / "runs.csv")
        assert sim.runs.shape == (save, steps + 1, s.agents, s.states)
        idx = (r["run"].astype(int), r["step"].astype(int), r["agent"].astype(int) - 1, r["component"].astype(int) - 1)
        _same(sim.runs[idx], r["value"])
    else:
        assert sim.runs is None


def test_same_bits_for_any_thread_count():
    s = rc.Scenario.from_file(str(EXAMPLES / "bench-ring.toml"))
    a = rc.simulate(s, runs=16, steps=30, seed=4, threads=1)
    b = rc.simulate(s, runs=16, steps=30, seed=4, threads=2)
    assert np.array_equal(a.mean_square, b.mean_square)
    assert np.array_equal(a.mean_relative, b.mean_relative)


def test_paper_simulation_follows_the_exact_line():
    sim = rc.simulate(rc.Scenario.paper(), runs=400, seed=1)
    assert sim.mean_square.shape == (51,) and sim.interval.shape == (51, 2)
    assert sim.mean_relative.shape == (51, 6, 2)
    assert sim.mean_square[0] == pytest.approx(sim.exact[0], rel=1e-12)
    # ‖ξ(k)‖² is heavy-tailed under multiplicative noise: 400 runs follow
    # the exact D(k) to a few per cent over the first steps and
    # underestimate it later (the typical run decays faster than the mean).
    ratio = sim.mean_square / sim.exact
    assert np.all(np.abs(ratio[:10] - 1) < 0.05), ratio[:10]
    assert sim.info["runs"] == 400 and sim.info["seed"] == 1


def test_progress_reports_runs():
    seen = []
    rc.simulate(rc.Scenario.paper(), runs=64, steps=20, seed=1, progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1] == (64, 64)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        (dict(runs=0), "runs"),
        (dict(steps=-3), "steps"),
        (dict(threads=0), "threads"),
        (dict(runs=2.5), "runs"),
        (dict(seed=-1), "seed"),
        (dict(seed="1"), "seed"),
        (dict(save_runs=-1), "save_runs"),
        (dict(progress=3), "progress"),
        (dict(runs=10**10), "runs"),
    ],
)
def test_bad_arguments(kwargs, argument):
    with pytest.raises(rc.ArgumentError) as e:
        rc.simulate(rc.Scenario.paper(), **kwargs)
    assert e.value.argument == argument


def _long():
    # 10 000 agents × 4000 runs × 1000 steps: minutes of work.
    return rc.Scenario.from_file(str(EXAMPLES / "bench-ring.toml"))


def test_other_threads_run_during_simulate():
    count = [0]
    running = threading.Event()
    stop = threading.Event()

    def spin():
        running.set()
        while not stop.is_set():
            count[0] += 1

    t = threading.Thread(target=spin)
    t.start()
    running.wait()
    before = count[0]
    rc.simulate(_long(), runs=16, steps=300, seed=1, threads=1)
    during = count[0] - before
    stop.set()
    t.join()
    # With the GIL held for the whole call the spinning thread would not
    # have advanced at all (beyond the switch interval around the call).
    assert during > 100_000, during


def test_keyboard_interrupt_stops_a_long_simulation():
    # A process started in the background by a non-interactive shell (as CI
    # may be) inherits SIGINT ignored, and Python then leaves it ignored:
    # install Python's own handler, as an interactive session has it.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            rc.simulate(_long(), runs=4000, steps=1000, seed=1)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    elapsed = time.monotonic() - start
    print(f"KeyboardInterrupt {elapsed - 1.0:.3f} s after SIGINT")
    # Not a timing target: the run itself would take minutes.
    assert elapsed < 30
    # The stopped workers are gone: a new call runs normally.
    sim = rc.simulate(rc.Scenario.paper(), runs=8, steps=5, seed=1)
    assert sim.mean_square.shape == (6,)


def test_a_switching_network_is_simulated_with_its_mode_occupancy(tmp_path):
    text = (
        "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n"
        "[graph]\ntopology = \"undirected\"\nagents = 4\nfamily = \"cycle\"\n"
        "[channel]\nvariance = 0.2\n[protocol]\nalpha = 0.3\ngain = [[-0.4, -1.1]]\n"
        "[simulation]\nruns = 200\nsteps = 20\nseed = 3\n"
        "[markov]\ntransition = [[0.7, 0.3], [0.4, 0.6]]\ninitial = [1.0, 0.0]\n"
        "[[markov.mode]]\nname = \"a\"\n[[markov.mode]]\nname = \"b\"\n"
        "[markov.mode.channel]\nvariance = 0.5\n"
    )
    s = rc.Scenario.from_toml(text)
    r = rc.simulate(s)
    assert r.mode_occupancy.shape == (21, 2)
    assert r.mode_occupancy[0].tolist() == [1.0, 0.0]
    assert r.exact is not None
    plain = rc.simulate(rc.Scenario.paper(), runs=8, steps=5)
    assert plain.mode_occupancy is None

"""The paper's Section 6 example from Python, notebook style: the MARE
design, the exact analysis, a loop over channel variances, and the Monte
Carlo D(k) plotted with the exact line (docs/python-paper.png).

    python examples/python/paper.py [--out docs/python-paper.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import robust_consensus as rc

parser = argparse.ArgumentParser()
parser.add_argument("--out", default="docs/python-paper.png")
out = parser.parse_args().out

# The MARE with δ̆ = 0.9 (NOTES.md erratum 1): P and K as printed.
A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.0], [1.0]])
P, K = rc.mare(A, B, 3 * np.eye(2), delta=0.9)
print("P =", np.round(P, 2).tolist(), " K =", np.round(K, 4).tolist())

# The scenario: six double integrators on a cycle, σ² = 1.5 per link.
s = rc.Scenario.paper()
a = rc.analyze(s, best_alpha=False)
print("theorem", a["sufficient"]["theorem"], "certifies σ²_max up to", a["sufficient"]["certified_sigma2_max"])

e = rc.exact(s)
print(f"exact: ρ = {e.rho:.6f} in {e.rho_bracket}, s* = {e.critical_scale:.4f}, tolerated σ²_max = {e.critical_sigma2_max:.4f}")

# An exact-analysis loop over the link variance.
for v in (0.5, 1.5, 2.0, 2.4, 2.5):
    r = rc.exact(s.replace({"channel.variance": v}))
    print(f"  variance {v:3}: ρ = {r.rho:.6f}  mean-square stable: {r.stable}")

# Monte Carlo, 1000 runs from the paper's initial states.
sim = rc.simulate(s, runs=1000, seed=1)
assert sim.exact is not None  # N·n = 12: the exact D(k) is computed
k = sim.steps
fig, ax = plt.subplots(figsize=(6.4, 4.0))
ax.fill_between(k, sim.interval[:, 0], sim.interval[:, 1], alpha=0.3, label="95 % interval (batch means)")
ax.semilogy(k, sim.mean_square, label="Monte Carlo D(k), 1000 runs")
ax.semilogy(k, sim.exact, "k--", label="exact D(k)")
ax.set_xlabel("step k")
ax.set_ylabel("mean-square disagreement D(k)")
ax.set_title("Paper example: six double integrators, σ² = 1.5 per link")
ax.legend()
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"D(50): Monte Carlo {sim.mean_square[-1]:.4g}, exact {sim.exact[-1]:.4g}; wrote {out}")

"""A constrained engineering design: the welded beam (Deb), cost against deflection.

Four variables (weld thickness h and length l, bar height t and thickness b, in inches), two
objectives (fabrication cost, end deflection), four constraints (shear stress, bending
stress, h <= b, buckling load), each normalised so that g <= 0 is feasible. Saves a picture
of the front (front.png) next to the result folder's files.

    python examples/welded_beam.py [OUT]     # default results/examples/welded_beam

ARCHIPEL_EXAMPLE_GENERATIONS sets the number of generations (default 300).
"""

import os
import sys
from pathlib import Path

import numpy as np

import archipel

P, L, TAU_MAX, SIGMA_MAX = 6000.0, 14.0, 13600.0, 30000.0


class WeldedBeam:
    """The welded beam in the user protocol, vectorised over a population."""

    name = "welded_beam"
    n_var, n_obj, n_constr = 4, 2, 4
    xl = np.array([0.125, 0.1, 0.1, 0.125])
    xu = np.array([5.0, 10.0, 10.0, 5.0])
    variable_names = ("h", "l", "t", "b")
    objective_names = ("cost", "deflection")
    constraint_names = ("shear", "bending", "h_le_b", "buckling")
    hv_ideal, hv_reference = (0.0, 0.0), (50.0, 0.02)  # cost in $, deflection in inches

    def evaluate(self, X):
        h, weld, t, b = X.T
        cost = 1.10471 * h**2 * weld + 0.04811 * t * b * (14.0 + weld)
        deflection = 2.1952 / (b * t**3)
        R = np.sqrt(0.25 * (weld**2 + (h + t) ** 2))
        J = 2 * np.sqrt(0.5) * h * weld * (weld**2 / 12 + 0.25 * (h + t) ** 2)
        tau1 = P / (np.sqrt(2) * h * weld)
        tau2 = P * (L + weld / 2) * R / J
        tau = np.sqrt(tau1**2 + tau2**2 + tau1 * tau2 * weld / R)
        sigma = 6 * P * L / (b * t**2)
        buckling = 64746.022 * (1 - 0.0282346 * t) * t * b**3
        G = np.stack(
            [
                tau / TAU_MAX - 1,
                sigma / SIGMA_MAX - 1,
                (h - b) / (5 - 0.125),
                1 - buckling / P,
            ],
            axis=1,
        )
        return np.stack([cost, deflection], axis=1), G


def plot_front(result, path):
    """The feasible front, cost against deflection, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    F = result.F[result.feasible]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.scatter(F[:, 0], F[:, 1], s=12)
    ax.set(xlabel="cost ($)", ylabel="deflection (in)", yscale="log", title="welded beam front")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    generations = int(os.environ.get("ARCHIPEL_EXAMPLE_GENERATIONS", 300))
    result = archipel.solve(WeldedBeam(), population=100, generations=generations, seed=4)
    print(result)
    cheap = result.best("cost")
    print(
        f"cheapest feasible design: ${cheap.f[0]:.3f}, deflection {cheap.f[1]:.5f} in, "
        f"h, l, t, b = {np.round(cheap.x, 4)}"
    )
    out = result.save(sys.argv[1] if len(sys.argv) > 1 else "results/examples/welded_beam")
    plot_front(result, Path(out) / "front.png")
    print("results and front.png in", out)

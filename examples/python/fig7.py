#!/usr/bin/env python3
"""Fig. 7 of Murao, Kawai and Fujita (2011) from Python: the actual control error e(g_d⁻¹ g_ho)
of the paper's simulation (paper-sim, 3 s), receding horizon control at the paper's settings
(T = 0.02 s, N = 20, ρ = 1, solid) against the passivity-based law (dashed).

    python examples/python/fig7.py [OUT.png]      # default: fig7.png

Needs the pvfc package (see the README's "Python" section) and matplotlib. The two runs go in
two threads (pvfc releases the GIL while it simulates).
"""

import sys
from concurrent.futures import ThreadPoolExecutor

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import pvfc

COMPONENTS = ["px", "py", "pz", "rx", "ry", "rz"]
LABELS = ["p_x [m]", "p_y [m]", "p_z [m]", "ξθ_x [rad]", "ξθ_y [rad]", "ξθ_z [rad]"]


def main(out: str = "fig7.png") -> None:
    scenario = pvfc.Scenario.load("paper-sim")
    with ThreadPoolExecutor(max_workers=2) as pool:
        rhc, passivity = pool.map(
            lambda controller: pvfc.simulate(scenario, controller=controller), ["rhc", "passivity"]
        )
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for ax, component, label in zip(axes.flat, COMPONENTS, LABELS):
        for run, style, name in [(rhc, "-", "receding horizon"), (passivity, "--", "passivity law")]:
            ax.plot(run.trajectory["t"], run.trajectory[f"er_{component}"], style, label=name)
        ax.set_ylabel(f"e_r: {label}")
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend()
    fig.suptitle(
        "Fig. 7: actual control error, receding horizon (T = 0.02 s, N = 20, ρ = 1) vs passivity law\n"
        f"J_I = {rhc.integral_cost:.4f} (receding horizon), {passivity.integral_cost:.4f} (passivity)"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}: J_I = {rhc.integral_cost:.6f} (rhc), {passivity.integral_cost:.6f} (passivity)")


if __name__ == "__main__":
    main(*sys.argv[1:2])

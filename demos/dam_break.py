# ---
# jupyter:
#   jupytext:
#     formats: py:percent
# ---

# %% [markdown]
# # Dam break (Martin & Moyce 1952)
#
# **What it shows.** A water column of width a and height 2a, held against the left wall of a
# tank filled with air, collapses under gravity; the water front runs along the bottom and the
# column height at the wall drops. The front position Z = x_front / a against
# T = t sqrt(2 g / a) and the height H = h / (2a) against tau = t sqrt(g / a) are the classic
# non-dimensional curves (Martin & Moyce's measurements; Koshizuka & Oka's computations).
#
# **Equations.** Equations (1)–(3) of docs/model.md with phi = 1 (no grains): water (a = 1) and air
# (a = 0), density ratio about 830, viscosity ratio about 55, free-slip tank walls.
#
# **The scene** (``coupling.scenes.dam_break``): a gmsh rectangle of the tank, a sharp (one-cell)
# initial interface, the adaptive step from the CFL target; the front and wall height are read
# from the a = 0.5 crossings after every step.

# %%
from coupling.cli import demo_main
from coupling.scenes.dam_break import (
    MARTIN_MOYCE_FRONT,
    MARTIN_MOYCE_HEIGHT,
    Case,
    build_scene,
    simulate,
)

# %% [markdown]
# ## The curves
# The front Z against T and the height H against tau, to lay over Martin & Moyce's data.


# %%
def plot_curves(run, front, height):
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    f, hh = np.asarray(front), np.asarray(height)
    left.plot(f[:, 0], f[:, 1], label="sparge")
    left.plot(*np.array(MARTIN_MOYCE_FRONT).T, "o", label="Martin & Moyce, Table 2")
    left.legend()
    left.set_xlabel("T = t sqrt(2g/a)")
    left.set_ylabel("Z = front / a")
    right.plot(hh[:, 0], hh[:, 1])
    right.plot(*np.array(MARTIN_MOYCE_HEIGHT).T, "o")
    right.set_xlabel("tau = t sqrt(g/a)")
    right.set_ylabel("H = height / 2a")
    run.save_png("front_and_height", fig)


# %% [markdown]
# ## The check
# The water volume is conserved (drift below 1e-10). Against Martin & Moyce (1952) from T = 1
# on, the full run (16 cells per a, to tau = 3) has the wall height within 2.2 % (mean) of their
# Table 6 and the front 10.1 % ahead of their Table 2, a lead that fits a delay of their clock
# of 0.21 in T (docs/verification.md, "Dam break against Martin & Moyce").


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_curves(run, summary["front"], summary["column_height"])
    drift = summary["water_drift"]
    T, Z = summary["front"][-1]
    verdict = "holds" if drift < 1e-10 else "FAILS"
    if run.comm.rank == 0:
        print(f"check: water volume drift {drift:.1e}: {verdict}; front Z = {Z:.3f} at T = {T:.3f}")
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

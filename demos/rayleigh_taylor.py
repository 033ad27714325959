# ---
# jupyter:
#   jupytext:
#     formats: py:percent
# ---

# %% [markdown]
# # Rayleigh–Taylor instability (Tryggvason 1988)
#
# **What it shows.** A heavy fluid above a light one, separated by a slightly perturbed
# interface, in a box of width d and height 4d: the heavy fluid falls as a *spike* in the
# middle, the light fluid rises as *bubbles* along the free-slip side walls. It exercises the
# two-fluid solver of `fluid/` at a density ratio of 3 and Re = 1000, and checks the
# conservation of the heavy phase and the boundedness of the concentration a.
#
# **Equations.** Equations (1)–(3) of docs/model.md with phi = 1, no grains:
# d(a)/dt + div(a v) = 0, div v = 0, d(rho v)/dt + div(rho v v) = -grad p + div(2 mu d) + rho g,
# rho = 3 a + 1 (1 - a) (in units of the light density), mu such that
# Re = rho_heavy g^1/2 d^3/2 / mu = 1000, interface y = 2d + 0.1 d cos(2 pi x / d).
#
# **The scene** (``coupling.scenes.rayleigh_taylor``): a gmsh rectangle, the fluid section (two
# phases, free-slip sides, no-slip top and bottom), the CFL-limited step; ``simulate`` records the
# tip positions (a = 0.5, y from the bottom) after every step.

# %%
from coupling.cli import demo_main
from coupling.scenes.rayleigh_taylor import Case, build_scene, simulate

# %% [markdown]
# ## The tips
# The bubble and spike tips against time, in Tryggvason's units (t / sqrt(d/g), y / d).


# %%
def plot_tips(run, bubble, spike, case):
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(5, 4))
    for label, data in (("bubble tip", bubble), ("spike tip", spike)):
        data = np.asarray(data)
        ax.plot(data[:, 0] / case.time_unit, data[:, 1] / case.width, label=label)
    ax.set_xlabel("t / sqrt(d/g)")
    ax.set_ylabel("y / d")
    ax.legend()
    run.save_png("tips", fig)


# %% [markdown]
# ## The check
# The heavy phase's volume is conserved (drift below 1e-10) and the concentration stays
# within [-0.05, 1.05]. At 24 cells across and t = 2.5 sqrt(d/g) the bubble tip reaches
# y = 2.497 d and the spike tip 1.288 d, a in [-0.0163, 1.0167] (fluid/README.md).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_tips(run, summary["bubble_tip"], summary["spike_tip"], scene.case)
    drift, (lo, hi) = summary["heavy_phase_drift"], summary["a_extremes"]
    verdict = "holds" if drift < 1e-10 and lo > -0.05 and hi < 1.05 else "FAILS"
    if run.comm.rank == 0:
        print(f"check: heavy-phase drift {drift:.1e}, a in [{lo:.3f}, {hi:.3f}]: {verdict}; spike "
              f"tip at y = {summary['spike_tip'][-1][1] / scene.case.width:.3f} d")  # fmt: skip
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

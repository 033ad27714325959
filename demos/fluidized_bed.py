# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Incipient fluidisation of a bed of grains
#
# **What it shows.** A bed of grains deposited on a porous floor is crossed by a uniform upward
# flow whose superficial velocity U grows linearly in time, after the bed has settled in the
# liquid at rest. While the bed is fixed, the pressure
# drop across it grows with U (Ergun's law for a packed bed); when it reaches the bed's buoyant
# weight per unit area the grains are lifted: the pressure drop levels off and the bed expands.
# That velocity is the minimum fluidisation velocity ``u_mf``.
#
# **Equations.** Pressure drop of the bed (the fluid's own hydrostatic part removed):
#
#     dP(U) = p(bottom) - p(top) - rho_f H (g + dU/dt),   weight = sum_p (rho_p - rho_f) V_p g / W,
#
# (W the width, per unit depth in 2D; the area in 3D) and ``u_mf`` is the first U where
# dP >= weight (interpolated). For comparison, ``u_mf_ergun`` solves Ergun's
# dP/L = 150 mu (1 - eps)^2 U / (eps^3 d^2) + 1.75 rho (1 - eps) U^2 / (eps^3 d) = weight / L
# with the bed's mean porosity eps (a 3D packed-bed law, indicative only for 2D disks).
#
# **The scene** (``coupling.scenes.fluidized_bed``): the bed is a dry gravity deposit; the
# inflow a ``velocity`` condition v_y = U_max min(max(t - T_s, 0) / T, 1) on the bottom, the top
# an outlet, the sides slip; for the first ``T_s`` (``settle_time``) the liquid is at rest while
# the immersed deposit settles.

# %%
import numpy as np

from coupling.cli import demo_main
from coupling.scenes.fluidized_bed import Case, build_scene, simulate

# %% [markdown]
# ## The pressure drop
# Along the ramp: the pressure drop against the superficial velocity, and the bed's buoyant
# weight.


# %%
def plot_pressure_drop(run, summary) -> None:
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    u, dp = np.array(summary["superficial_velocity"]), np.array(summary["pressure_drop"])
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(u * 1e3, dp, "o-", ms=3, label="bed pressure drop")
    ax.axhline(summary["bed_weight"], color="k", ls="--", label="buoyant bed weight")
    ax.set_xlabel("superficial velocity U (mm/s)")
    ax.set_ylabel("pressure drop (Pa)")
    ax.legend(loc="lower right")
    run.save_png("pressure_drop", fig)


# %% [markdown]
# ## The check
# Once fluidised, the bed's pressure drop is its buoyant weight: the highest drop along the
# ramp lies within 5 % of it (0.98-1.02 W over 10 quick deposits, docs/verification.md).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_pressure_drop(run, summary)
    ratio = max(summary["pressure_drop"]) / summary["bed_weight"]
    verdict = "within 5 %" if abs(ratio - 1) < 0.05 else "NOT within 5 %"
    print(f"check: highest pressure drop {ratio:.3f} of the bed's weight: {verdict}; "
          f"u_mf {summary['u_mf']:.3g} m/s (Ergun at the bed's porosity "
          f"{summary['u_mf_ergun']:.3g} m/s)")  # fmt: skip
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

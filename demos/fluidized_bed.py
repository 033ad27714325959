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
# (W the width, per unit depth in 2D; the area in 3D). The grains tell when they are lifted:
# the share of their buoyant weight the fluid carries (``carried_fraction``: the vertical force
# the fluid exerts on them, less the buoyancy of the liquid at rest, over the weight) grows in
# proportion to U while the contacts hold the bed and levels off at 1 once the fluid carries it.
# ``u_mf`` is the knee of that curve, where the fixed bed's line meets the plateau (fitted over
# all samples, ``coupling.fits.knee_fit``), reported with its standard error ``u_mf_std``;
# ``u_mf_pressure_drop`` is the same construction on dP / weight, the one an experiment without
# access to the grains would make. For comparison, ``u_mf_ergun`` solves Ergun's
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
# Along the ramp: the pressure drop against the superficial velocity, the bed's buoyant
# weight, the part of it the fluid carries by the grains' force balance, and u_mf.


# %%
def plot_pressure_drop(run, summary) -> None:
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    u, dp = np.array(summary["superficial_velocity"]), np.array(summary["pressure_drop"])
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(u * 1e3, dp, "o-", ms=3, label="bed pressure drop")
    weight = summary["bed_weight"]
    ax.axhline(weight, color="k", ls="--", label="buoyant bed weight")
    carried = weight * np.array(summary["carried_fraction"])
    ax.plot(u * 1e3, carried, ".", ms=3, color="C1", label="weight the fluid carries (grains)")
    ax.axvline(summary["u_mf"] * 1e3, color="C1", lw=0.8, label="u_mf (knee)")
    ax.set_xlabel("superficial velocity U (mm/s)")
    ax.set_ylabel("pressure drop (Pa)")
    ax.legend(loc="lower right")
    run.save_png("pressure_drop", fig)


# %% [markdown]
# ## The check
# Once fluidised, the fluid carries the bed's buoyant weight: the carried share over the last
# samples of the ramp lies within 2 % of 1 (0.985-1.014 over 10 quick deposits), and the
# highest pressure drop along the ramp within 5 % of the weight (0.975-1.036;
# docs/verification.md).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_pressure_drop(run, summary)
    ratio = max(summary["pressure_drop"]) / summary["bed_weight"]
    plateau = summary["carried_at_end"]
    holds = abs(ratio - 1) < 0.05 and abs(plateau - 1) < 0.02
    if run.comm.rank == 0:
        print(f"check: the fluid carries {plateau:.3f} of the bed's weight at the end, the highest "
              f"pressure drop is {ratio:.3f} of it: {'holds' if holds else 'FAILS'}; u_mf "
              f"{summary['u_mf']:.3g} +- {summary['u_mf_std']:.1g} m/s (by the pressure drop "
              f"{summary['u_mf_pressure_drop']:.3g}; Ergun at the bed's porosity "
              f"{summary['u_mf_ergun']:.3g})")  # fmt: skip
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

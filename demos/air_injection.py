# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Air injected into an immersed granular bed
#
# **What it shows.** Air is injected through an inlet at the bottom of a quasi-2D (Hele-Shaw)
# bed of polystyrene grains immersed in ethanol, as in Constant et al. (2021, section 3,
# Figures 1-2). At the default flow rate, 0.06 L/min, the air spreads through the bed from the
# inlet in a dome without moving the grains much (an eighth of a diameter on average) and
# leaves the bed surface above the inlet; at ten times the flow rate (``--set
# case.flow_rate=0.6``) the air lifts the grains above the inlet, a fluidised zone forms and
# grains are carried above the bed.
#
# **Equations.** The two fluids share one velocity; ``a`` is the ethanol fraction, ``1 - a`` the
# gas fraction (docs/model.md):
#
#     d(a phi)/dt + div(a v) = 0,   d(phi)/dt + div(v) = 0,
#     d(rho v)/dt + div(rho v v / phi) = -grad p + div(2 mu phi d) + phi rho g + f - K_w v,
#
# with the Hele-Shaw wall friction ``K_w = 12 mu / h^2`` (h the gap) and the grain force density
# ``f`` (Di Felice drag and pressure-gradient force). The inlet imposes the 3D flow rate ``Q``
# (L/min) divided by the gap. Gas volumes are 3D volumes of the cell (m^3), and they balance:
#
#     V_injected(t) = V_domain(t) - V_domain(0) + V_escaped(t),
#
# with ``V_injected``, ``V_escaped`` the gas fluxes through the inlet and the top integrated
# over the steps and ``V_domain`` the integral of ``(1 - a) phi``; its relative defect is
# ``gas_volume_balance_error``.
#
# **The scene** (``coupling.scenes.air_injection``): presets ``default`` (what ``make demo``
# runs: the paper's materials with grains twenty times larger, so that the liquid the gas
# displaces does not lift the bed), ``fine`` and ``paper`` (``--set case.preset=paper``: the
# paper's grains, hours to days). The measurements (``coupling.diagnostics``): the gas balance,
# the region the gas invades below the initial bed surface, the points where gas leaves the
# bed (runs of the gas fraction above 0.1 on a line two cells above it), the grains'
# displacement and the solver counts, after every step from the fluid's own integrals.

# %%
from coupling.cli import demo_main
from coupling.outputs import read_history
from coupling.scenes.air_injection import Case, build_scene, simulate

# %% [markdown]
# ## The gas volumes
# The run writes PNG snapshots of the gas fraction and the grains (``snapshot_*.png``,
# ``coupling.scenes.air_injection.snapshot``) and one row of measures per output step in
# ``history.csv``; the gas it holds and lets out, against what entered:


# %%
def plot_gas(run, history) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for key, label in (("gas_injected", "injected"), ("gas_in_domain", "in the cell"),
                       ("gas_escaped", "escaped through the top")):  # fmt: skip
        ax.plot(history["t"], history[key] * 1e6, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("gas volume (mL)")
    ax.legend(loc="upper left")
    run.save_png("gas_volumes", fig)


# %% [markdown]
# The region the gas invades below the initial bed surface (gas fraction above one half), its
# height above the floor and its width, against the injected volume: the quantities Varas,
# Vidal and Geminard (Phys. Rev. E 83, 2011) relate.


# %%
def plot_invaded(run, history) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for key, label in (("invaded_height", "height"), ("invaded_width", "width")):
        ax.plot(history["gas_injected"] * 1e6, history[key] * 1e3, label=label)
    ax.set_xlabel("injected gas volume (mL)")
    ax.set_ylabel("invaded region (mm)")
    ax.legend(loc="upper left")
    run.save_png("invaded_region", fig)


# %% [markdown]
# ## The check
# The gas balance closes: what entered is in the cell or has left through the top, to 5e-5 of
# the injected volume over the default 3 s run (3e-13 over the quick run's 20 steps, before
# any gas leaves; the outlet's upwinded flux is where the defect comes from).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    history = read_history(run.out / "history.csv") if run.comm.rank == 0 else {}
    if history:  # none when the run stopped at its first step
        plot_gas(run, history)
        plot_invaded(run, history)
    error = summary["gas_volume_balance_error"]
    verdict = "holds" if error < 1e-3 else "FAILS"
    if run.comm.rank == 0:
        print(
            f"check: gas volume balance error {error:.2e} (holds below 1e-3): {verdict}; "
            f"injected {summary['gas_injected']:.3e} m^3, escaped "
            f"{summary['gas_escaped']:.3e} m^3, mean grain displacement "
            f"{summary['mean_displacement_over_diameter']:.3f} d"
        )
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

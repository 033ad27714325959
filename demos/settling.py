# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Grains settling in a closed box of liquid
#
# **What it shows.** One grain (``--set case.count=1``, the default) released at rest in a
# closed box of liquid accelerates until the fluid force balances its buoyant weight and then
# settles at its terminal velocity. With ``--set case.count=N`` the grains form a suspension at
# the solid fraction ``case.solid_fraction`` that fills the box from the floor up (to the
# height N grains need, at most 0.9 of the box) and settles together, slower than one grain
# alone: hindered settling. In a closed box the liquid the grains displace flows up through
# them, so the slip is v / phi, and the grains feel the suspension's pressure gradient; the
# bulk then settles at ``coupling.closed_forms.hindered_settling_velocity``, phi^2 v_t with
# ``stokes`` and about phi^(chi + 1) v_t with ``di_felice`` (Richardson–Zaki's form). The
# summary gives the bulk's velocity (the grains in the band 0.3-0.6 of the suspension's
# height, away from the sediment and from the clear-liquid front), the closed form, and the
# exponents n of v / v_t = phi^n fitted to each. Run long enough, the front reaches the bulk:
# ``case.duration`` of a few 0.1 s keeps the measurement in the uniform suspension.
#
# **Equations.** A grain of diameter d and volume V_p receives the drag of the selected law
# (``coupling.drag``; Di Felice by default) and the generalised buoyancy -V_p grad p:
#
#     m dv/dt = m g - V_p grad p + c(|w|) w,     w = u(x_p) - v,
#
# and in a fluid at rest grad p = rho_f g, so the terminal velocity v_t solves
# c(v_t) v_t = (rho_p - rho_f) V_p g with the law's own c (``coupling.closed_forms``). The
# fluid receives the opposite force and is dragged along by the grain; the drag takes the
# fluid velocity without the grain's own disturbance (``case.undisturbed_velocity``, on:
# ``coupling.self_disturbance``), so that ``terminal_velocity``, in the box's frame, is the
# law's (+0.1 % at the defaults: 2D, cells of 25 diameters, 3 s; without it +29 %, the
# grain falling at the law's slip relative to the fluid it drags along, ``terminal_slip``).
# The box is 16 cells wide for one grain: the liquid its wake carries down returns through a
# closed box and slows it, by 12 % in a box 4 cells wide.
#
# **The scene** (``coupling.scenes.settling``): ``build_scene`` derives the box, the mesh and
# the sections from the case; ``simulate`` places the grains, runs them and measures the
# velocities over the last 30 % of the run (``steady_spread`` says how steady).

# %%
from coupling.cli import demo_main
from coupling.outputs import read_history
from coupling.scenes.settling import Case, build_scene, simulate

# %% [markdown]
# ## The settling velocity
# The grains' mean settling velocity over time (``history.csv``, ``grain_mean_vy``), against
# the drag law's terminal velocity of one isolated grain.


# %%
def plot_velocity(run, v_t: float) -> None:
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    history = read_history(run.out / "history.csv")
    if not history:  # the run stopped at its first step
        return
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(history["t"], -history["grain_mean_vy"], label="mean grain settling velocity")
    ax.axhline(v_t, color="k", ls="--", label="drag law, one isolated grain")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("-v_y (m/s)")
    ax.legend(loc="lower right")
    run.save_png("settling_velocity", fig)


# %% [markdown]
# ## The check
# One grain settles at its drag law's terminal velocity in the box's frame (within 2 % from
# cells of 10 diameters in 2D, 5 in 3D: docs/verification.md); a suspension's bulk at the
# closed form of hindered settling (within 1.2 %, free-slip side walls; this box's no-slip walls
# slow a narrow suspension).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_velocity(run, summary["drag_law_terminal_velocity"])
    if scene.case.count == 1:
        error, reference = summary["relative_error"], "the drag law's terminal velocity"
    else:
        error = summary.get("bulk_relative_error", float("nan"))
        reference = "the closed form of hindered settling"
    verdict = "within 2 %" if abs(error) < 0.02 else "NOT within 2 % (a short or quick run?)"
    if run.comm.rank == 0:
        print(f"check: settling velocity {summary['settling_velocity']:.4e} m/s, {error:+.2%} off "
              f"{reference}: {verdict}")  # fmt: skip
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo, description=__doc__)

# ---
# jupytext:
#   formats: py:percent
#   text_representation: {extension: .py, format_name: percent}
# ---

# %% [markdown]
# # Collapse of a dry granular column
#
# **What it shows.** A column of width $L_0$ and height $H_0 = a L_0$ of frictional disks
# stands against a wall on a rough floor; at $t = 0$ its other side is released and it spreads.
# Experiments (Lajeunesse, Mangeney-Castelnau & Vilotte 2004; Lube et al. 2004) find the
# normalised runout $(L_\infty - L_0)/L_0$ grows roughly like $1.2\,a$ for $a \lesssim 3$ and
# like $a^{2/3}$ beyond, and the final height $H_\infty/L_0$ stays close to $a$ for small $a$.
#
# **Equations.** Rigid disks, Moreau–Jean time stepping (docs/model.md, "The NSCD grain step"):
# $v^{free} = v + \Delta t\, g$; contact impulses $P_n \ge 0$ complementary to
# $g + \Delta t\, u_n \ge 0$, $|P_t| \le \mu P_n$, by nonlinear Gauss–Seidel; $x \mathrel{+}=
# \Delta t\, v$.
#
# **The scene** (``coupling.scenes.column_collapse``): a disordered column on a lattice, a rough
# floor of fixed grains and a wall at x = 0; PNGs of the grains (``grains_*.png``) at the start,
# at a quarter of the run and at the end.

# %%
from coupling.cli import demo_main
from coupling.outputs import read_history
from coupling.scenes.column_collapse import Case, build_scene, simulate

# %% [markdown]
# ## The spreading
# The front and the height over time (``history.csv``), in units of the column's width.


# %%
def plot_spreading(run, case) -> None:
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    history = read_history(run.out / "history.csv")
    if not history:  # the run stopped at its first step
        return
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(history["t"], history["front"] / case.width, label="front / L0")
    ax.plot(history["t"], history["height"] / case.width, label="height / L0")
    ax.set_xlabel("t (s)")
    ax.legend()
    run.save_png("spreading", fig)


# %% [markdown]
# ## The check
# The experiments' runout (L - L0) / L0 is about 1.2 a for aspect ratios a up to 3; the check
# prints the measured one beside it. This comparison is not held by a test (a 2D column of a
# few hundred disks is not the experiments' 3D column; the quick run stops early).


# %%
def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    plot_spreading(run, scene.case)
    expected = 1.2 * scene.case.aspect_ratio
    ratio = summary["runout"] / expected
    if run.comm.rank == 0:
        print(f"check: runout {summary['runout']:.2f}, {ratio:.2f} times the experiments' "
              f"1.2 a = {expected:.2f} (not a verified figure)")  # fmt: skip
    return summary


# %%
if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

"""Air sparging in 3D: air through an inlet at the bottom of a column of glass spheres in
water (``coupling.scenes.sparging``).

    python demos/sparging.py [--quick] [--out DIR] [--set case.flow_rate=0.2 ...]
    mpiexec -n 2 python demos/sparging.py --quick

Writes into the output folder: summary.json, history.csv, the fields for ParaView (fields/),
grains.h5, slices_*.png (vertical mid-planes: gas fraction and the grains they cut),
gas_volumes.png (gas volumes against time, invaded volume against injected).
"""

from coupling.cli import demo_main
from coupling.outputs import read_history
from coupling.scenes.sparging import Case, build_scene, simulate


def plot_history(run, history) -> None:
    """Gas volumes against time, and the invaded region against the injected volume."""
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.2))
    for key, label in (("gas_injected", "injected"), ("gas_in_domain", "in the column"),
                       ("gas_escaped", "escaped through the top")):  # fmt: skip
        left.plot(history["t"], history[key] * 1e6, label=label)
    left.set_xlabel("t (s)")
    left.set_ylabel("gas volume (mL)")
    left.legend(loc="upper left")
    right.plot(history["gas_injected"] * 1e6, history["invaded_volume"] * 1e6)
    right.set_xlabel("injected gas volume (mL)")
    right.set_ylabel("invaded volume of the bed (mL)")
    run.save_png("gas_volumes", fig)


def run_demo(scene, run) -> dict:
    summary = simulate(scene, run)
    history = read_history(run.out / "history.csv") if run.comm.rank == 0 else {}
    if history:
        plot_history(run, history)
    error = summary["gas_volume_balance_error"]
    verdict = "holds" if error < 1e-3 else "FAILS"
    if run.comm.rank != 0:
        return summary
    print(
        f"check: gas volume balance error {error:.2e} (holds below 1e-3): {verdict}; "
        f"injected {summary['gas_injected']:.3e} m^3, invaded {summary['invaded_volume']:.3e} "
        f"m^3, emission points {summary['emission_points']}, mean grain displacement "
        f"{summary['mean_displacement_over_diameter']:.3f} d"
    )
    return summary


if __name__ == "__main__":
    demo_main(Case, build_scene, run_demo)

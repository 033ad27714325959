"""The fluidized-bed scene at its quick size: the pressure drop levels off at the bed's weight."""

import numpy as np

from coupling.scenes import fluidized_bed


def test_pressure_drop_rises_then_levels_at_the_bed_weight(mpi_tmp_path):
    from coupling.cli import demo_main

    summary = demo_main(
        fluidized_bed.Case,
        fluidized_bed.build_scene,
        fluidized_bed.simulate,
        argv=["--quick", "--out", str(mpi_tmp_path / "bed"), "--set", "output.grains=false"],
    )
    drop = np.array(summary["pressure_drop"])
    speed = np.array(summary["superficial_velocity"])
    weight = summary["bed_weight"]
    assert summary["grains_removed"] == 0
    assert np.all(np.isfinite(drop)) and np.all(np.diff(speed) > 0)
    # Darcy regime first: the drop grows in proportion to the flow (within 10 %) ...
    # The quick run's first four samples (after the bed has settled in the liquid) lie below
    # half the bed's weight, where its grains stay put; nearer the weight, loose grains on the
    # floor rise and dP / U falls (docs/verification.md, "Fluidised bed"). Over 10 deposits the
    # spread of these four slopes is 1.9-3.3 % (mean 2.8 %; it was 3.9-12.4 %, mean 7.5 %,
    # before the settling phase, the denser samples and the tighter contact tolerance) and the
    # fourth lies at 0.18-0.31 W; for a fixed bed Di Felice's law alone (C_D and chi depend on
    # Re) would give 0.5 %.
    assert drop[3] < 0.5 * weight, (drop[:4], weight)
    slope = drop[:4] / speed[:4]
    assert np.ptp(slope) < 0.1 * slope.mean(), slope
    # ... then it cannot exceed the buoyant weight of the bed by more than a few per cent. Over
    # 10 deposits the highest drop is 0.982-1.024 W (0.883-0.952 W with the former ramp to
    # 1.47 mm/s); the first crossing of W (u_mf) is found for 7 of them, so it is not asserted.
    assert 0.9 * weight < drop.max() < 1.05 * weight, (drop.max(), weight)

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
    # 10 deposits the highest drop is 0.975-1.036 W (serial and 2 ranks).
    assert 0.9 * weight < drop.max() < 1.05 * weight, (drop.max(), weight)
    # The grains' force balance: the fluid carries their buoyant weight at the end of the ramp
    # (0.985-1.014 over 10 deposits), and the knee of the carried share is well defined (its
    # standard error 0.8-2.0 % of u_mf) and where the pressure drop's knee is (within 0.1-3.5 %).
    assert abs(summary["carried_at_end"] - 1) < 0.02, summary["carried_at_end"]
    u_mf = summary["u_mf"]
    assert speed[3] < u_mf < speed[-4] and summary["u_mf_std"] < 0.03 * u_mf, summary
    assert abs(summary["u_mf_pressure_drop"] - u_mf) < 0.05 * u_mf, summary

"""What may differ between a run on 1 rank and on 2 (or between two 2-rank runs): the
fluid's parallel sums are taken in another order, so round-off moves."""

import numpy as np

#: per demo, the summary entries that may differ between 1 and 2 ranks, as (rtol, atol): a
#: list's rtol is relative to its largest magnitude. Every other entry agrees to 1e-9 (relative;
#: the fluid's sums are taken in another order on 2 ranks). "u_mf" agrees within twice the
#: standard error of the two fits instead.
RANK_TOLERANCES = {
    "air_injection": {
        "gas_escaped": (0, 1e-18),
        "gas_in_domain": (1e-9, 0),
        "gas_volume_balance_error": (0, 1e-11),
        "momentum_defect": (0, 1e-14),
    },
    "sparging": {
        "gas_escaped": (0, 1e-18),
        "gas_in_domain": (1e-9, 0),
        "gas_volume_balance_error": (0, 1e-11),
        "momentum_defect": (0, 1e-14),
    },
    "settling": {},
    "fluidized_bed": {
        # over 10 deposits the largest differences are 0.001-0.039 W, 0.001-0.016, 2e-5-0.0023
        # of the height, 0-0.002 and 0-0.002 (docs/verification.md, "Fluidised bed")
        "pressure_drop": (0.05, 0),
        "carried_fraction": (0.03, 0),
        "bed_height": (0.005, 0),
        "carried_plateau": (0.01, 0),
        "carried_at_end": (0.01, 0),
        "u_mf_std": (0.5, 0),
        "u_mf_pressure_drop_std": (0.5, 0),
    },
    "rayleigh_taylor": {"heavy_phase_drift": (0, 1e-13)},
    "dam_break": {"water_drift": (0, 1e-13)},
    "column_collapse": {},
}


def agree(ours, theirs, rtol, atol) -> bool:
    if isinstance(theirs, list):
        a, b = np.ravel(np.array(ours, dtype=float)), np.ravel(np.array(theirs, dtype=float))
        scale = np.max(np.abs(b), initial=0.0)
        return a.shape == b.shape and bool(np.all(np.abs(a - b) <= atol + rtol * scale))
    if isinstance(theirs, bool) or not isinstance(theirs, (int, float)):
        return ours == theirs
    if theirs != theirs:  # NaN
        return ours != ours
    return abs(ours - theirs) <= atol + rtol * abs(theirs)


def identical(ours, theirs) -> bool:
    """Bit for bit, a NaN equal to a NaN (a summary entry with nothing to fit)."""
    return agree(ours, theirs, 0.0, 0.0)

"""PETSc options of the fluid solver, prefix ``fluid_``: defaults, scene overrides, mpirun line.

Precedence: built-in defaults < ``solver.petsc_options`` of the scene < options on the command
line (``mpirun ... python demo.py -fluid_ksp_monitor -fluid_snes_rtol 1e-6``). The command-line
options are read once, when this module is imported, before any solver writes its own.

Linear solvers:
    ``mumps``: ``ksp_type preonly``, ``pc_type lu`` with MUMPS (robust default).
    ``lagged_lu``: FGMRES preconditioned by a MUMPS LU kept over Newton iterations and steps
    (``fluid.solver.LaggedFactorisation`` decides when to refactorise).
    ``fieldsplit``: FGMRES with a Schur-complement fieldsplit, [v, a] by block-Jacobi ILU(1) and
    p by GAMG on the selfp approximation of the Schur complement (a lower factorisation).
"""

import numpy as np
from petsc4py import PETSc

from fluid.config import SolverConfig

PREFIX = "fluid_"
#: fluid_ options given on the command line (read-only snapshot)
COMMAND_LINE = {
    k[len(PREFIX) :]: v for k, v in PETSc.Options().getAll().items() if k.startswith(PREFIX)
}


def default_options(cfg: SolverConfig) -> dict[str, str]:
    """The built-in options for ``cfg`` (without prefix)."""
    opts = {
        "snes_type": "newtonls",
        "snes_linesearch_type": "basic",
        "snes_rtol": repr(cfg.rtol),
        "snes_atol": repr(cfg.atol),
        "snes_stol": "0",
        "snes_max_it": str(cfg.max_it),
        "snes_divergence_tolerance": "-1",
    }
    if cfg.newton == "single":
        opts["snes_type"] = "ksponly"
    if cfg.reuse_factorisation:
        opts["snes_lag_jacobian"] = str(cfg.max_it + 1)
        opts["snes_lag_preconditioner"] = str(cfg.max_it + 1)
    lu = {
        "pc_type": "lu",
        "pc_factor_mat_solver_type": "mumps",
        "mat_mumps_icntl_14": "200",
        "mat_mumps_icntl_24": "1",
    }
    if cfg.linear == "mumps":
        opts |= {"ksp_type": "preonly"} | lu
    elif cfg.linear == "lagged_lu":  # the PC is fluid.solver.LaggedFactorisation
        # FGMRES keeps the preconditioned vectors: one LU solve per iteration and none more to
        # build the solution (GMRES, left-preconditioned, needs one more for the initial
        # residual): cavity, 10 steps, 7.3 -> 5.6 LU solves per converged step, 3.6 -> 3.0
        # per single-iteration step, same solution to 1e-12
        opts |= {
            "ksp_type": "fgmres",
            "ksp_rtol": repr(cfg.ksp_rtol),
            "ksp_atol": "1e-14",
            "ksp_max_it": "200",
            "ksp_gmres_restart": "200",
            "lu_ksp_type": "preonly",
        } | {"lu_" + key: value for key, value in lu.items()}
        if cfg.lagged_lu_ilu:  # a singular 3x3 (node) pivot block is shifted, not fatal
            opts["ilu_sub_pc_factor_shift_type"] = "inblocks"
    else:
        opts |= {
            "ksp_type": "fgmres",
            "ksp_rtol": repr(cfg.ksp_rtol),
            "ksp_atol": "1e-14",
            "ksp_max_it": "500",
            "ksp_gmres_restart": "100",
            "pc_type": "fieldsplit",
            "pc_fieldsplit_type": "schur",
            "pc_fieldsplit_schur_fact_type": "lower",
            "pc_fieldsplit_schur_precondition": "selfp",
            "fieldsplit_u_ksp_type": "preonly",
            "fieldsplit_u_pc_type": "bjacobi",
            "fieldsplit_u_sub_pc_type": "ilu",
            "fieldsplit_u_sub_pc_factor_levels": "1",
            "fieldsplit_p_ksp_type": "preonly",
            "fieldsplit_p_pc_type": "gamg",
        }
    return opts


def apply_options(options: dict[str, str]) -> None:
    """Write ``options`` under the prefix (command-line values win) and remove other fluid_
    options a previous solver left, so that solvers do not leak settings into each other."""
    db = PETSc.Options()
    for key in list(db.getAll()):
        if key.startswith(PREFIX) and key[len(PREFIX) :] not in COMMAND_LINE:
            del db[key]
    for key, value in options.items():
        if key not in COMMAND_LINE:
            db[PREFIX + key] = value


def clear_options(options: dict[str, str]) -> None:
    """Remove the options written by :func:`apply_options` (command-line ones stay)."""
    db = PETSc.Options()
    for key in options:
        if key not in COMMAND_LINE and db.hasName(PREFIX + key):
            del db[PREFIX + key]


def fieldsplit_sets(W, maps) -> tuple:
    """PETSc index sets (``u`` = v and a, ``p``) of the owned dofs of the state space."""
    index_map, bs = W.dofmap.index_map, W.dofmap.index_map_bs
    n_owned = index_map.size_local * bs
    start = index_map.local_range[0] * bs
    comm = W.mesh.comm

    def owned(mapping):
        mapping = np.sort(mapping[mapping < n_owned])
        return (start + mapping).astype(PETSc.IntType)

    u_dofs = np.sort(np.concatenate([owned(maps[0])] + [owned(m) for m in maps[2:]]))
    p_dofs = owned(maps[1])
    return (
        ("u", PETSc.IS().createGeneral(u_dofs, comm=comm)),
        ("p", PETSc.IS().createGeneral(p_dofs, comm=comm)),
    )

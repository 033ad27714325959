"""The linear solver options give the same Newton solution: MUMPS LU each iteration, GMRES
with a lagged LU (refactorised only on request), and the Schur fieldsplit; block storage."""

import numpy as np
import pytest
from mpi4py import MPI

from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, SolverConfig
from meshes import MeshSpec, build_mesh

WATER = Phase("water", 1000.0, 1e-3)
AIR = Phase("air", 1.2, 1.8e-5)


def _box(linear, two_fluids=True, time=None, **solver):
    """A lid-driven box, with a wavy water|air interface (two fluids) or water only, time
    scheme ``time``."""
    from fluid import TimeScheme

    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.02), cell_size=2e-3), MPI.COMM_WORLD)
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    fluids = (
        {
            "phases": (WATER, AIR),
            "initial_concentration": "where(y < 0.01 + 0.002*cos(314*x), 1, 0)",
        }
        if two_fluids
        else {"phases": (WATER,)}
    )
    config = FluidConfig(
        **fluids,
        boundaries={**walls, "top": BoundaryCondition("velocity", velocity=("0.01", "0"))},
        solver=SolverConfig(linear=linear, **solver),
        time=time or TimeScheme(),
    )
    return FluidSolver(domain, config)


def _run(linear, steps=6, two_fluids=True, **solver):
    """The box of :func:`_box` after ``steps`` steps of 2 ms."""
    fluid = _box(linear, two_fluids, **solver)
    stats = [fluid.step(2e-3) for _ in range(steps)]
    parts = [fluid.v.x.array, fluid.p.x.array] + ([fluid.a.x.array] if two_fluids else [])
    return fluid, stats, np.concatenate(parts)


@pytest.mark.mpi
def test_lagged_lu_and_fieldsplit_match_mumps():
    reference, _, u_ref = _run("mumps")
    assert reference.jacobian_matrix.getType().endswith("baij")
    scale = np.abs(u_ref).max()
    lagged, stats, u_lagged = _run("lagged_lu")
    fieldsplit, _, u_split = _run("fieldsplit")
    comm = MPI.COMM_WORLD
    err_lagged = comm.allreduce(float(np.abs(u_lagged - u_ref).max()), MPI.MAX) / scale
    err_split = comm.allreduce(float(np.abs(u_split - u_ref).max()), MPI.MAX) / scale
    if comm.rank == 0:
        print(f"\nlagged LU vs MUMPS {err_lagged:.2e}, fieldsplit vs MUMPS {err_split:.2e} (rel)")
        print("lagged LU: factorisations", lagged.factorisation.factorisations, "for",
              sum(s.newton_its for s in stats), "Newton iterations")  # fmt: skip
    assert err_lagged < 1e-8 and err_split < 1e-6
    # at most one LU per Newton solve (the interface moves: GMRES needs ~15 iterations per
    # Newton iteration with the step's first LU); the solves: one per step, one per rejected
    # attempt and the first step's start-up prediction
    solves = sum(1 + s.failures for s in stats) + 1
    assert lagged.factorisation.factorisations <= solves
    assert all(s.reason > 0 for s in stats)


def test_lagged_lu_keeps_one_factorisation_for_one_fluid_and_renews_it_on_request():
    lazy, stats, u_lazy = _run("lagged_lu", steps=8, two_fluids=False)
    _, _, u_ref = _run("mumps", steps=8, two_fluids=False)
    assert lazy.factorisation.factorisations == 1
    assert np.abs(u_lazy - u_ref).max() < 1e-8 * np.abs(u_ref).max()
    # one GMRES iteration per Newton iteration allowed: the LU is renewed after every step
    eager, _, _ = _run("lagged_lu", steps=8, two_fluids=False, lagged_lu_max_its=1)
    assert eager.factorisation.factorisations > 1
    assert all(s.reason > 0 for s in stats)


def test_lagged_lu_is_renewed_when_the_time_derivative_coefficient_changes():
    from fluid import TimeScheme

    def factorisations_after_each_step(scheme, dts):
        fluid = _box("lagged_lu", two_fluids=False, time=TimeScheme(scheme))
        counts = []
        for dt in dts:
            assert fluid.step(dt).reason > 0
            counts.append(fluid.factorisation.factorisations)
        return counts, fluid

    # BDF2 starts with a backward Euler step: its coefficient of d/dt goes 1/dt -> 1.5/dt
    counts, bdf2 = factorisations_after_each_step("bdf2", [2e-3] * 6)
    assert counts == [1, 2, 2, 2, 2, 2]
    reference = _box("mumps", two_fluids=False, time=TimeScheme("bdf2"))
    for _ in range(6):
        reference.step(2e-3)
    assert np.abs(bdf2.v.x.array - reference.v.x.array).max() < 1e-8 * 0.01
    # backward Euler: 1/dt changes by 5 % (the LU is kept), then doubles (renewed at once)
    counts, _ = factorisations_after_each_step(
        "backward_euler", [2e-3] * 2 + [1.9e-3] * 2 + [0.95e-3] * 2
    )
    assert counts == [1, 1, 1, 1, 2, 2]


@pytest.mark.mpi
def test_the_ilu_correction_of_the_lagged_lu_cuts_the_iterations_of_a_drifting_jacobian():
    # the wavy interface moves: the Jacobian drifts from the factorised one at every step
    plain, plain_stats, u_plain = _run("lagged_lu", lagged_lu_ilu=False)
    corrected, stats, u_corrected = _run("lagged_lu", lagged_lu_ilu=True)
    _, _, u_ref = _run("mumps")
    comm = MPI.COMM_WORLD
    scale = comm.allreduce(float(np.abs(u_ref).max()), MPI.MAX)
    for u in (u_plain, u_corrected):
        assert comm.allreduce(float(np.abs(u - u_ref).max()), MPI.MAX) < 1e-8 * scale
    its_plain = sum(s.linear_its for s in plain_stats)
    its = sum(s.linear_its for s in stats)
    # measured: 1669 -> 572 FGMRES iterations and 8 -> 4 factorisations (1 rank), 678 and 6
    # (2 ranks: the ILU is per rank)
    assert its < 0.5 * its_plain
    assert corrected.factorisation.factorisations < plain.factorisation.factorisations


def _moving_drag_run(**solver):
    """The water-only lid-driven box (finer cells) crossed by a disk of stiff drag (K dt / rho
    = 20, 3 mm across) moving by 0.6 mm a step: a drift of the Jacobian that is large but
    local, as where grains move fast. One Newton iteration per step."""
    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.02), cell_size=5e-4), MPI.COMM_WORLD)
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    config = FluidConfig(
        phases=(WATER,),
        boundaries={**walls, "top": BoundaryCondition("velocity", velocity=("0.01", "0"))},
        solver=SolverConfig(linear="lagged_lu", newton="single", ksp_rtol=1e-10, **solver),
    )
    fluid = FluidSolver(domain, config)
    x = fluid.drag.function_space.tabulate_dof_coordinates()
    stats = []
    for k in range(12):
        centre = np.array([0.004 + 6e-4 * k, 0.01])
        inside = np.linalg.norm(x[:, :2] - centre, axis=1) < 1.5e-3
        fluid.drag.x.array[:] = np.where(inside, 1e7, 0.0)
        stats.append(fluid.step(2e-3))
    return fluid, stats, np.concatenate([fluid.v.x.array, fluid.p.x.array])


@pytest.mark.mpi
def test_the_local_correction_keeps_a_lagged_lu_through_a_moving_drag():
    # measured (1 rank), FGMRES iterations a step: ILU 1, 17, 1, 15, ... (6 LUs); with the
    # local correction after the ILU fails 1, 17, 11, 10, ... (1 LU, 10 local solves, at a
    # tenth of ksp_rtol); with it from the start 1, 10, 11, ... (1 LU, 11 local solves)
    ilu, ilu_stats, u_ilu = _moving_drag_run(lagged_lu_max_its=8)
    after, after_stats, u_after = _moving_drag_run(lagged_lu_max_its=8, lagged_lu_local=0.3)
    always, _, u_always = _moving_drag_run(
        lagged_lu_max_its=8, lagged_lu_local=0.3, lagged_lu_ilu=False
    )
    _, _, u_ref = _moving_drag_run(lagged_lu_max_its=1, lagged_lu_ilu=False)
    comm = MPI.COMM_WORLD
    scale = comm.allreduce(float(np.abs(u_ref).max()), MPI.MAX)
    for u in (u_ilu, u_after, u_always):
        assert comm.allreduce(float(np.abs(u - u_ref).max()), MPI.MAX) < 1e-7 * scale
    lagged = ilu.factorisation
    if comm.rank == 0:
        print(f"\nILU: {lagged.factorisations} LUs, its {[s.linear_its for s in ilu_stats]}")
        for name, run in (("after the ILU", after), ("always", always)):
            f = run.factorisation
            print(f"local {name}: {f.factorisations} LUs, {f.local_factorisations} local")
    # the ILU serves until a step needs more than lagged_lu_max_its iterations
    assert [s.linear_its for s in after_stats[:2]] == [s.linear_its for s in ilu_stats[:2]]
    for run in (after, always):
        assert run.factorisation.local_factorisations > 0
        assert run.factorisation.factorisations < lagged.factorisations


def test_bad_solver_values_name_their_field():
    with pytest.raises(ValueError, match=r"^linear: must be 'mumps', 'lagged_lu' or"):
        SolverConfig(linear="lu")
    with pytest.raises(ValueError, match=r"^lagged_lu_max_its: must be an integer >= 1"):
        SolverConfig(lagged_lu_max_its=0)
    with pytest.raises(ValueError, match=r"^lagged_lu_ilu: must be True or False"):
        SolverConfig(lagged_lu_ilu=1)
    for bad in (0.0, 1.5, True, "0.3"):
        with pytest.raises(ValueError, match=r"^lagged_lu_local: must be None or in \(0, 1\]"):
            SolverConfig(lagged_lu_local=bad)
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match=r"^lagged_lu_local_share: must be in \(0, 1\)"):
            SolverConfig(lagged_lu_local_share=bad)


@pytest.mark.mpi
@pytest.mark.parametrize("cfl_substeps", [False, True])
def test_cfl_substeps_cover_the_step_at_the_target_courant_number(cfl_substeps):
    from fluid import TimeScheme

    domain = build_mesh(MeshSpec(dim=2, size=(0.1, 0.02), cell_size=5e-3), MPI.COMM_WORLD)
    config = FluidConfig(
        phases=(WATER,),
        gravity=(0.0, 0.0),
        boundaries={
            "left": BoundaryCondition("velocity", velocity=("1.0", "0")),
            "right": BoundaryCondition("outlet"),
            "bottom": BoundaryCondition("free_slip"),
            "top": BoundaryCondition("free_slip"),
        },
        time=TimeScheme(cfl_target=0.5, cfl_substeps=cfl_substeps),
    )
    fluid = FluidSolver(domain, config)
    fluid.step(1e-3)  # the plug flow is established
    dt = 1e-2
    courant = fluid.courant(dt)
    stats = fluid.step(dt)
    assert fluid.t == pytest.approx(1e-3 + dt, rel=1e-12)
    if cfl_substeps:
        assert stats.substeps >= courant / 0.5
        assert fluid.courant(dt / stats.substeps) <= 0.5 * 1.05
    else:
        assert stats.substeps == 1 and courant > 1


@pytest.mark.mpi
def test_single_newton_takes_one_linearised_step_close_to_the_converged_one():
    single, stats, u_single = _run("lagged_lu", steps=8, two_fluids=False, newton="single")
    _, ref_stats, u_ref = _run("mumps", steps=8, two_fluids=False)
    comm = MPI.COMM_WORLD
    error = comm.allreduce(float(np.abs(u_single - u_ref).max(initial=0.0)), MPI.MAX)
    scale = comm.allreduce(float(np.abs(u_ref).max(initial=0.0)), MPI.MAX)
    if comm.rank == 0:
        print(f"\nsingle Newton iteration vs converged, 8 steps: {error / scale:.2e} (rel)")
    assert all(s.newton_its == 1 and s.reason > 0 for s in stats)
    assert all(s.newton_its >= 2 for s in ref_stats)
    # a real linearisation error (not the converged solution), small at this Reynolds number
    assert 1e-12 < error / scale < 1e-3


def test_newton_mode_is_validated():
    with pytest.raises(ValueError, match=r"^newton: must be 'converged' or 'single'"):
        SolverConfig(newton="one")


@pytest.mark.mpi
@pytest.mark.parametrize("two_fluids", [False, True])
def test_gathered_coefficients_assemble_the_same_tensors_as_dolfinx_packing(two_fluids):
    import dolfinx.fem.petsc

    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.02), cell_size=2e-3), MPI.COMM_WORLD)
    phases = (WATER, AIR) if two_fluids else (WATER,)
    config = FluidConfig(
        phases=phases,
        initial_concentration="where(y < 0.01, 1, 0)",
        boundaries={
            "left": BoundaryCondition("no_slip"),
            "right": BoundaryCondition("no_slip"),
            "bottom": BoundaryCondition("inlet", flow_rate=1e-5, phase=phases[-1].name),
            "top": BoundaryCondition("outlet", phase=phases[-1].name),
        },
    )
    fluid = FluidSolver(domain, config)
    fluid.step(1e-3)
    fluid.step(1e-3)  # all inputs nonzero: cell-wise parameters, previous states
    callbacks = fluid.snes.getFunction()[1][0].__self__  # the solver's _Assembly
    for packer, form in ((callbacks.pack_F, fluid.problem.F), (callbacks.pack_J, fluid.problem.J)):
        assert packer.gathered
        if form.rank == 1:
            ours = dolfinx.fem.petsc.assemble_vector(form, coeffs=packer.pack())
            theirs = dolfinx.fem.petsc.assemble_vector(form)
        else:
            ours = dolfinx.fem.petsc.assemble_matrix(form, coeffs=packer.pack())
            theirs = dolfinx.fem.petsc.assemble_matrix(form)
            ours.assemble()
            theirs.assemble()
        ours.axpy(-1.0, theirs)
        assert ours.norm() == 0.0 and theirs.norm() > 0
    cellwise = fluid.cellwise
    assert cellwise.packer.gathered
    ours = dolfinx.fem.assemble_vector(cellwise.integrals, coeffs=cellwise.packer.pack())
    theirs = dolfinx.fem.assemble_vector(cellwise.integrals)
    assert np.array_equal(ours.array, theirs.array) and np.abs(theirs.array).max() > 0

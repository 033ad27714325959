"""Why sparge's and MigFlow's drag differ on the bubbling bed (issue #6): both codes on the same
packing and the same mesh (sparge's, written to a .msh file) for the first STEPS steps, and a
side-by-side table of the porosity, the fluid force on the grains, the inflow pressure and the
fluid's flux through the bed.

    python bench/bubbling_bed_drag_compare.py [--steps 10] [--sparge-inflow 1.71,0.857]
                                              [--out FILE.json] [--keep-every N]

(sparge's venv; it runs the MigFlow half itself, ``--migflow-side``, in bench/.migflow-venv with
MKL_NUM_THREADS=1, and reads its dump.) Scene: bench/coupled_step.py's ``bubbling_bed`` (sparge:
drag_in_tau, single Newton iteration, MUMPS, as bench/bubbling_bed_stability.py) and
bench/migflow_bubbling_bed.py's (MigFlow 1.4, volume_ratio 1, volume_drag 12 mu / h^2).

Per code and step: the nodal porosity of the fluid step (phi^{n+1} in sparge, built from x^n;
MigFlow's ``porosity()`` after ``set_particles(x^n)``), its distribution over the bed's nodes
(the nodes below the bed's top), the porosity at the grain centres (P1 interpolant), the total
vertical fluid force on the grains over their weight, split into drag and pressure parts
(sparge: c_p (u - v_p^{n+1}) and -V_p G; MigFlow: ``compute_node_force`` less
-V_p grad p^{n+1} of the triangle holding the centre, which approximates its pieces' sum), the
mean inflow pressure (y = 0 nodes), dp/dy above the bed (axis, 15 to 24 cm), the grains' mean
vertical velocity, and the flux of each code's velocity unknown u and of phi u across
horizontal lines in and above the bed (int u_y dx; the inflow's is 1.71 (8 - 1.3) cm =
0.1146 m^2/s: a superficial unknown carries it at every height, an interstitial one as phi u).

MigFlow's drag law (bench/migflow_settling.py, read from the library) is checked per grain
against the force MigFlow gave: D_y against gamma(|w^n|, c) w_y^{n+1} with w = u/c - v_p
(interstitial slip of a superficial unknown u) and with w = u - v_p (the unknown taken as the
slip's velocity); c, u at the grain centre (P1 interpolants), the ratio's median over the
grains at porosity < 0.9. ``--sparge-inflow 1.71,0.857`` (the default) also runs sparge at
MigFlow's superficial inflow; MigFlow runs twice: with the example's inflow and with 1.71 / phi
(sparge's superficial inflow).

Measured (10 steps, bench/results/bubbling_bed_drag_compare.json; F/W, D/W, P/W the vertical
fluid, drag and pressure force on all grains over their weight, p_in the mean inflow pressure):

- porosity: the same mean over the bed's nodes (0.6033 sparge, 0.6028 MigFlow; the packing's
  area porosity 0.5969), MigFlow's narrower (p5-p95 0.581-0.634 against 0.529-0.668: its disks
  are spread over the triangles they overlap, sparge's on the vertices of the centre's cell);
  per node sparge - MigFlow p5-p95 -0.051..+0.045, mean +0.0005. Not the cause.
- MigFlow's velocity unknown behaves as the interstitial velocity: the flux of phi u is the same
  in the bed and above it (0.057-0.059 m^2/s at 2, 5, 8, 15, 22 cm) while that of u is
  0.094-0.098 in the bed and 0.057 above; its drag is gamma(|u - v_p|, c) (u - v_p) with u its
  unknown (D_y / law 0.993-0.998; with u / c: 0.43-0.46); its volume drag above the bed gives
  dp/dy + rho g = -1.53 Pa/m, 12 mu u / h^2 at u = 1.43 m/s.
- the cause: the example's inflow (strong and weak 1.71 m/s on the bottom) is imposed on that
  interstitial unknown at bottom nodes of porosity 0.50, so MigFlow's superficial gas flux is
  0.057 m^2/s (int phi u dx at y = 0: 0.0557), half of sparge's 0.1096 (sparge's superficial
  1.71 m/s, less 4 % at the no-slip corner and nozzle-edge nodes; 0.1146 nominal). Hence
  p_in 610-634 Pa (steps 2-10) against 319-347, F/W 0.67-0.69 against 0.34-0.38, and MigFlow's
  grains falling twice as fast (mean v_y -0.064 against -0.032 m/s at step 10).
- at the same superficial flux MigFlow's drag is the larger one, by its voidage exponent
  (c^-(1.8 - 0.65 exp(-(1.5 - ln Re)^2 / 2)) against sparge's di_felice
  phi^-(1.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2)); 1.41 times at the bed's mean state, phi 0.603,
  slip 1.43 / 0.603 m/s): MigFlow with 1.71 / phi at the inflow has F/W 0.98-0.99, p_in 901-914
  Pa, against sparge's 0.67-0.69 and 610-634 Pa; sparge at 0.857 m/s (MigFlow's flux) has F/W
  0.23-0.27, p_in 217-247 Pa, against MigFlow's example 0.34-0.38, 319-347 Pa.
- the Hele-Shaw friction is 1.5 Pa/m at the mean inflow in both codes (sparge on the superficial
  v, MigFlow on its interstitial unknown: 1 / phi more inside the bed), 0.1-0.3 Pa over the bed
  against its weight of 920 Pa over the width: negligible either way.

Over 150 steps (``--steps 150 --keep-every 10``, bench/results/bubbling_bed_drag_compare_150.json)
the plug's speed follows the superficial gas flux, not the code: grains' mean v_y over steps
90-150 sparge 1.11-1.25 m/s and MigFlow with 1.71 / phi 0.92-1.14 (flux 0.110 / 0.115 m^2/s),
sparge at 0.857 m/s 0.54-0.62 and MigFlow's example 0.34-0.64 (0.055 / 0.053-0.064); bed top
at step 150: 171 / 181 mm and 111 / 124 mm. MigFlow's example's flux follows the porosity at
its inflow nodes (0.094 m^2/s at step 40, where it is 0.83; 0.46-0.54 over steps 100-150, flux
0.053-0.061): its inflow stays short of the nominal 0.1146 while grains rest on the bottom.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

CM = 0.01
WIDTH, HEIGHT, NOZZLE, R, RHO_P = 8 * CM, 25 * CM, 1.3 * CM, 0.05 * CM, 2500.0
RHO, MU, GAP, V_IN, G = 1.204, 2.0e-5, 1.5 * CM, 1.71, 9.81
#: heights (m) of the flux lines: in the bed (its top near 9.4 cm) and above it
FLUX_LINES = (0.02, 0.05, 0.08, 0.15, 0.22)


def migflow_side(steps: int, msh: str, out: str, inflow: str) -> None:
    """MigFlow's venv: bench/migflow_bubbling_bed.py's scene and step, the state of every step
    dumped to ``out`` (npz). ``inflow``: "example" (its strong and weak velocity 1.71 m/s on the
    bottom, on MigFlow's velocity unknown) or "over_phi" (1.71 / phi(x) there, phi the nodal
    porosity interpolated along the bottom: the same superficial inflow as sparge's)."""
    import migflow_bubbling_bed
    from migflow_timing import StepTimer

    dump: dict[str, list] = {}

    def keep(name, value):
        dump.setdefault(name, []).append(np.array(value, copy=True))

    class Recorder(StepTimer):
        def run(self, step, n, warmup=2):
            names = step.__code__.co_freevars
            cells = dict(zip(names, (c.cell_contents for c in step.__closure__), strict=True))
            f, p = cells["f"], cells["p"]
            vi, pi = f.velocity_index(), f.pressure_index()
            set_particles, node_force = f.set_particles, f.compute_node_force

            def recorded_set_particles(*a, **k):
                keep("x", p.position())
                keep("vp", p.velocity())
                keep("u_old", f.solution()[vi])
                out_ = set_particles(*a, **k)
                keep("phi", f.porosity()[:, 0])
                return out_

            def recorded_node_force(*a, **k):
                forces = node_force(*a, **k)
                keep("force", forces)
                s = f.solution()
                keep("u", s[vi])
                keep("p", s[pi])
                return forces

            f.set_particles = recorded_set_particles
            f.compute_node_force = recorded_node_force
            for _ in range(n):
                step()
                keep("vp_new", p.velocity())
            np.savez(
                out,
                X=f.coordinates()[:, :2],
                tri=np.asarray(f.elements(), dtype=np.int64),
                node_volume=f.node_volume()[:, 0],
                mass=1.0 / p.delassus()[:, 0, 0],
                **{k: np.array(v) for k, v in dump.items()},
            )
            return {"steps_timed": n}

    migflow_bubbling_bed.StepTimer = Recorder
    sys.argv = [sys.argv[0], str(steps), "--msh", msh]
    if inflow == "over_phi":
        sys.argv += ["--inflow", "over_phi"]
    migflow_bubbling_bed.main()


def sparge_side(steps: int, msh: Path, inflow: float = V_IN) -> dict:
    """sparge's bubbling bed with the superficial inflow ``inflow`` (m/s; the scene's 1.71),
    the same quantities per step (arrays in lists)."""
    import dataclasses

    from coupled_step import SOLVER, bubbling_bed, solver_config, write_sparge_mesh
    from mpi4py import MPI

    from coupling.coupled import CoupledSimulation
    from fluid.config import BoundaryCondition

    SOLVER["config"] = solver_config("mumps", False, "single")
    write_sparge_mesh("bubbling_bed", msh)
    scene, state = bubbling_bed(False)
    if inflow != V_IN:
        bcs = dict(scene.fluid.boundaries)
        bcs["bottom"] = BoundaryCondition("velocity", velocity=("0", repr(inflow)))
        fluid = dataclasses.replace(scene.fluid, boundaries=bcs)
        scene = dataclasses.replace(scene, fluid=fluid)
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=state).initialise()
    Q = sim.fluid.phi.function_space
    XQ = Q.tabulate_dof_coordinates()[:, :2]
    XP = sim.fluid.p.function_space.tabulate_dof_coordinates()[:, :2]
    XV = sim.fluid.v.function_space.tabulate_dof_coordinates()[:, :2]
    out = {k: [] for k in ("x", "vp", "phi", "u", "p", "drag", "pressure", "vp_new", "phi_c")}
    for _ in range(steps):
        out["x"].append(sim.state.x.copy())
        out["vp"].append(sim.state.v.copy())
        sim.step()
        st = sim.state
        at = sim.fluid_at_grains
        f = sim._forces(at, st.v)
        out["drag"].append(f.coefficient[:, None] * (at.u - st.v))
        out["pressure"].append(-sim.grain_volume[:, None] * at.grad_p)
        out["phi_c"].append(at.phi.copy())
        out["vp_new"].append(st.v.copy())
        out["phi"].append(sim.fluid.phi.x.array.copy())
        out["u"].append(sim.fluid.v.x.array.reshape(-1, 2).copy())
        out["p"].append(sim.fluid.p.x.array.copy())
    out.update(XQ=XQ, XP=XP, XV=XV, mass=st.m.copy(), volume=sim.grain_volume.copy())
    out["hele_shaw_gap"] = scene.coupling.hele_shaw_gap
    out["drag_in_tau"] = scene.fluid.stabilisation.drag_in_tau
    return out


def migflow_law(w, c, d=2 * R):
    """gamma (kg/(m s)) of MigFlow 1.4's 2D drag (bench/migflow_settling.py), vectorised."""
    w = np.maximum(w, 1e-300)
    gamma = 0.5 * MU * (0.63 * np.sqrt(RHO * d * c * w / MU) + 4.8) ** 2
    cc = np.maximum(c, 0.01)
    re_v = RHO * d * cc * w / MU
    return gamma * cc ** -(2.8 - 0.65 * np.exp(-0.5 * (1.5 - np.log(re_v)) ** 2))


def sparge_law(w, c, d=2 * R):
    """c_p (kg/(m s)) of sparge's di_felice in 2D (coupling/drag.py's module text)."""
    w = np.maximum(w, 1e-300)
    re = RHO * d * c * w / MU
    cd = (0.63 + 4.8 / np.sqrt(re)) ** 2
    chi = 3.7 - 0.65 * np.exp(-0.5 * (1.5 - np.log10(re)) ** 2)
    return 0.5 * cd * RHO * d * c ** (2 - chi) * w


def p1(X, tri):
    import matplotlib.tri as mtri

    return mtri.Triangulation(X[:, 0], X[:, 1], tri)


def interp(T, values, pts):
    import matplotlib.tri as mtri

    return np.asarray(mtri.LinearTriInterpolator(T, values)(pts[:, 0], pts[:, 1]).filled(np.nan))


def line_flux(T, vy, y, n=801):
    """int v_y dx across the box at height y (trapezoid over n points)."""
    xs = np.linspace(-WIDTH / 2 + 1e-9, WIDTH / 2 - 1e-9, n)
    vals = interp(T, vy, np.c_[xs, np.full_like(xs, y)])
    return float(np.trapezoid(vals, xs))


def stats(values):
    v = np.asarray(values)
    q = np.percentile(v, [5, 25, 50, 75, 95])
    return {
        "mean": float(v.mean()),
        "min": float(v.min()),
        "p5_p25_p50_p75_p95": [round(float(x), 4) for x in q],
    }


def analyse(sps: dict, mfs: dict, steps: int) -> dict:
    """The per-step rows of each sparge run (``sps``: name -> record, the first at 1.71 m/s)
    and of each MigFlow run (``mfs``: name -> dump)."""
    sp = next(iter(sps.values()))
    mf0 = next(iter(mfs.values()))
    # one node numbering: MigFlow's nodes (the .msh's), sparge's P1 dofs matched to them
    X = mf0["X"]
    T = p1(X, mf0["tri"])
    key = {tuple(np.round(c, 9)): i for i, c in enumerate(X)}

    def order(Xs):
        idx = np.array([key.get(tuple(np.round(c, 9)), -1) for c in Xs])
        if (idx < 0).any() or len(set(idx)) != len(idx):
            raise SystemExit("sparge's nodes do not match MigFlow's")
        perm = np.empty(len(idx), dtype=np.int64)
        perm[idx] = np.arange(len(idx))
        return perm  # sparge values [perm] are in MigFlow's node order

    pq, pp, pv = order(sp["XQ"]), order(sp["XP"]), order(sp["XV"])
    bed_weight = float(sp["mass"].sum() * G)
    inflow = (np.abs(X[:, 1]) < 1e-9) & (np.abs(X[:, 0]) > NOZZLE / 2 + 1e-9)
    axis = np.c_[np.zeros(2), [0.15, 0.24]]

    def state(code, k):
        if code in sps:
            sp = sps[code]
            drag, pres = sp["drag"][k], sp["pressure"][k]
            return {
                "phi": sp["phi"][k][pq],
                "u": sp["u"][k][pv],
                "p": sp["p"][k][pp],
                "x": sp["x"][k],
                "drag": drag,
                "pres": pres,
                "force": drag + pres,
                "weight": sp["mass"] * G,
                "vp_new": sp["vp_new"][k],
            }
        mf = mfs[code]
        p, x = mf["p"][k], mf["x"][k]
        # -V_p grad p at the centre's triangle (MigFlow sums it over the disk's pieces)
        gx, gy = _grad(T, p, x)
        pres = -(math.pi * R**2) * np.c_[gx, gy]
        return {
            "phi": mf["phi"][k],
            "u": mf["u"][k],
            "p": p,
            "x": x,
            "drag": mf["force"][k] - pres,
            "pres": pres,
            "force": mf["force"][k],
            "weight": mf["mass"] * G,
            "vp_new": mf["vp_new"][k],
        }

    rows = []
    for k in range(steps):
        row = {"step": k + 1}
        for code in (*sps, *mfs):
            s = state(code, k)
            phi, u, p, x, w = s["phi"], s["u"], s["p"], s["x"], s["weight"].sum()
            top = float(x[:, 1].max() + R)
            bed = X[:, 1] < top - 2 * R
            p_axis = interp(T, p, axis)
            row[code] = {
                "bed_top_mm": 1e3 * top,
                "phi_bed_nodes": stats(phi[bed]),
                "phi_at_grains": stats(interp(T, phi, x)),
                "phi_inflow_nodes_mean": float(phi[inflow].mean()),
                "force_y_over_weight": float(s["force"][:, 1].sum() / w),
                "drag_y_over_weight": float(s["drag"][:, 1].sum() / w),
                "pressure_y_over_weight": float(s["pres"][:, 1].sum() / w),
                "p_inflow_mean_Pa": float(p[np.abs(X[:, 1]) < 1e-9].mean()),
                "dp_dy_above_bed_Pa_m": float((p_axis[1] - p_axis[0]) / (axis[1, 1] - axis[0, 1])),
                "grain_mean_vy": float(s["vp_new"][:, 1].mean()),
                "flux_u_m2_s": {f"{y:.2f}": line_flux(T, u[:, 1], y) for y in FLUX_LINES},
                "flux_phi_u_m2_s": {f"{y:.2f}": line_flux(T, phi * u[:, 1], y) for y in FLUX_LINES},
            }
            if code in mfs and k > 0:
                row[code]["law_check"] = _law_check(T, mfs[code], k, phi, u, s["drag"])
        rows.append(row)
    mf_phi0 = mf0["phi"][0]
    sp_phi0 = sp["phi"][0][pq]
    bed0 = X[:, 1] < float(mf0["x"][0][:, 1].max())
    diff = sp_phi0[bed0] - mf_phi0[bed0]
    # each law at the same state: the bed's mean porosity and the interstitial slip of the
    # inflow's mean superficial velocity (grains at rest)
    phi_m = float(sp_phi0[bed0].mean())
    U = V_IN * (WIDTH - NOZZLE) / WIDTH
    weight1 = math.pi * R**2 * RHO_P * G
    laws = {
        name: float(law(U / phi_m, phi_m) * U / phi_m / weight1)
        for name, law in (("sparge_di_felice", sparge_law), ("migflow", migflow_law))
    }
    return {
        "bed_weight_per_width_Pa": bed_weight / WIDTH,
        "bed_weight_N_per_m": bed_weight,
        "inflow_flux_m2_s": V_IN * (WIDTH - NOZZLE),
        "hele_shaw_dp_dy_Pa_m": 12 * MU * U / GAP**2,
        "hydrostatic_dp_dy_Pa_m": -RHO * G,
        "drag_over_weight_at_mean_phi_and_U_over_phi": {"phi": phi_m, "U": U, **laws},
        "initial_porosity": {
            "packing_area_porosity": 1 - math.pi / (math.sqrt(3) / 2 * 9),
            "per_node_sparge_minus_migflow_in_bed": stats(diff),
            "abs_diff_mean": float(np.abs(diff).mean()),
            "sparge_bed_nodes": stats(sp_phi0[bed0]),
            "migflow_bed_nodes": stats(mf_phi0[bed0]),
        },
        "steps": rows,
    }


def _grad(T, p, x):
    import matplotlib.tri as mtri

    gx, gy = mtri.LinearTriInterpolator(T, p).gradient(x[:, 0], x[:, 1])
    return np.asarray(gx.filled(0.0)), np.asarray(gy.filled(0.0))


def _law_check(T, mf, k, phi, u, drag):
    """Median of MigFlow's D_y over gamma(|w^n|, c) w_y^{n+1}, for the two readings of u."""
    x = mf["x"][k]
    c = interp(T, phi, x)
    un = np.c_[interp(T, mf["u_old"][k][:, 0], x), interp(T, mf["u_old"][k][:, 1], x)]
    u1 = np.c_[interp(T, u[:, 0], x), interp(T, u[:, 1], x)]
    vn, v1 = mf["vp"][k], mf["vp_new"][k]
    sel = (c < 0.9) & np.isfinite(c)
    out = {}
    for name, div in (("u_superficial_slip_u/c-v", c[:, None]), ("slip_u-v", 1.0)):
        wn = np.linalg.norm(un / div - vn, axis=1)
        pred = migflow_law(wn, c) * (u1 / div - v1)[:, 1]
        ratio = drag[sel, 1] / pred[sel]
        out[name] = {
            "median_ratio": float(np.median(ratio)),
            "p10_p90": [float(q) for q in np.percentile(ratio, [10, 90])],
        }
    return out


def table(res: dict, codes) -> str:
    lines = [
        f"bed weight {res['bed_weight_N_per_m']:.2f} N/m = {res['bed_weight_per_width_Pa']:.0f} Pa "
        f"over the width; inflow flux {res['inflow_flux_m2_s']:.4f} m^2/s; Hele-Shaw dp/dy "
        f"{res['hele_shaw_dp_dy_Pa_m']:.2f} Pa/m at the mean superficial inflow",
        "drag / weight of one grain at the bed's mean porosity and slip U/phi: "
        + json.dumps(res["drag_over_weight_at_mean_phi_and_U_over_phi"]),
    ]
    ip = res["initial_porosity"]
    for name in ("sparge_bed_nodes", "migflow_bed_nodes", "per_node_sparge_minus_migflow_in_bed"):
        lines.append(f"initial porosity, {name}: {ip[name]}")
    lines.append(f"packing's area porosity {ip['packing_area_porosity']:.4f}")
    head = (
        f"{'step':>4} {'code':>16} {'phi_bed':>7} {'phi_g':>6} {'phi_in':>6} {'F/W':>6} "
        f"{'D/W':>6} {'P/W':>6} {'p_in':>6} {'dp/dy':>6} {'vy_g':>7} | flux u at y = "
        + " ".join(f"{y:.2f}" for y in FLUX_LINES)
        + " | flux phi u"
    )
    lines.append(head)
    for row in res["steps"]:
        for code in codes:
            r = row[code]
            lines.append(
                f"{row['step']:4d} {code:>16} {r['phi_bed_nodes']['mean']:7.4f} "
                f"{r['phi_at_grains']['mean']:6.4f} {r['phi_inflow_nodes_mean']:6.4f} "
                f"{r['force_y_over_weight']:6.3f} "
                f"{r['drag_y_over_weight']:6.3f} {r['pressure_y_over_weight']:6.3f} "
                f"{r['p_inflow_mean_Pa']:6.1f} {r['dp_dy_above_bed_Pa_m']:6.2f} "
                f"{r['grain_mean_vy']:+7.4f} | "
                + " ".join(f"{q:.4f}" for q in r["flux_u_m2_s"].values())
                + " | "
                + " ".join(f"{q:.4f}" for q in r["flux_phi_u_m2_s"].values())
            )
            lc = r.get("law_check")
            if lc:
                lines.append(
                    f"{'':21}D_y / MigFlow's law: "
                    + "; ".join(f"{k} {v['median_ratio']:.3f}" for k, v in lc.items())
                )
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--out", default="bench/results/bubbling_bed_drag_compare.json")
    ap.add_argument("--keep-every", type=int, default=1, help="JSON: every Nth step (and step 1)")
    ap.add_argument(
        "--sparge-inflow",
        default="1.71,0.857",
        help="sparge's superficial inflows (m/s), comma-separated; 0.857 = 1.71 times MigFlow's "
        "porosity at its inflow nodes (0.501 at step 1): MigFlow's superficial inflow",
    )
    ap.add_argument("--migflow-side", nargs=3, metavar=("MSH", "NPZ", "INFLOW"), help="internal")
    args = ap.parse_args()
    if args.migflow_side:
        migflow_side(args.steps, *args.migflow_side)
        return
    msh = Path("/tmp/bbdrag_sparge.msh")
    load = [os.getloadavg()]
    t0 = time.process_time()
    sps = {}
    for v in (float(x) for x in args.sparge_inflow.split(",")):
        sps["sparge" if v == V_IN else f"sparge_{v:g}"] = sparge_side(args.steps, msh, v)
        load.append(os.getloadavg())
    sp = sps["sparge"]
    t_sp = time.process_time() - t0
    env = dict(os.environ, MKL_NUM_THREADS="1", OMP_NUM_THREADS="1")
    python = str(HERE / ".migflow-venv" / "bin" / "python")
    mfs = {}
    for inflow in ("example", "over_phi"):
        npz = Path(f"/tmp/bbdrag_migflow_{inflow}.npz")
        cmd = [python, __file__, "--steps", str(args.steps), "--migflow-side", str(msh)]
        cmd += [str(npz), inflow]
        subprocess.run(cmd, check=True, env=env, cwd=HERE, stdout=subprocess.DEVNULL)
        mfs[f"migflow_{inflow}"] = dict(np.load(npz))
        load.append(os.getloadavg())
    res = analyse(sps, mfs, args.steps)
    res["sparge"] = {"hele_shaw_gap": sp["hele_shaw_gap"], "drag_in_tau": sp["drag_in_tau"]}
    res["loadavg"] = load
    res["sparge_cpu_s"] = t_sp
    print(table(res, (*sps, *mfs)))
    res["steps"] = [r for r in res["steps"] if r["step"] == 1 or r["step"] % args.keep_every == 0]
    with open(args.out, "w") as fh:
        json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()

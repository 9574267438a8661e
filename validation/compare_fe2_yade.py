#!/usr/bin/env python3
"""femxdem's FE² against YADE's FEMxDEM (Guo & Zhao: escript + YADE) with the same REV: the macro
curves compared within tolerances fixed before the runs.

    .venv/bin/python validation/compare_fe2_yade.py [--quick] [--reuse] [--no-exact-rate]

The problem: examples/fe2_biaxial_yade_rev.json, YADE FEMxDEM's biaxialSmooth (smooth platens, the
middle of the bottom fixed, a lateral pressure sigma0, the top pushed down by 1e-3 of the height per
load step) on a 1 x 2 specimen of Q8 elements with 2 x 2 Gauss points, to 3 % axial strain.
- femxdem: `femxdem fe2` on that problem (mesh, seed and steps set per run), run the way YADE's
  FEMxDEM runs: YADE's contact law ("clip_tension": false, "torque_arm": "contact_point"), each
  evaluation's increment in max(1e5 max|dL|, 2) DEM steps ("strain_steps", simDEM.shear2D's rule),
  the contact-stiffness tangent keeping kt on sliding contacts (YADE's getStressAndTangent), Newton
  stopped at |du_k| <= 1e-2 |u_k - u_n| (msFEM2D's rtol).
- YADE: msFEM2D and simDEM as installed (nothing of YADE is committed), driven by the installed
  biaxialSmooth.py copied and patched at run time: Python 3 (file -> open), the geometry, pressure,
  mesh and steps of the problem, a pool of 2 processes, and in place of the example's post-processing
  a record of each step (per-Gauss-point stress, the top reaction, the area, Newton's iterations and
  times). Its RVE is femxdem's packing of the same run (yade_scripts/fe2_rve.py: the same discs,
  contacts, velocities and law as the REV cross-validation); YADE's stresses are per unit volume of
  a cell of depth d, so the driver's pressure is sigma0/d and its stresses and forces are read times d.
- Measured in both codes the same way: the axial stress -R_top/W (R_top: the sum over the top nodes
  of the internal forces, femxdem's reaction.csv; in YADE the right-hand side of a LinearPDE with
  X = stress on the current mesh, summed over the top nodes), the volumetric strain (current area
  over the initial one, minus 1, from the Gauss rule on the current mesh), Newton's linear solves
  per step (YADE's "iterations" + 1: its trial solve is not counted by msFEM2D), the per-Gauss-point
  Cauchy stress at steps 1, 5 and 10 (points matched by their reference coordinates) and the wall
  time of each run (both on the 2 cores).

Full mode: 5 packings (seeds 1-5) at 32 points and seed 1 at 128 points (2 x 4 and 4 x 8 Q8), 30 steps,
in both codes; femxdem's own defaults (its law, the equilibrium protocol, the condensed tangent,
Newton on the residual) on seed 1 at 32 points, to show what they change. Writes
validation/FE2_YADE_REPORT.md and validation/figures/fe2_yade_*.png. --quick: 32 points, seed 1,
5 steps, report and figures into validation/out/fe2_yade/quick/. Exits 1 when a verdict fails.
--reuse reads a finished YADE run instead of running it again when the RVE rebuilt from femxdem's
(re-prepared, deterministic) packing has the same parameters and the run's driver and modules are
those that would run now; femxdem always runs. --no-exact-rate leaves out the YADE variant that
measures the velGrad lag.
"""
import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
import bench_fe2_vs_yade as yb  # noqa: E402  (YADE's module folder, environment, patching, timed runs)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
EXAMPLE = os.path.join(ROOT, "examples", "fe2_biaxial_yade_rev.json")
RVE_SCRIPT = os.path.join(ROOT, "yade_scripts", "fe2_rve.py")
OUT = os.path.join(ROOT, "validation", "out", "fe2_yade")
THREADS = 2
YADE_ITER_MAX = 100  # biaxialSmooth.py's prob.solve(iter_max=100); msFEM2D goes on after it, unconverged

# The tolerances, fixed before any run (the report states them):
TOL_FIRST = 0.01      # the first step's top reaction, relative
TOL_CURVE = 0.03      # the axial stress at every step up to YADE's peak, relative
TOL_PEAK = 0.03       # the peak axial stress, relative
POST_SE = 2.0         # post-peak: femxdem's mean within YADE's mean +- 2 combined SE at each step ...
POST_OUTSIDE = 0.1    # ... but for at most this fraction of the post-peak steps (2 SE leaves 1 in 20 out by chance)
MIN_PACKINGS = 5
STRESS_STEPS = (1, 5, 10)
REUSE = False  # --reuse (see yade_run)


def log(msg):
    print("compare_fe2_yade: " + msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------- femxdem
def problem(cells, seed, steps, own=False):
    """The example with the mesh, seed and steps of a run (the top displacement per step kept); with
    own=True femxdem's defaults instead of YADE's ways (law, protocol, tangent, Newton)."""
    p = common.load_scene(EXAMPLE)
    p["mesh"]["rectangle"]["cells"] = list(cells)
    rev = p["material"]["rev"]
    rev["sample"]["seed"] = seed
    per_step = None
    for d in p["dirichlet"]:
        if d["on"] == "top":
            per_step = d["uy"] / p["steps"]
            d["uy"] = per_step * steps
    p["steps"] = steps
    if own:
        for k in ("contact", "protocol", "tangent"):
            rev.pop(k)
        rev["accept_unsettled"] = True
        p["newton"] = {"max_iterations": 100, "residual_rtol": 1e-2, "residual_atol": 1e-6, "increment_rtol": 1e-6}
    p["description"] = "compare_fe2_yade: %s, %d x %d cells, seed %d, %d steps%s" % (
        os.path.basename(EXAMPLE), cells[0], cells[1], seed, steps, ", femxdem's defaults" if own else "")
    return p


def timed(cmd, logf, cwd, env_or_timeout, load_file, **kw):
    """yb.run with the 1-minute load average at the start and at the end, kept in `load_file`
    (the timings include whatever else ran on the machine)."""
    start = os.getloadavg()[0]
    rc, wall = yb.run(cmd, logf, cwd, env_or_timeout, **kw)
    with open(load_file, "w") as fh:
        json.dump({"start": start, "end": os.getloadavg()[0]}, fh)
    return rc, wall


def load_of(load_file):
    """The load averages a run recorded, as "a / b", or "not recorded"."""
    try:
        with open(load_file) as fh:
            l = json.load(fh)
        return "%.1f / %.1f" % (l["start"], l["end"])
    except (OSError, ValueError, KeyError):
        return "not recorded"


def failure_line(logf):
    """femxdem's failure message from its log, without the residual history and the resume hint."""
    lines = [l for l in open(logf, errors="replace").read().splitlines() if l.startswith("femxdem: ")]
    if not lines:
        return yb.tail(logf, 3)
    m = lines[-1]
    m = re.sub(r" \(residuals [^)]*\)", "", m)
    return m.split("; the last good checkpoint")[0]


def femxdem_run(out, cells, seed, steps, own=False):
    ng = 4 * cells[0] * cells[1]
    name = "femxdem%s_%dgp_s%d_%d" % ("_own" if own else "", ng, seed, steps)
    d = os.path.join(out, name)
    f = d + ".json"
    common.write_scene(problem(cells, seed, steps, own), f)
    log("femxdem%s, %d Gauss points, seed %d, %d steps" % (" (own defaults)" if own else "", ng, seed, steps))
    rc, wall = timed([BIN, "fe2", f, "--out", d, "--threads", str(THREADS)], d + ".log", ROOT, None, d + ".load.json",
                     timeout=3600)
    error = None
    if rc != 0:
        # The run with femxdem's defaults is reported as far as it went; the runs compared must finish.
        if not own or not os.path.isfile(os.path.join(d, "reaction.csv.part")):
            raise RuntimeError("femxdem failed (exit %s):\n%s" % (rc, yb.tail(d + ".log")))
        error = failure_line(d + ".log")
    ext = "" if rc == 0 else ".part"
    top = [x for x in common.read_csv(os.path.join(d, "reaction.csv" + ext)) if x["tag"] == "top"]
    gauss = {}
    for x in common.read_csv(os.path.join(d, "gauss.csv" + ext)):
        gauss.setdefault(int(x["step"]), []).append(x)
    top = [x for x in top if int(x["step"]) in gauss and len(gauss[int(x["step"])]) == ng]
    steps_rec = []
    for k, row in enumerate(top):
        pts = gauss[k]
        sig, area = [], 0.0
        for g in pts:
            F = [float(g[c]) for c in ("F11", "F12", "F21", "F22")]
            P = [float(g[c]) for c in ("P11", "P12", "P21", "P22")]
            J = F[0] * F[3] - F[1] * F[2]
            # sigma = P F^T / J, symmetrised as YADE's msFEM2D does
            s = [(P[0] * F[0] + P[1] * F[1]) / J, (P[0] * F[2] + P[1] * F[3]) / J,
                 (P[2] * F[0] + P[3] * F[1]) / J, (P[2] * F[2] + P[3] * F[3]) / J]
            s[1] = s[2] = 0.5 * (s[1] + s[2])
            sig.append({"x": float(g["x"]), "y": float(g["y"]), "s": s})
            area += J
        steps_rec.append({"step": k, "reaction_y": float(row["reaction_y"]), "solves": int(row["newton_iters"]),
                          "wall_s": float(row["wall_s"]), "j_mean": area / len(pts), "points": sig})
    return {"code": "femxdem", "ng": ng, "seed": seed, "dir": d, "wall": wall, "steps": steps_rec, "error": error,
            "packing": os.path.join(d, "packings", "seed_%d.json" % seed)}


# ---------------------------------------------------------------------------------------------- YADE
def yade_rve(out, packing, seed):
    """The RVE of femxdem's packing (yade_scripts/fe2_rve.py), rebuilt for every run. Returns its
    folder, its parameters and whether they equal those of the RVE the folder held before (the
    same packing made the same RVE: a finished YADE run on it may be reused, see yade_run)."""
    d = os.path.join(out, "rve_s%d" % seed)
    f = os.path.join(d, "rve_params.json")
    before = json.load(open(f)) if os.path.isfile(f) else None
    if os.path.isdir(d):
        shutil.rmtree(d)
    rc, _ = yb.run(["yade", "-n", "-x", RVE_SCRIPT, packing, d], d + ".log", ROOT, timeout=300)
    if rc != 0:
        raise RuntimeError("fe2_rve.py failed (exit %s):\n%s" % (rc, yb.tail(d + ".log")))
    now = json.load(open(f))
    # The same RVE: every parameter both records have is equal (a later fe2_rve.py may record
    # more measurements of it), the ones that make it among them.
    core = ("packing", "n", "depth", "dt", "kn", "kt", "damping_ratio (betan)", "mu", "sigma0", "contacts", "cell")
    same = before is not None and all(k in before and k in now for k in core) and \
        all(before[k] == now[k] for k in before.keys() & now.keys())
    return d, now, same


# Replaces the example's per-step post-processing (void ratio, fabric, Gauss files, VTK): what the
# comparison reads, and YADE's own top force (its projection of the Gauss stresses) for reference.
RECORD = r'''
	_dom = prob.getDomain()
	_sig = prob.getCurrentStress()
	_rec(t, _dom, _sig, forceTop, _solve_s, time.time() - _t_step)
'''

HEAD = r'''
import json as _json
from esys.escript.linearPDEs import LinearPDE as _LinearPDE
_out = open('fe2_steps.jsonl', 'w')
_X0 = [list(p) for p in Function(mydomain).getX().toListOfTuples()]
def _rec(step, dom, sig, force_top, solve_s, step_s):
	# The top reaction: the internal forces int sigma : grad N on the current mesh (the right-hand
	# side of a PDE with X = sigma), summed over the top nodes.
	pde = _LinearPDE(dom, numEquations=2, numSolutions=2)
	pde.setValue(X=sig)
	rhs = pde.getRightHandSide().toListOfTuples()
	xn = dom.getX()
	top = whereZero(xn[1] - sup(xn[1])).toListOfTuples()
	ry = sum(r[1] for r, m in zip(rhs, top) if m > 0.5)
	area = integrate(Scalar(1.0, Function(dom)))
	s = [[v[0][0], v[0][1], v[1][0], v[1][1]] for v in sig.toListOfTuples()]
	_out.write(_json.dumps({'step': step, 'reaction_y': ry, 'force_top_y': float(force_top[1]), 'area': area,
		'solve_s': solve_s, 'step_s': step_s, 'x0': _X0 if step == 0 else None, 'stress': s}) + '\n')
	_out.flush()
_rec(0, mydomain, stress, forceTop, 0.0, 0.0)
'''


def yade_driver(cells, steps, p):
    """biaxialSmooth.py as installed, patched to the problem: geometry, pressure (sigma0/depth), top
    displacement per step, mesh, pool, steps, and the record in place of its post-processing."""
    src = yb.read(os.path.join(yb.YADE_EXAMPLES, "biaxialSmooth.py"))
    lx, ly = p["size"]
    return yb.patch(src, [
        ("fout = file(", "fout = open("),
        ("vel = -0.0001\n", "vel = %r\n" % p["top_per_step"]),
        ("confining = -1.e5\n", "confining = %r\n" % (-p["sigma0"] / p["depth"])),
        ("lx = 0.05\n", "lx = %r\n" % lx),
        ("ly = 0.1\n", "ly = %r\n" % ly),
        ("nx = 8\n", "nx = %d\n" % cells[0]),
        ("ny = 16\n", "ny = %d\n" % cells[1]),
        ("nump = 16\n", "nump = %d\n" % THREADS),
        ("fout.write('0 ' + str(forceTop[1]) + ' ' + str(lengthTop) + '\\n')\n",
         "fout.write('0 ' + str(forceTop[1]) + ' ' + str(lengthTop) + '\\n')\n" + HEAD),
        ("while t < 100:  # apply 100 load steps\n", "while t < %d:\n\t_t_step = time.time()\n" % steps),
        ("\tdu = prob.solve(iter_max=100)  # get solution: nodal displacement\n",
         "\t_t_solve = time.time()\n\tdu = prob.solve(iter_max=%d)  # get solution: nodal displacement\n"
         "\t_solve_s = time.time() - _t_solve\n" % YADE_ITER_MAX),
        ("\tvR = prob.getLocalVoidRatio()\n", RECORD),
        ("\tfabric = prob.getLocalFabric()\n", ""),
        ("\tstrain = prob.getCurrentStrain()\n", ""),
        ("\tsaveGauss2D(name='./result/gauss/time_' + str(t) + '.dat', strain=strain, stress=stress, fabric=fabric)\n", ""),
        ("\tvolume_strain = trace(strain)\n", ""),
        ("\tdev_strain = symmetric(strain) - volume_strain * k / dim\n", ""),
        ("\tshear = sqrt(2 * inner(dev_strain, dev_strain))\n", ""),
        ('\tsaveVTK("./result/vtk/biaxialSmooth_%d.vtu" % t, disp=disp, shear=shear, e=vR)\n', ""),
        ("prob.getCurrentPacking(pos=(), time=t, prefix='./result/packing/')\n", ""),
        ("prob.exitSimulation()\n", "prob.exitSimulation()\nprob._MultiScale__pool.join()\n"),
    ], "biaxialSmooth.py")


# simDEM.shear2D sets cell.velGrad, which YADE applies at the end of the next step: the first DEM
# step of an evaluation runs at the rate of the evaluation that made its starting scene (none for
# the RVE as built: 1/ns of the first increment is lost). The "exact_rate" variant makes the rate
# act at once with one step at dt = 0 (which moves nothing), to measure what that costs.
FLUSH = ("\tOmega().cell.velGrad = dstrain / (ns * Omega().dt)\n",
         "\tOmega().cell.velGrad = dstrain / (ns * Omega().dt)\n"
         "\t_dt = Omega().dt\n\tOmega().dt = 0.0\n\tOmega().step()\n\tOmega().dt = _dt\n")


def yade_modules(variant):
    m = yb.yade_modules("shipped")
    if variant == "exact_rate":
        head, sep, rest = m["simDEM.py"].partition("def shear2D(param):")
        body, sep2, after = rest.partition("def shear3D(param):")
        m["simDEM.py"] = head + sep + yb.patch(body, [FLUSH], "simDEM.shear2D") + sep2 + after
    elif variant != "shipped":
        raise ValueError(variant)
    return m


def reusable(d, files, steps):
    """Whether the YADE run in d finished (every step recorded, its Newton reports, exit 0) from
    exactly the driver and modules `files` ({name: text}) that would run now."""
    try:
        if yb.read(os.path.join(d, "exit_code")).strip() != "0":
            return False
        if any(yb.read(os.path.join(d, n)) != t for n, t in files.items()):
            return False
        recs = [ln for ln in yb.read(os.path.join(d, "fe2_steps.jsonl")).splitlines() if ln.strip()]
        return len(recs) == steps + 1
    except OSError:
        return False


def yade_run(out, rve_dir, rve, cells, seed, steps, p, variant="shipped", same_rve=False):
    """One YADE FEMxDEM run in out/yade[_variant]_<ng>gp_s<seed>_<steps>/. With --reuse, a
    finished run there is read instead of run again when its RVE is the one just rebuilt
    (`same_rve`) and its driver and modules are those that would run now."""
    ng = 4 * cells[0] * cells[1]
    d = os.path.join(out, "yade%s_%dgp_s%d_%d" % ("" if variant == "shipped" else "_" + variant, ng, seed, steps))
    files = dict(yade_modules(variant), **{"biaxial.py": yade_driver(cells, steps, dict(p, depth=rve["depth"]))})
    logf = os.path.join(d, "yade.log")
    if REUSE and same_rve and reusable(d, files, steps):
        log("YADE FEMxDEM (%s), %d Gauss points, seed %d, %d steps: reusing %s" % (variant, ng, seed, steps, d))
        # Its wall time: from the driver's writing to the log's last line.
        wall = os.path.getmtime(logf) - os.path.getmtime(os.path.join(d, "biaxial.py"))
    else:
        if os.path.isdir(d):
            shutil.rmtree(d)
        os.makedirs(d)
        for name, text in files.items():
            with open(os.path.join(d, name), "w") as f:
                f.write(text)
        shutil.copy(os.path.join(rve_dir, "0.yade.gz"), d)
        log("YADE FEMxDEM (%s), %d Gauss points, seed %d, %d steps" % (variant, ng, seed, steps))
        rc, wall = timed(["yade", "-n", "-x", "biaxial.py"], logf, d, yb.yade_env(d), os.path.join(d, "load.json"),
                         timeout=7200)
        with open(os.path.join(d, "exit_code"), "w") as f:
            f.write("%s\n" % rc)
        if rc != 0:
            raise RuntimeError("YADE FEMxDEM failed (exit %s):\n%s" % (rc, yb.tail(logf, 15)))
    text = yb.read(logf)
    import re
    its = [int(x) for x in re.findall(r"Convergence reached after (\d+) iteration", text)]
    recs = [json.loads(ln) for ln in yb.read(os.path.join(d, "fe2_steps.jsonl")).splitlines() if ln.strip()]
    if len(recs) != steps + 1 or len(its) != steps:
        raise RuntimeError("YADE FEMxDEM: %d records and %d Newton reports for %d steps" % (len(recs), len(its), steps))
    depth = rve["depth"]
    x0 = recs[0]["x0"]
    area0 = recs[0]["area"]
    steps_rec = []
    for k, r in enumerate(recs):
        pts = [{"x": x[0], "y": x[1], "s": [depth * v for v in s]} for x, s in zip(x0, r["stress"])]
        steps_rec.append({"step": k, "reaction_y": depth * r["reaction_y"], "force_top_y": depth * r["force_top_y"],
                          "solves": 0 if k == 0 else its[k - 1] + 1, "iterations": 0 if k == 0 else its[k - 1],
                          "wall_s": r["solve_s"], "step_s": r["step_s"], "j_mean": r["area"] / area0, "points": pts})
    return {"code": "yade", "variant": variant, "ng": ng, "seed": seed, "dir": d, "wall": wall, "steps": steps_rec}


# ---------------------------------------------------------------------------------------------- measures
def axial(run, width):
    """Axial stress (compression positive) -R_top/W per step."""
    return [-s["reaction_y"] / width for s in run["steps"]]


def volumetric(run):
    return [s["j_mean"] - 1.0 for s in run["steps"]]


PEAK_WINDOW = 3  # the peak: the first maximum that the next 3 steps do not exceed


def peak_of(curve):
    """(step, value) of the curve's peak: its first maximum that none of the next PEAK_WINDOW steps
    exceeds, where the curve first softens (a packing's curve may harden again later, in the chaotic
    post-peak part); the last step when there is none."""
    for k in range(1, len(curve) - PEAK_WINDOW):
        if all(curve[k] >= curve[j] for j in range(k + 1, k + 1 + PEAK_WINDOW)) and curve[k] >= max(curve[:k]):
            return k, curve[k]
    k = max(range(len(curve)), key=lambda i: curve[i])
    return k, curve[k]


def rel(a, b):
    return abs(a - b) / abs(b)


def point_stress_diff(f, y, step):
    """Max over Gauss points of |sigma_f - sigma_y| / |sigma_y| (Frobenius), points matched by their
    reference coordinates; None when the step was not run."""
    if step >= len(f["steps"]) or step >= len(y["steps"]):
        return None
    yp = {(round(p["x"], 9), round(p["y"], 9)): p["s"] for p in y["steps"][step]["points"]}
    worst, n = 0.0, 0
    for p in f["steps"][step]["points"]:
        key = (round(p["x"], 9), round(p["y"], 9))
        if key not in yp:
            raise RuntimeError("Gauss point (%g, %g) of femxdem has no YADE point" % key)
        s, t = p["s"], yp[key]
        worst = max(worst, math.sqrt(sum((a - b) ** 2 for a, b in zip(s, t))) / math.sqrt(sum(b * b for b in t)))
        n += 1
    if n != len(yp):
        raise RuntimeError("%d femxdem points against %d YADE points" % (n, len(yp)))
    return worst


def verdict(ok):
    return "PASS" if ok else "FAIL"


def pair_checks(f, y, width, quick):
    """The per-run verdicts of one femxdem/YADE pair: (rows, peak info)."""
    sf, sy = axial(f, width), axial(y, width)
    n = min(len(sf), len(sy))
    rows = []
    what = "%d points, seed %d" % (f["ng"], f["seed"])
    d1 = rel(f["steps"][1]["reaction_y"], y["steps"][1]["reaction_y"])
    rows.append(("first step's top reaction", what, "%.2f %%" % (100 * d1), "%g %%" % (100 * TOL_FIRST), verdict(d1 <= TOL_FIRST)))
    ky, py = peak_of(sy[:n])
    kf, pf = peak_of(sf[:n])
    upto = ky if ky < n - 1 else n - 1
    worst = max(rel(sf[k], sy[k]) for k in range(1, upto + 1))
    where = "steps 1-%d (YADE's peak at step %d)" % (upto, ky) if ky < n - 1 else "steps 1-%d (no peak within them)" % upto
    rows.append(("axial stress up to the peak", "%s, %s" % (what, where), "max %.2f %%" % (100 * worst),
                 "%g %%" % (100 * TOL_CURVE), verdict(worst <= TOL_CURVE)))
    dp = rel(pf, py)
    label = "peak axial stress" if ky < n - 1 else "largest axial stress (no peak within the steps run)"
    rows.append((label, "%s: femxdem %.4f at step %d, YADE %.4f at step %d" % (what, pf, kf, py, ky), "%.2f %%" % (100 * dp),
                 "%g %%" % (100 * TOL_PEAK), verdict(dp <= TOL_PEAK)))
    return rows, {"kf": kf, "pf": pf, "ky": ky, "py": py}


def post_peak(fs, ys, width):
    """femxdem's mean curve over packings against YADE's, after the later of the two mean peaks:
    (rows, per-step data)."""
    cf = [axial(r, width) for r in fs]
    cy = [axial(r, width) for r in ys]
    n = min(min(len(c) for c in cf), min(len(c) for c in cy))
    mf = [common.mean_std([c[k] for c in cf]) for k in range(n)]
    my = [common.mean_std([c[k] for c in cy]) for k in range(n)]
    kf, _ = peak_of([m[0] for m in mf])
    ky, _ = peak_of([m[0] for m in my])
    start = max(kf, ky) + 1
    data = []
    outside = 0
    for k in range(start, n):
        se = common.combined_se(mf[k], my[k])
        diff = mf[k][0] - my[k][0]
        inside = abs(diff) <= POST_SE * se
        outside += not inside
        data.append((k, mf[k][0], my[k][0], se, inside))
    steps = n - start
    ok = steps > 0 and outside <= POST_OUTSIDE * steps and len(fs) >= MIN_PACKINGS
    rows = [("post-peak mean axial stress", "%d packings, %d points, steps %d-%d (after the mean peaks: femxdem step %d, YADE step %d)"
             % (len(fs), fs[0]["ng"], start, n - 1, kf, ky),
             "%d of %d steps outside" % (outside, steps), "+-%g combined SE, at most %d %% of the steps outside"
             % (POST_SE, 100 * POST_OUTSIDE), verdict(ok))]
    return rows, {"mf": mf, "my": my, "start": start, "data": data}


def figures(pairs, band, own, exact, width, figdir, quick):
    plt = common.pyplot(log)
    if plt is None:
        return []
    files = []
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for (f, y), col in zip(pairs, ("C0", "C1", "C2", "C3", "C4", "C5", "C6")):
        e = [100 * 1e-3 * s["step"] for s in f["steps"]]
        ey = [100 * 1e-3 * s["step"] for s in y["steps"]]
        lab = "%d pts, seed %d" % (f["ng"], f["seed"])
        ax[0].plot(e, axial(f, width), "-", color=col, lw=1.2, label="femxdem, " + lab)
        ax[0].plot(ey, axial(y, width), "o", color=col, ms=3, mfc="none", label="YADE, " + lab)
        ax[1].plot(e, [100 * v for v in volumetric(f)], "-", color=col, lw=1.2)
        ax[1].plot(ey, [100 * v for v in volumetric(y)], "o", color=col, ms=3, mfc="none")
    if own is not None:
        e = [100 * 1e-3 * s["step"] for s in own["steps"]]
        ax[0].plot(e, axial(own, width), "k--", lw=1.0, label="femxdem's defaults, 32 pts, seed 1")
        ax[1].plot(e, [100 * v for v in volumetric(own)], "k--", lw=1.0)
    if exact is not None:
        e = [100 * 1e-3 * s["step"] for s in exact["steps"]]
        ax[0].plot(e, axial(exact, width), "x", color="0.4", ms=4, label="YADE, velGrad at once, 32 pts, seed 1")
    ax[0].set_xlabel("axial strain (%)")
    ax[0].set_ylabel(r"axial stress $-R_{top}/W$ / $\sigma_0$")
    ax[0].legend(fontsize=6.5)
    ax[1].set_xlabel("axial strain (%)")
    ax[1].set_ylabel("volumetric strain (%) (area / area$_0$ - 1)")
    common.save_figure(plt, fig, os.path.join(figdir, "fe2_yade_curves.png"), files)
    if band is not None:
        fig, ax = plt.subplots(figsize=(6, 4))
        n = len(band["mf"])
        e = [0.1 * k for k in range(n)]
        for key, lab, col in (("mf", "femxdem", "C0"), ("my", "YADE FEMxDEM", "C3")):
            m = [band[key][k][0] for k in range(n)]
            se = [band[key][k][1] / math.sqrt(band[key][k][2]) for k in range(n)]
            ax.plot(e, m, color=col, label="%s, mean of %d packings" % (lab, band[key][0][2]))
            ax.fill_between(e, [a - POST_SE * b for a, b in zip(m, se)], [a + POST_SE * b for a, b in zip(m, se)],
                            color=col, alpha=0.25, lw=0)
        ax.axvline(0.1 * band["start"], color="0.5", ls=":", lw=1)
        ax.set_xlabel("axial strain (%)")
        ax.set_ylabel(r"axial stress / $\sigma_0$ (bands: $\pm$2 SE)")
        ax.legend(fontsize=8)
        common.save_figure(plt, fig, os.path.join(figdir, "fe2_yade_band.png"), files)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    f, y = pairs[0]
    ax[0].plot([s["step"] for s in f["steps"][1:]], [s["solves"] for s in f["steps"][1:]], "o-", ms=3, label="femxdem")
    ax[0].plot([s["step"] for s in y["steps"][1:]], [s["solves"] for s in y["steps"][1:]], "s--", ms=3, label="YADE FEMxDEM")
    ax[0].set_xlabel("load step")
    ax[0].set_ylabel("linear solves per step (YADE: iterations + 1)")
    ax[0].set_title("%d points, seed %d" % (f["ng"], f["seed"]), fontsize=9)
    ax[0].legend(fontsize=8)
    for k, mk in zip(STRESS_STEPS, ("o", "s", "^")):
        if k >= len(f["steps"]) or k >= len(y["steps"]):
            continue
        yp = {(round(p["x"], 9), round(p["y"], 9)): p["s"] for p in y["steps"][k]["points"]}
        a = [-p["s"][3] for p in f["steps"][k]["points"]]
        b = [-yp[(round(p["x"], 9), round(p["y"], 9))][3] for p in f["steps"][k]["points"]]
        ax[1].plot(b, a, mk, ms=4, mfc="none", label="step %d" % k)
    lim = ax[1].get_xlim()
    ax[1].plot(lim, lim, "k-", lw=0.6)
    ax[1].set_xlabel(r"YADE $-\sigma_{yy}$ per Gauss point")
    ax[1].set_ylabel(r"femxdem $-\sigma_{yy}$ per Gauss point")
    ax[1].legend(fontsize=8)
    common.save_figure(plt, fig, os.path.join(figdir, "fe2_yade_newton_points.png"), files)
    return files


def fmt_pct(x):
    return "—" if x is None else "%.2f %%" % (100 * x)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="32 points, one packing, 5 steps; report into the out folder")
    ap.add_argument("--reuse", action="store_true",
                    help="read a finished YADE run instead of running it again when its RVE, driver and modules are "
                         "those of this run (femxdem, fast, always runs)")
    ap.add_argument("--no-exact-rate", action="store_true", help="leave out the YADE variant without the velGrad lag")
    a = ap.parse_args()
    global REUSE
    REUSE = a.reuse
    quick = a.quick
    t_start = time.time()
    if not os.path.isfile(BIN):
        sys.exit("compare_fe2_yade: %s missing: run cargo build --release" % BIN)
    out = os.path.join(OUT, "quick") if quick else OUT
    os.makedirs(out, exist_ok=True)
    figdir = out if quick else os.path.join(ROOT, "validation", "figures")
    report = os.path.join(out if quick else os.path.join(ROOT, "validation"), "FE2_YADE_REPORT.md")
    ex = common.load_scene(EXAMPLE)
    size = ex["mesh"]["rectangle"]["size"]
    width = size[0]
    per_step = [d["uy"] for d in ex["dirichlet"] if d["on"] == "top"][0] / ex["steps"]
    p = {"size": size, "top_per_step": per_step, "sigma0": ex["pressure"][0]["value"]}
    steps = 5 if quick else ex["steps"]
    runs = [((2, 4), 1)] if quick else [((2, 4), s) for s in range(1, MIN_PACKINGS + 1)] + [((4, 8), 1)]
    pairs, rves = [], {}
    for cells, seed in runs:
        f = femxdem_run(out, cells, seed, steps)
        if seed not in rves:
            rves[seed] = yade_rve(out, f["packing"], seed)
        y = yade_run(out, rves[seed][0], rves[seed][1], cells, seed, steps, p, same_rve=rves[seed][2])
        pairs.append((f, y))
    own = exact = None
    if not quick:
        own = femxdem_run(out, (2, 4), 1, steps, own=True)
        if not a.no_exact_rate:
            exact = yade_run(out, rves[1][0], rves[1][1], (2, 4), 1, steps, p, variant="exact_rate", same_rve=rves[1][2])

    rows, peaks = [], {}
    for f, y in pairs:
        r, pk = pair_checks(f, y, width, quick)
        rows += r
        peaks[(f["ng"], f["seed"])] = pk
    band = None
    if not quick:
        fs = [f for f, _ in pairs if f["ng"] == 32]
        ys = [y for f, y in pairs if f["ng"] == 32]
        r, band = post_peak(fs, ys, width)
        rows += r
    else:
        rows.append(("post-peak mean axial stress", "not run: --quick runs one packing for 5 steps", "—", "—", "—"))
    failed = [r for r in rows if r[4] == "FAIL"]
    files = figures(pairs, band, own, exact, width, figdir, quick)
    write_report(report, quick, pairs, rows, band, own, exact, rves, width, steps, files, time.time() - t_start)
    print("compare_fe2_yade: %d verdicts, %d FAIL -> %s" % (sum(r[4] in ("PASS", "FAIL") for r in rows), len(failed), report))
    sys.exit(1 if failed else 0)


def write_report(path, quick, pairs, rows, band, own, exact, rves, width, steps, files, seconds):
    ver = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libyade"], capture_output=True, text=True).stdout.strip()
    esc = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "python3-escript"], capture_output=True, text=True).stdout.strip()
    rve = rves[1][1]
    L = []
    w = L.append
    w("# femxdem's FE² against YADE's FEMxDEM with the same REV")
    w("")
    w("Generated by `validation/compare_fe2_yade.py%s` on %s (%s, 2 cores), YADE %s, escript %s; %.0f s of wall time in all."
      % (" --quick" if quick else "", time.strftime("%Y-%m-%d"), common.cpu_model(), ver, esc, seconds))
    w("")
    w("## The problem, and how each code runs it")
    w("")
    w("`examples/fe2_biaxial_yade_rev.json`: YADE FEMxDEM's biaxialSmooth on a %g × %g specimen, Q8 elements with 2 × 2 "
      "Gauss points, smooth platens (the middle of the bottom fixed), a lateral pressure σ0 = 1, the top pushed down by 1e-3 "
      "of the height per load step, %d steps. Every Gauss point starts from the same femxdem packing of %d discs (prepared "
      "by the femxdem run, one per seed), in both codes." % (width, 2 * width, steps, rve["n"]))
    w("")
    w("- **YADE**: msFEM2D and simDEM as installed; the installed biaxialSmooth.py copied and patched at run time (Python 3, "
      "the problem's geometry, pressure, mesh and steps, a pool of 2 processes, a per-step record in place of its "
      "post-processing). Its RVE is femxdem's packing (`yade_scripts/fe2_rve.py`): %d contacts, kn = %g, kt = %g, "
      "betan = %g, μ = %g, dt = %.6g, FrictViscoMat with CundallStrackVisco, NewtonIntegrator(damping = 0). YADE's "
      "stresses are per unit volume of a cell of depth d = %.6g: the driver applies σ0/d and its stresses and forces are "
      "read times d (the FE problem is linear in the stress scale)."
      % (rve["contacts"], rve["kn"], rve["kt"], rve["damping_ratio (betan)"], rve["mu"], rve["dt"], rve["depth"]))
    w("- **femxdem**: `femxdem fe2 --threads 2` run the way YADE's FEMxDEM runs: YADE's law (`\"clip_tension\": false`, "
      "`\"torque_arm\": \"contact_point\"`), each evaluation's increment in max(⌊1e5 max|ΔL|⌋, 2) DEM steps "
      "(`\"protocol\": {\"strain_steps\": ...}`, ΔL = (F − F_c) F_c⁻¹), the contact-stiffness tangent keeping kt on "
      "sliding contacts (`\"sliding\": \"keep_kt\"`), Newton stopped at ‖δu_k‖ ≤ 1e-2 ‖u_k − u_n‖ "
      "(`\"displacement_rtol\": 1e-2`, every residual test off).")
    w("- **Measured the same way in both**: the axial stress −R_top/W (R_top: the internal forces summed over the top nodes; "
      "in YADE the right-hand side of a LinearPDE with X = σ on the current mesh), the volumetric strain (current area / "
      "initial area − 1, by the Gauss rule on the current mesh), linear solves per step (YADE's reported iterations + 1: "
      "msFEM2D does not count its trial solve), the Cauchy stress at each Gauss point (matched by reference coordinates).")
    w("")
    w("## Tolerances, fixed before the runs")
    w("")
    w("- the first step's top reaction within %g %%;" % (100 * TOL_FIRST))
    w("- the axial stress within %g %% at every step up to YADE's peak;" % (100 * TOL_CURVE))
    w("- the peak axial stress within %g %% (the peak: the first maximum that none of the next %d steps exceeds, "
      "where the curve first softens);" % (100 * TOL_PEAK, PEAK_WINDOW))
    w("- post-peak (chaotic): over %d packings at 32 points, femxdem's mean axial stress within ± %g combined standard errors "
      "of YADE's mean, at all but %d %% of the steps after the later of the two mean peaks."
      % (MIN_PACKINGS, POST_SE, 100 * POST_OUTSIDE))
    w("")
    w("## Verdicts")
    w("")
    w("| check | run | measured | tolerance | verdict |")
    w("|---|---|---|---|---|")
    for r in rows:
        w("| %s |" % " | ".join(r))
    w("")
    for f, y in pairs[:1] + [pr for pr in pairs if pr[0]["ng"] != 32]:
        sf, sy = axial(f, width), axial(y, width)
        vf, vy = volumetric(f), volumetric(y)
        w("## Curves: %d points, seed %d" % (f["ng"], f["seed"]))
        w("")
        w("| step | axial strain | femxdem −R/W | YADE −R/W | difference | YADE's projected top force / W | femxdem ε_v | YADE ε_v "
          "| femxdem solves | YADE solves |")
        w("|---|---|---|---|---|---|---|---|---|---|")
        for k in range(min(len(sf), len(sy))):
            w("| %d | %.1f %% | %.4f | %.4f | %s | %.4f | %.3f %% | %.3f %% | %d | %d |" % (
                k, 0.1 * k, sf[k], sy[k], fmt_pct(rel(sf[k], sy[k])), -y["steps"][k]["force_top_y"] / width,
                100 * vf[k], 100 * vy[k], f["steps"][k]["solves"], y["steps"][k]["solves"]))
        w("")
    w("## Per-Gauss-point stress")
    w("")
    w("Largest relative difference |σ_femxdem − σ_YADE| / |σ_YADE| (Frobenius) over the Gauss points:")
    w("")
    w("| run | " + " | ".join("step %d" % k for k in STRESS_STEPS) + " |")
    w("|---|" + "---|" * len(STRESS_STEPS))
    for f, y in pairs:
        w("| %d points, seed %d | %s |" % (f["ng"], f["seed"], " | ".join(fmt_pct(point_stress_diff(f, y, k)) for k in STRESS_STEPS)))
    w("")
    w("## Newton and wall time")
    w("")
    w("| run | femxdem solves | YADE solves | femxdem Newton s | YADE `prob.solve` s | femxdem process s | YADE process s | YADE / femxdem | load average, femxdem | load average, YADE |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for f, y in pairs:
        nf = sum(s["wall_s"] for s in f["steps"][1:])
        ny = sum(s["wall_s"] for s in y["steps"][1:])
        w("| %d points, seed %d | %d | %d | %.2f | %.1f | %.1f | %.1f | %.0f× | %s | %s |" % (
            f["ng"], f["seed"], sum(s["solves"] for s in f["steps"]), sum(s["solves"] for s in y["steps"]), nf, ny,
            f["wall"], y["wall"], y["wall"] / f["wall"], load_of(f["dir"] + ".load.json"),
            load_of(os.path.join(y["dir"], "load.json"))))
    w("")
    w("Both codes on the same 2 cores (femxdem `--threads 2`, YADE a pool of 2), one run after the other. The process "
      "times include setup: femxdem's packing preparation, YADE's start, scene loading and escript. They also include "
      "whatever else ran on the machine: the 1-minute load average at the start and at the end of each run is given "
      "where the run recorded it (a reused run of an earlier version did not); above 2, the run shared the cores.")
    w("")
    w("## Differences by construction")
    w("")
    w("YADE's FEMxDEM builds in these choices; femxdem runs the same way here, by its own options:")
    w("")
    w("- the tangent keeps kt on sliding contacts (YADE's `getStressAndTangent`; femxdem `\"sliding\": \"keep_kt\"`);")
    w("- Newton stops on ‖δu‖/‖u‖ < 1e-2 (msFEM2D's rtol), whatever the residual; msFEM2D takes the L2 norms of the "
      "displacement fields, femxdem the Euclidean norms of the nodal vectors (the same ratio on a uniform mesh up to the "
      "mass matrix's weighting); msFEM2D goes on unconverged after %d iterations, femxdem cuts the step back;" % YADE_ITER_MAX)
    w("- ns = max(1e5 max|Δε|, 2) DEM steps per evaluation, with no equilibrium check (femxdem `strain_steps`).")
    w("")
    w("Others remain:")
    w("")
    if exact is not None:
        f, y = pairs[0]
        sy, se = axial(y, width), axial(exact, width)
        n = min(len(sy), len(se))
        w("- **YADE's velGrad lags one DEM step.** simDEM.shear2D sets `cell.velGrad`, which YADE applies at the end of the "
          "next step: each evaluation's first DEM step runs at the rate of the evaluation that made its starting scene "
          "(none for the RVE as built, so 1/ns of the first increment is lost). Measured with a copy of shear2D that makes "
          "the rate act at once (one step at dt = 0): the first step's reaction moves by %s, the curve by at most %s up "
          "to step %d; femxdem applies every increment exactly." % (
              fmt_pct(rel(se[1], sy[1])), fmt_pct(max(rel(se[k], sy[k]) for k in range(1, n))), n - 1))
    else:
        f, y = pairs[0]
        inc_f = f["steps"][1]["reaction_y"] - f["steps"][0]["reaction_y"]
        inc_y = y["steps"][1]["reaction_y"] - y["steps"][0]["reaction_y"]
        w("- **YADE's velGrad lags one DEM step.** simDEM.shear2D sets `cell.velGrad`, which YADE applies at the end of "
          "the next step: each evaluation's first DEM step runs at the rate of the evaluation that made its starting "
          "scene — none for the RVE as built, so that YADE's first load step applies 1/ns (1 %% at ns = 100) less of "
          "its increment than femxdem, which applies every increment exactly. The first step's reaction increments "
          "differ by %s (%d points, seed %d), as that predicts; the variant that measures the lag over the whole curve, "
          "making the rate act at once, %s." % (
              fmt_pct(rel(inc_y, inc_f)), f["ng"], f["seed"],
              "runs in the full comparison" if quick else "was left out of this run (`--no-exact-rate`)"))
    w("- The integrators: femxdem's Gear predictor-corrector (third order) against YADE's leapfrog; the REV "
      "cross-validation (validation/YADE_REPORT.md) measures what that changes on the same packings.")
    w("- The lateral pressure: femxdem's follows the current normal of each side; msFEM2D's is along x, on the current length.")
    w("- The formulation: YADE's FE is updated Lagrangian with small-strain increments and the symmetrised Cauchy stress, "
      "its tangent without the geometric stiffness; femxdem's is total Lagrangian in F and P. Both solve the same equilibrium "
      "(to the second order of a step's increment); the tangents' difference shows in the Newton iterations only.")
    w("- YADE's example reports the top force from the Gauss stresses projected to the nodes (the column \"projected\" "
      "above); both codes are compared here on the nodal reaction.")
    w("")
    if own is not None:
        f, _ = pairs[0]
        sf, so = axial(f, width), axial(own, width)
        kf, pf = peak_of(sf)
        ko, po = peak_of(so)
        n = min(len(sf), len(so))
        w("## What femxdem's own defaults change")
        w("")
        w("The same problem (32 points, seed 1) with femxdem's defaults: its contact law (tension clipped, torque arm r), "
          "the equilibrium protocol (each evaluation driven at the inertial number 1e-3, then relaxed to the equilibrium "
          "criterion; an evaluation that does not settle answers from the state reached, `accept_unsettled`), the "
          "condensed tangent, Newton on the residual (1e-2 of the first, as `examples/fe2_biaxial_yade.json`).")
        w("")
        w("| | YADE's ways | femxdem's defaults |")
        w("|---|---|---|")
        w("| peak axial stress | %.4f at %.1f %% | %.4f at %.1f %% |" % (pf, 0.1 * kf, po, 0.1 * ko))
        w("| axial stress at %.1f %% | %.4f | %.4f |" % (0.1 * (n - 1), sf[n - 1], so[n - 1]))
        w("| linear solves | %d | %d |" % (sum(s["solves"] for s in f["steps"]), sum(s["solves"] for s in own["steps"])))
        w("| process wall time | %.1f s | %.1f s |" % (f["wall"], own["wall"]))
        w("| largest difference of the axial stress, steps 1-%d | — | %s |" % (
            n - 1, fmt_pct(max(rel(so[k], sf[k]) for k in range(1, n)))))
        w("")
        if own["error"]:
            w("The run with femxdem's defaults stopped after step %d: `%s`" % (len(so) - 1, own["error"]))
            w("")
    w("## Figures")
    w("")
    for fp in files:
        w("![%s](%s)" % (os.path.basename(fp), os.path.relpath(fp, os.path.dirname(path))))
    w("")
    with open(path, "w") as fh:
        fh.write("\n".join(L))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Times YADE's own FEMxDEM (Guo & Zhao: escript + YADE) against femxdem's native FE² on the same
biaxial configuration, on the machine it runs on.

    .venv/bin/python validation/bench_fe2_vs_yade.py [--quick]

The two sides:
- YADE: the shipped example /usr/share/doc/yade/examples/FEMxDEM/biaxialSmooth.py (50 mm x 100 mm,
  smooth platens, the middle of the bottom fixed, lateral pressure 1e5, the top pushed down by 1e-3 of
  the height per load step, Q8 elements with 2 x 2 Gauss points, every Gauss point a copy of the RVE
  that prepareRVE.py makes, Newton to rtol 1e-2), run on copies patched at run time from the installed
  files (nothing of YADE is committed): Python 3 fixes (file() -> open()), a pool of 2 processes
  (the example asks for 16; get_pool refuses 1), a smaller mesh (nx, ny) and fewer load steps, and
  instrumentation that only counts and times (evaluations, DEM steps, per-step seconds). Two variants:
  "shipped" (simDEM.shear2D as installed: O.run(ns, True), which polls with a 40 ms sleep) and
  "step_loop" (the same shear2D with `for _ in range(ns): O.step()`).
- femxdem: examples/fe2_biaxial_yade.json (the same configuration in femxdem's units), with the mesh
  and the number of steps changed only (the top displacement per step is kept: 1e-3 of the height),
  `femxdem fe2 --threads 2`.

Both sides use the 2 cores. Timed: the wall time of load steps 1..K (setup and step 0 excluded). For
YADE the time of `prob.solve` (Newton: DEM evaluations and escript solves) is the one compared; the
example's per-step post-processing (void ratio, fabric, VTK, Gauss files) is reported apart. For
femxdem the step's time as the CLI reports it (reaction.csv wall_s: the Newton loop, its outputs
excluded); the process time of the whole runs, outputs and checkpoints included, is reported too.
REV particle-steps/s = evaluations x DEM steps per evaluation x discs / that wall time (YADE's DEM
steps per evaluation, ns = max(1e5 max|strain|, 2), are counted per Gauss point).

Full mode: K = 3 load steps timed at 32 and 128 Gauss points (2 x 4 and 4 x 8 Q8) for every code and
variant, size by size and one code after the other (so that the runs compared are close in time);
for the stress-strain comparison femxdem runs the whole 100 steps at 32 points and YADE's step_loop
variant 30 steps at 32 points (past its peak; cut to the time budget if need be); femxdem also runs
the full 512-point, 100-step problem, and that problem's first K steps with Newton's residual
tolerance 1e-4 (its 512- and 32-point curves differ; this shows how much is Newton's stop). Writes
validation/FE2_VS_YADE.md and validation/figures/fe2_vs_yade.png. --quick: 32 points, 2 steps,
report and figure into validation/out/fe2_vs_yade/quick/.
Outputs: validation/out/fe2_vs_yade/. The last stdout line is fe2_speedup_vs_yade=<x> (YADE's faster
variant / femxdem, wall time per load step, at the largest Gauss-point count both ran).
"""
import argparse
import hashlib
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
EXAMPLE = os.path.join(ROOT, "examples", "fe2_biaxial_yade.json")
OUT = os.path.join(ROOT, "validation", "out", "fe2_vs_yade")
YADE_EXAMPLES = "/usr/share/doc/yade/examples/FEMxDEM"
ESCRIPT = "/usr/lib/python3-escript"
THREADS = 2          # femxdem --threads; YADE's pool size
BUDGET = 1650.0      # seconds for the whole script; YADE's curve run is cut to fit
FULL_STEPS = 100     # load steps of the whole problem (both codes' example)
# YADE's curve run (32 points, step_loop): past its peak (about 2 % strain here), not the whole 100 steps:
# after the peak msFEM2D needs tens of Newton iterations per step, so 100 steps would take hours.
YADE_CURVE_STEPS = 30
# The shape check of the stress-strain curves, fixed before anything runs: the peak axial stress
# (over sigma0) of femxdem within this relative band of YADE's. The REVs differ (packings, kn/sigma0,
# damping, integrator; see the mapping printed), so only the shape is compared; the strain at the
# peak and the initial stiffness are reported without a tolerance (they scale with kn/sigma0).
PEAK_BAND = 0.20

T0 = time.time()
CPU = []  # (cores used by the run, cores busy on the machine) per run (run() appends)
QUIET_BUSY, QUIET_WAIT, QUIET_TOTAL = 0.3, 20.0, 90.0  # see wait_quiet
WAITED = 0.0


def log(msg):
    print("bench_fe2_vs_yade: " + msg, file=sys.stderr, flush=True)


def left():
    return BUDGET - (time.time() - T0)


def sha(*texts):
    h = hashlib.sha256()
    for t in texts:
        h.update(t.encode() if isinstance(t, str) else t)
    return h.hexdigest()[:16]


def read(path):
    with open(path) as f:
        return f.read()


def run(cmd, logfile, cwd, env=None, timeout=None):
    """Runs cmd (stdin /dev/null, stdout+stderr to logfile) in its own process group; on timeout kills
    that group (YADE's pool workers included). Returns (exit code or None on timeout, wall seconds).
    Appends to CPU (cores this run used: its CPU seconds / wall seconds; cores busy on the whole machine
    meanwhile, from /proc/stat): with 2 cores, busy minus used is what other work took."""
    e = dict(os.environ)
    e.update(env or {})
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    c0 = ru.ru_utime + ru.ru_stime
    m0 = machine_jiffies()
    t0 = time.time()
    with open(logfile, "w") as f:
        p = subprocess.Popen(cmd, cwd=cwd, env=e, stdin=subprocess.DEVNULL, stdout=f,
                             stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, 9)
            p.wait()
            rc = None
    wall = time.time() - t0
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    m1 = machine_jiffies()
    busy = (m1[0] - m0[0]) / max(m1[1] - m0[1], 1) * os.cpu_count()
    # A killed run's processes are not reaped, so their CPU time is not known: NaN.
    used = (ru.ru_utime + ru.ru_stime - c0) / max(wall, 1e-9) if rc is not None else float("nan")
    CPU.append((used, busy))
    return rc, wall


def wait_quiet(what):
    """Before a timed run: waits (QUIET_WAIT s at most per run, QUIET_TOTAL in all) until the machine's
    other work leaves the cores free (busy < QUIET_BUSY cores over a second); returns the seconds waited
    and the busy cores last seen. The run is timed anyway; its cores used / busy are reported."""
    global WAITED
    t0 = time.time()
    while True:
        a = machine_jiffies()
        time.sleep(1.0)
        b = machine_jiffies()
        busy = (b[0] - a[0]) / max(b[1] - a[1], 1) * os.cpu_count()
        waited = time.time() - t0
        if busy < QUIET_BUSY or waited >= QUIET_WAIT or WAITED + waited >= QUIET_TOTAL:
            break
    WAITED += waited
    if waited > 1.5:
        log("%s: waited %.0f s for the machine to be quiet (busy %.2f cores when it started)" % (what, waited, busy))
    return waited, busy


def machine_jiffies():
    """(busy, total) CPU jiffies of the whole machine since boot (/proc/stat), all processes."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]
    return sum(v) - idle, sum(v)


def tail(path, n=8):
    try:
        return "\n".join(read(path).strip().splitlines()[-n:])
    except OSError:
        return "(no log)"


# ---------------------------------------------------------------------------------------------- YADE
def yade_module_dir():
    """The folder of msFEM2D.py / simDEM.py for the YADE flavour /usr/bin/yade runs (yade-double)."""
    exe = shutil.which("yade")
    if not exe:
        raise RuntimeError("yade is not installed (scripts/install_deps.sh)")
    flavour = os.path.basename(os.path.realpath(exe))
    files = subprocess.run(["dpkg", "-L", "libyade"], capture_output=True, text=True).stdout.split()
    cands = [os.path.dirname(f) for f in files if f.endswith("/py/yade/FEMxDEM/msFEM2D.py")]
    for c in cands:
        if "/%s/" % flavour in c:
            return c
    raise RuntimeError("no msFEM2D.py of %s in libyade (found %s)" % (flavour, cands))


def yade_env(cwd):
    # "." first, so that the patched copies in the run folder shadow the installed modules.
    return {"PYTHONUNBUFFERED": "1", "PYTHONPATH": "%s:%s:%s" % (ESCRIPT, cwd, yade_module_dir()),
            "LD_LIBRARY_PATH": ESCRIPT + "/lib"}


def patch(text, pairs, what, count=1):
    """text with each (old, new) replaced; each old must occur exactly `count` times (a changed upstream
    file fails here instead of being run half-patched)."""
    for old, new in pairs:
        n = text.count(old)
        if n != count:
            raise RuntimeError("patching %s: %r occurs %d times (expected %d)" % (what, old, n, count))
        text = text.replace(old, new)
    return text


YADEIMPORT = "from yade import *\nfrom yade import utils\n"

# Written into the RVE folder and run by yade after prepareRVE.py: what the RVE is, for the mapping.
RVE_INFO = r'''
import json, math
from yade import utils
O.load('0.yade.gz')
ii = [i for i in O.interactions if i.isReal]
kn = [i.phys.kn for i in ii]
ks = [i.phys.ks for i in ii]
mu = [i.phys.tangensOfFrictionAngle for i in ii]
h = O.cell.hSize
area = h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
solid = sum(math.pi * b.shape.radius ** 2 for b in O.bodies)
rad = [b.shape.radius for b in O.bodies]
s = utils.getStress()
damp = [e.damping for e in O.engines if e.__class__.__name__ == 'NewtonIntegrator']
json.dump({"n": len(O.bodies), "dt": O.dt, "thickness": h[2, 2], "contacts": len(ii),
           "kn_mean": sum(kn) / len(kn), "kn_min": min(kn), "kn_max": max(kn), "ks_over_kn": sum(ks) / sum(kn),
           "mu": sum(mu) / len(mu), "phi": solid / area, "z": 2.0 * len(ii) / len(O.bodies),
           "sxx": s[0, 0], "syy": s[1, 1], "radius_ratio": max(rad) / min(rad), "r_mean": sum(rad) / len(rad),
           "damping": damp[0] if damp else None},
          open('rve_info.json', 'w'), indent=1)
'''


def yade_rve(out):
    """The RVE 0.yade.gz of prepareRVE.py (run as installed), cached under out/rve/<key>/ with the key
    the hash of prepareRVE.py, the info script and YADE's version, so a stale one is never reused."""
    src = read(os.path.join(YADE_EXAMPLES, "prepareRVE.py"))
    version = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libyade"], capture_output=True, text=True).stdout
    d = os.path.join(out, "rve", sha(src, RVE_INFO, version))
    info = os.path.join(d, "rve_info.json")
    if os.path.isfile(info) and os.path.isfile(os.path.join(d, "0.yade.gz")):
        log("YADE RVE: reusing %s" % d)
        return d, json.load(open(info)), 0.0
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "prepareRVE.py"), "w") as f:
        f.write(src)
    with open(os.path.join(d, "rve_info.py"), "w") as f:
        f.write(RVE_INFO)
    with open(os.path.join(d, "yadeimport.py"), "w") as f:
        f.write(YADEIMPORT)
    log("YADE RVE: running prepareRVE.py in %s" % d)
    rc, secs = run(["yade", "-n", "-x", "prepareRVE.py"], os.path.join(d, "prepare.log"), d, yade_env(d), timeout=900)
    if rc != 0 or not os.path.isfile(os.path.join(d, "0.yade.gz")):
        raise RuntimeError("prepareRVE.py failed (exit %s):\n%s" % (rc, tail(os.path.join(d, "prepare.log"))))
    rc, _ = run(["yade", "-n", "-x", "rve_info.py"], os.path.join(d, "info.log"), d, yade_env(d), timeout=300)
    if rc != 0:
        raise RuntimeError("rve_info.py failed (exit %s):\n%s" % (rc, tail(os.path.join(d, "info.log"))))
    return d, json.load(open(info)), secs


# Inserted after `prob = MultiScale(...)`: counts every DEM evaluation of the Gauss points and the DEM
# steps simDEM.shear2D will run for it (ns = max(1e5 max|strain|, 2) per point, shear2D's own rule),
# without changing what runs.
INSTRUMENT = r'''
import json as _json
import numpy as _np
import simDEM as _simDEM
print('bench: simDEM from %s, %d Gauss points, pool %d, setup %.3f s' % (_simDEM.__file__, numg, nump, time.time() - _t_setup))
_STATS = {'evals': 0, 'dem_steps': 0}
_eval = prob.applyStrain_getStressTangentDEM
def _counted(st):
	a = _np.array(st.toListOfTuples()).reshape(-1, 4)
	_STATS['evals'] += 1
	_STATS['dem_steps'] += int(sum(int(max(1e5 * _np.max(_np.abs(r)), 2)) for r in a))
	return _eval(st=st)
prob.applyStrain_getStressTangentDEM = _counted
_steps_out = open('bench_steps.jsonl', 'w')
_steps_out.write(_json.dumps({'step': 0, 'setup_s': time.time() - _t_setup, 'ng': numg, 'pool': nump,
	'force_top_y': float(forceTop[1]), 'length_top': float(lengthTop)}) + '\n')
_steps_out.flush()
'''

RECORD = r'''
	_steps_out.write(_json.dumps({'step': t, 'solve_s': _solve_s, 'step_s': time.time() - _t_step,
		'evals': _STATS['evals'] - _e0, 'dem_steps': _STATS['dem_steps'] - _d0,
		'force_top_y': float(forceTop[1]), 'length_top': float(lengthTop)}) + '\n')
	_steps_out.flush()
'''


def yade_driver(nx, ny, steps):
    """biaxialSmooth.py as installed, patched: Python 3 (file -> open), pool of THREADS, mesh nx x ny,
    `steps` load steps, instrumentation (counts and times only)."""
    src = read(os.path.join(YADE_EXAMPLES, "biaxialSmooth.py"))
    return patch(src, [
        ("fout = file(", "fout = open("),
        ("nx = 8\n", "nx = %d\n" % nx),
        ("ny = 16\n", "ny = %d\n" % ny),
        ("nump = 16\n", "nump = %d\n" % THREADS),
        ("prob = MultiScale(", "_t_setup = time.time()\nprob = MultiScale("),
        ("fout.write('0 ' + str(forceTop[1]) + ' ' + str(lengthTop) + '\\n')\n",
         "fout.write('0 ' + str(forceTop[1]) + ' ' + str(lengthTop) + '\\n')\n" + INSTRUMENT),
        ("while t < 100:  # apply 100 load steps\n",
         "while t < %d:\n\t_t_step = time.time()\n\t_e0, _d0 = _STATS['evals'], _STATS['dem_steps']\n" % steps),
        ("\tdu = prob.solve(iter_max=100)  # get solution: nodal displacement\n",
         "\t_t_solve = time.time()\n\tdu = prob.solve(iter_max=100)  # get solution: nodal displacement\n"
         "\t_solve_s = time.time() - _t_solve\n"),
        ('\tsaveVTK("./result/vtk/biaxialSmooth_%d.vtu" % t, disp=disp, shear=shear, e=vR)\n',
         '\tsaveVTK("./result/vtk/biaxialSmooth_%d.vtu" % t, disp=disp, shear=shear, e=vR)\n' + RECORD),
        # after the run: wait for the pool's workers, so that their CPU time reaches the parent's rusage
        ("prob.exitSimulation()\n", "prob.exitSimulation()\nprob._MultiScale__pool.join()\n"),
    ], "biaxialSmooth.py")


def yade_modules(variant):
    """{file name: text} of the module copies a run folder gets: msFEM2D.py as installed, saveGauss.py
    with file -> open, simDEM.py as installed ("shipped") or with shear2D's O.run(ns, True) replaced by
    an O.step() loop ("step_loop")."""
    d = yade_module_dir()
    sim = read(os.path.join(d, "simDEM.py"))
    if variant == "step_loop":
        # shear2D's call only (shear3D has the same line; the 2D one is the first occurrence).
        head, sep, rest = sim.partition("def shear2D(param):")
        body, sep2, after = rest.partition("def shear3D(param):")
        body = patch(body, [("\tOmega().run(ns, True)\n", "\tfor _ in range(ns):\n\t\tOmega().step()\n")], "simDEM.shear2D")
        sim = head + sep + body + sep2 + after
    elif variant != "shipped":
        raise ValueError(variant)
    save = patch(read(os.path.join(d, "saveGauss.py")), [("fout = file(name, 'w')", "fout = open(name, 'w')")],
                 "saveGauss.py", count=2)
    return {"msFEM2D.py": read(os.path.join(d, "msFEM2D.py")), "simDEM.py": sim, "saveGauss.py": save,
            "yadeimport.py": YADEIMPORT}


def yade_run(out, rve_dir, variant, nx, ny, steps, timeout):
    """One run of the patched biaxialSmooth in out/yade_<variant>_<ng>gp_<steps>/. Returns a dict:
    records (one per load step, step 0 first), iterations (Newton, as msFEM2D prints them), the
    curve from its biaxial_surf.dat, rc, wall, and the error when it failed."""
    ng = 4 * nx * ny
    d = os.path.join(out, "yade_%s_%dgp_%d" % (variant, ng, steps))
    if os.path.isdir(d):
        shutil.rmtree(d)
    os.makedirs(d)
    for name, text in yade_modules(variant).items():
        with open(os.path.join(d, name), "w") as f:
            f.write(text)
    with open(os.path.join(d, "biaxial.py"), "w") as f:
        f.write(yade_driver(nx, ny, steps))
    shutil.copy(os.path.join(rve_dir, "0.yade.gz"), d)
    wait_quiet("YADE %s %d" % (variant, ng))
    log("YADE %s, %d Gauss points, %d load steps (time limit %.0f s)" % (variant, ng, steps, timeout))
    logf = os.path.join(d, "yade.log")
    rc, wall = run(["yade", "-n", "-x", "biaxial.py"], logf, d, yade_env(d), timeout=timeout)
    recs = []
    if os.path.isfile(os.path.join(d, "bench_steps.jsonl")):
        recs = [json.loads(ln) for ln in read(os.path.join(d, "bench_steps.jsonl")).splitlines() if ln.strip()]
    text = read(logf)
    its = [int(m) for m in re.findall(r"Convergence reached after (\d+) iteration", text)]
    r = {"variant": variant, "ng": ng, "steps": steps, "dir": d, "rc": rc, "wall": wall, "cores": CPU[-1], "records": recs,
         "iterations": its[:max(0, len(recs) - 1)]}
    m = re.search(r"bench: simDEM from (\S+),", text)
    r["simdem"] = m.group(1) if m else None
    if rc != 0:
        r["error"] = ("timed out after %.0f s" % timeout) if rc is None else ("exit %s: %s" % (rc, tail(logf, 12)))
    if len(recs) > 0:
        x0 = recs[0].get("force_top_y")
        r["curve"] = [(0.0, x0)] + [(rec["step"] * 1e-3, rec["force_top_y"]) for rec in recs[1:]]
    log("  -> exit %s, %.1f s (cores used / busy on the machine: %s), %d steps done, iterations %s"
        % (rc, wall, cores(r["cores"]), max(0, len(recs) - 1), r["iterations"]))
    if r["simdem"] and os.path.dirname(os.path.realpath(r["simdem"])) != os.path.realpath(d):
        raise RuntimeError("the YADE run imported %s instead of the patched copy in %s" % (r["simdem"], d))
    return r


# ---------------------------------------------------------------------------------------------- femxdem
def femxdem_problem(nx, ny, steps):
    """examples/fe2_biaxial_yade.json with the mesh nx x ny and `steps` load steps; the top displacement
    scaled so that each step stays 1e-3 of the height."""
    p = common.load_scene(EXAMPLE)
    p["mesh"]["rectangle"]["cells"] = [nx, ny]
    per_step = None
    for d in p["dirichlet"]:
        if d["on"] == "top":
            per_step = d["uy"] / p["steps"]
            d["uy"] = per_step * steps
    height = p["mesh"]["rectangle"]["size"][1]
    assert per_step is not None and abs(per_step / height + 1e-3) < 1e-12, per_step
    p["steps"] = steps
    p["description"] = "bench_fe2_vs_yade: %s with %d x %d cells, %d steps" % (os.path.basename(EXAMPLE), nx, ny, steps)
    return p


def femxdem_run(out, nx, ny, steps, timeout, full=False):
    ng = 4 * nx * ny
    name = "femxdem_%dgp_%d" % (ng, steps)
    f = os.path.join(out, name + ".json")
    common.write_scene(common.load_scene(EXAMPLE) if full else femxdem_problem(nx, ny, steps), f)
    d = os.path.join(out, name)
    wait_quiet("femxdem %d" % ng)
    log("femxdem, %d Gauss points, %d load steps (time limit %.0f s)" % (ng, steps, timeout))
    rc, wall = run([BIN, "fe2", f, "--out", d, "--threads", str(THREADS)], d + ".log", ROOT, timeout=timeout)
    r = {"ng": ng, "steps": steps, "dir": d, "rc": rc, "wall": wall, "cores": CPU[-1]}
    csvf = os.path.join(d, "reaction.csv") if rc == 0 else os.path.join(d, "reaction.csv.part")
    top = [x for x in common.read_csv(csvf) if x["tag"] == "top"] if os.path.isfile(csvf) else []
    r["rows"] = top
    r["curve"] = [(int(x["step"]) * 1e-3, float(x["reaction_y"])) for x in top]
    r["iterations"] = [int(x["newton_iters"]) for x in top[1:]]
    if rc == 0:
        r["summary"] = json.load(open(os.path.join(d, "summary.json")))
        pk = [x for x in os.listdir(os.path.join(d, "packings")) if x.endswith(".json") and not x.endswith(".scene.json")]
        r["packing"] = json.load(open(os.path.join(d, "packings", pk[0])))["summary"]
        r["scene"] = json.load(open(os.path.join(d, "packings", pk[0].replace(".json", ".scene.json"))))
    else:
        r["error"] = ("timed out after %.0f s" % timeout) if rc is None else ("exit %s: %s" % (rc, tail(d + ".log")))
    log("  -> exit %s, %.1f s (cores used / busy on the machine: %s), iterations %s" % (rc, wall, cores(r["cores"]), r["iterations"]))
    return r


# ---------------------------------------------------------------------------------------------- measures
def yade_timing(r, k, n_discs):
    """Per load step over steps 1..k of a YADE run (None when it did not get that far)."""
    recs = [x for x in r["records"][1:] if x["step"] <= k]
    if len(recs) < k:
        return None
    solve = sum(x["solve_s"] for x in recs)
    return {"steps": k, "per_step": solve / k, "per_step_all": sum(x["step_s"] for x in recs) / k,
            "iterations": r["iterations"][:k], "evals_per_step": sum(x["evals"] for x in recs) / k,
            "dem_steps_per_eval": sum(x["dem_steps"] for x in recs) / (r["ng"] * sum(x["evals"] for x in recs)),
            "pps": sum(x["dem_steps"] for x in recs) * n_discs / solve, "cores": r["cores"]}


def femxdem_dem_evaluations(r):
    """Evaluations of a femxdem run that ran DEM steps, per point: one per Newton iteration. The
    evaluation at the committed state that starts every step (or sub-step) answers without a DEM step;
    summary.json's `evaluations` counts it too, which is checked here."""
    s = r["summary"]
    its = sum(s["newton_iterations"])
    attempts = len(s["newton_iterations"]) + sum(s["cutbacks"])
    if s["evaluations"] != r["ng"] * (its + attempts):
        log("note: %s: %d evaluations, not points x (iterations + attempts) = %d" % (r["dir"], s["evaluations"], r["ng"] * (its + attempts)))
    return its


def femxdem_timing(r, k, n_discs, dem_steps):
    """Per load step over steps 1..k of a finished femxdem run of exactly k steps."""
    if r["rc"] != 0 or r["steps"] != k:
        return None
    s = r["summary"]
    wall = sum(float(x["wall_s"]) for x in r["rows"][1:])
    ev = femxdem_dem_evaluations(r)
    return {"steps": k, "per_step": wall / k, "iterations": s["newton_iterations"],
            "evals_per_step": ev / k, "dem_steps_per_eval": dem_steps,
            "pps": ev * r["ng"] * dem_steps * n_discs / wall, "cutbacks": sum(s["cutbacks"]), "cores": r["cores"]}


def normalised(curve, width, sigma0):
    """(strain, axial stress / sigma0): minus the top force over the initial width and sigma0."""
    return [(e, -f / (width * sigma0)) for e, f in curve if f is not None]


def peak(curve):
    """(strain, value) of the largest value, and whether it lies before the last point (a peak)."""
    i = max(range(len(curve)), key=lambda j: curve[j][1])
    return curve[i], i < len(curve) - 1


def cores(c):
    """'used / busy' of a run's CPU entry (n/a when the run was killed)."""
    return "%s / %.2f" % (fmt(c[0], "%.2f"), c[1])


def fmt(x, f="%.3g"):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f % x


# ---------------------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="32 Gauss points, 2 steps; report into the out folder")
    args = ap.parse_args()
    quick = args.quick
    sys.stdout.reconfigure(line_buffering=True)
    out = os.path.join(OUT, "quick") if quick else OUT
    os.makedirs(out, exist_ok=True)
    figdir = out if quick else os.path.join(ROOT, "validation", "figures")
    report = os.path.join(out if quick else os.path.join(ROOT, "validation"), "FE2_VS_YADE.md")
    if not os.path.isfile(BIN):
        sys.exit("bench_fe2_vs_yade: %s missing: run cargo build --release" % BIN)
    k = 2 if quick else 3                      # load steps timed
    sizes = [(2, 4)] if quick else [(2, 4), (4, 8)]   # Q8 cells -> 32, 128 Gauss points
    load0 = os.getloadavg()
    ex = common.load_scene(EXAMPLE)
    lx, ly = ex["mesh"]["rectangle"]["size"]
    sigma0_f = ex["pressure"][0]["value"]

    # The YADE RVE and what it is.
    rve_dir, rve, rve_secs = yade_rve(out)
    n_y = rve["n"]
    sigma0_y = -0.5 * (rve["sxx"] + rve["syy"])

    # The timed runs, size by size and code after code, so that the runs compared are close in time (the
    # machine may be shared): femxdem, YADE shipped, YADE step_loop, for k load steps each.
    fx, yd = {}, {}
    for nx, ny in sizes:
        ng = 4 * nx * ny
        fx[(ng, k)] = femxdem_run(out, nx, ny, k, timeout=600)
        if fx[(ng, k)]["rc"] != 0:
            sys.exit("bench_fe2_vs_yade: femxdem failed: %s" % fx[(ng, k)]["error"])
        for variant in ("shipped", "step_loop"):
            yd[(variant, ng)] = yade_run(out, rve_dir, variant, nx, ny, k, timeout=max(120.0, min(900.0, left() - 700)))
    first = fx[(4 * sizes[0][0] * sizes[0][1], k)]
    n_f = first["packing"]["n"]
    dem_steps_f = ex["material"]["rev"]["protocol"]["fixed_steps"]["steps"]
    if not quick:
        fx[(32, FULL_STEPS)] = femxdem_run(out, 2, 4, FULL_STEPS, timeout=900)

    # femxdem's full problem (512 points, 100 steps).
    if not quick:
        fx[(512, FULL_STEPS)] = femxdem_run(out, 8, 16, FULL_STEPS, timeout=max(60.0, left() - 300), full=True)
        # YADE's curve run (32 points, step_loop), cut to the budget.
        ycurve = yade_run(out, rve_dir, "step_loop", 2, 4, YADE_CURVE_STEPS, timeout=max(60.0, left() - 120))
        tol = newton_tolerance_check(out, fx, k)
    else:
        tol, ycurve = None, None
    load1 = os.getloadavg()

    # ------------------------------------------------------------------------------ timings and ratios
    timing_rows = []
    ratios = {}
    for nx, ny in sizes:
        ng = 4 * nx * ny
        ft = femxdem_timing(fx[(ng, k)], k, n_f, dem_steps_f)
        yts = {v: yade_timing(yd[(v, ng)], k, n_y) for v in ("shipped", "step_loop")}
        for v in ("shipped", "step_loop"):
            y = yd[(v, ng)]
            timing_rows.append(("YADE FEMxDEM, " + v, ng, yts[v], y.get("error")))
        timing_rows.append(("femxdem fe2", ng, ft, fx[(ng, k)].get("error")))
        done = [t for t in yts.values() if t]
        if ft and done:
            best = min(done, key=lambda t: t["per_step"])
            ratios[ng] = best["per_step"] / ft["per_step"]
    print("Wall time per load step (steps 1..%d; YADE: prob.solve, 'all' adds its per-step post-processing), %d threads/processes"
          % (k, THREADS))
    print("%-26s %5s %10s %10s %-12s %10s %9s %13s %s" % ("code", "GPs", "s/step", "all s/step", "Newton its", "DEM ev/step",
                                                         "DEM/eval", "particle-st/s", "cores used/busy"))
    for name, ng, t, err in timing_rows:
        if t is None:
            print("%-26s %5d  not measured: %s" % (name, ng, err))
            continue
        print("%-26s %5d %10.4f %10s %-12s %10.2f %9.1f %13.3e %s" % (name, ng, t["per_step"], fmt(t.get("per_step_all"), "%.3f"),
              " ".join(map(str, t["iterations"])), t["evals_per_step"], t["dem_steps_per_eval"], t["pps"], cores(t["cores"])))
    for ng, x in sorted(ratios.items()):
        print("ratio YADE (faster variant) / femxdem at %d Gauss points: %.2f" % (ng, x))

    # Whole runs.
    whole = []
    for (ng, steps), r in sorted(fx.items()):
        if steps == FULL_STEPS:
            whole.append(("femxdem fe2", ng, r))
    if ycurve:
        whole.append(("YADE FEMxDEM, step_loop", 32, ycurve))
    whole_rows = []
    for name, ng, r in whole:
        if name.startswith("femxdem"):
            done = len(r["rows"]) - 1
            wall = sum(float(x["wall_s"]) for x in r["rows"][1:]) if r["rows"] else float("nan")
            total = r["summary"]["wall_seconds"] if r["rc"] == 0 else r["wall"]
            evals = femxdem_dem_evaluations(r) * ng if r["rc"] == 0 else None
            pps = evals * dem_steps_f * n_f / wall if evals else None
        else:
            recs = r["records"][1:]
            done = len(recs)
            wall = sum(x["solve_s"] for x in recs)
            total = r["wall"]
            pps = sum(x["dem_steps"] for x in recs) * n_y / wall if recs else None
        its = r["iterations"]
        whole_rows.append((name, ng, done, r["steps"], wall, total, pps, its, r.get("error"), r["cores"]))
        print("%s, %d Gauss points: %d of %d steps, load steps %.1f s (%.3f s/step), process %.1f s (cores used / busy %s), "
              "%s particle-steps/s, Newton iterations per step mean %s (min %s, max %s)%s"
              % (name, ng, done, r["steps"], wall, wall / max(done, 1), total, cores(r["cores"]), fmt(pps, "%.3e"),
                 fmt(sum(its) / len(its) if its else None, "%.2f"), min(its) if its else "—", max(its) if its else "—",
                 (" — " + r["error"]) if r.get("error") else ""))

    # The whole-run ratio at 32 points (over the load steps both ran), and what YADE's full problem would take.
    notes = []
    if not quick:
        y, f = ycurve, fx[(32, FULL_STEPS)]
        ys = {x["step"]: x["solve_s"] for x in y["records"][1:]}
        fs = {int(x["step"]): float(x["wall_s"]) for x in f["rows"][1:]}
        both = sorted(set(ys) & set(fs))
        if both:
            notes.append("Over load steps 1–%d at 32 Gauss points (the curve runs), YADE step_loop / femxdem, wall time "
                         "in the load steps: %.1f s / %.1f s = **%.2f** (Newton iterations per step, mean: YADE %.2f, "
                         "femxdem %.2f)." % (both[-1], sum(ys[i] for i in both), sum(fs[i] for i in both),
                                             sum(ys[i] for i in both) / sum(fs[i] for i in both),
                                             sum(y["iterations"][:len(both)]) / len(both), sum(f["iterations"][:len(both)]) / len(both)))
        t128 = [yade_timing(yd[(v, 128)], k, n_y) for v in ("shipped", "step_loop") if (v, 128) in yd]
        t128 = [t for t in t128 if t]
        f512 = fx.get((512, FULL_STEPS))
        if t128 and f512 and f512["rc"] == 0:
            est = min(t["per_step"] for t in t128) * 4 * FULL_STEPS
            notes.append("Not measured, an estimate only: YADE's full problem (512 points, %d steps), scaled linearly in "
                         "Gauss points from its faster 128-point time per step (steps 1–%d, before its Newton "
                         "iterations grow), would take at least about %.1f h — a lower bound, as its iterations per "
                         "step grow several-fold after the peak (above); femxdem ran it in %.1f s (process wall, measured)."
                         % (FULL_STEPS, k, est / 3600, f512["summary"]["wall_seconds"]))
    for n_ in notes:
        print(n_.replace("**", ""))

    # Do the two YADE variants compute the same thing? (They should, bit for bit: only the loop differs.)
    same = []
    for nx, ny in sizes:
        ng = 4 * nx * ny
        a, b = yd[("shipped", ng)].get("curve", []), yd[("step_loop", ng)].get("curve", [])
        n = min(len(a), len(b))
        if n > 1:
            same.append((ng, n - 1, max(abs(a[i][1] - b[i][1]) / abs(a[i][1]) for i in range(n))))
    for ng, n, d in same:
        print("YADE shipped vs step_loop, %d Gauss points, steps 0..%d: largest relative difference of the top force %.3g" % (ng, n, d))

    # ------------------------------------------------------------------------------ curves
    curves = []
    for (ng, steps), r in sorted(fx.items()):
        if (quick or steps == FULL_STEPS) and r["curve"]:
            curves.append(("femxdem, %d GPs" % ng, normalised(r["curve"], lx, sigma0_f)))
    yc = ycurve or yd[("step_loop", 32)]
    if yc.get("curve"):
        curves.append(("YADE FEMxDEM, 32 GPs", normalised(yc["curve"], 0.05, sigma0_y)))
    comp = compare_curves(curves, tol)
    plot(curves, os.path.join(figdir, "fe2_vs_yade.png"))

    # ------------------------------------------------------------------------------ mapping
    sc = first["scene"]
    pkf = first["packing"]
    mapping = [
        ("specimen", "%g × %g, lateral pressure %g" % (lx, ly, sigma0_f), "0.05 × 0.1 m, lateral pressure 1e5 Pa (σ0 of the RVE: %.4g Pa)" % sigma0_y),
        ("REV discs", "%d (seed %d, radius ratio %g)" % (n_f, sc["sample"]["seed"], sc["sample"]["radius_ratio"]),
         "%d (prepareRVE.py: makeCloud seed 1, rRelFuzz 0.4, measured radius ratio %.3g)" % (n_y, rve["radius_ratio"])),
        ("solid fraction / coordination (all discs) of the REV", "%.4f / %.3f" % (pkf["phi"], pkf["z_all"]), "%.4f / %.3f" % (rve["phi"], rve["z"])),
        ("kn / σ0 (2D: kn per unit thickness)", "%g" % sc["contact"]["kappa"],
         "%.4g (mean kn %.4g N/m over the thickness %g m, over σ0; kn = 2E r1 r2/(r1+r2), E = 6e8, spread %.3g–%.3g)"
         % (rve["kn_mean"] / rve["thickness"] / sigma0_y, rve["kn_mean"], rve["thickness"],
            rve["kn_min"] / rve["thickness"] / sigma0_y, rve["kn_max"] / rve["thickness"] / sigma0_y)),
        ("kt / kn", "%g" % sc["contact"]["kt_over_kn"], "%.3g (FrictMat poisson 0.8)" % rve["ks_over_kn"]),
        ("friction μ", "%g" % sc["contact"]["mu"], "%.4f (setContactFriction(0.5): the angle, μ = tan 0.5)" % rve["mu"]),
        ("damping", "viscous, ζ = %g per contact" % sc["contact"]["damping_ratio"],
         "Cundall local damping %s (NewtonIntegrator), no viscous contact damping" % rve["damping"]),
        ("integrator", "Gear 3rd-order predictor–corrector", "YADE's leap-frog (NewtonIntegrator), dt = PWaveTimeStep = %.3g s" % rve["dt"]),
        ("DEM steps per evaluation", "%d (fixed_steps)" % dem_steps_f, "ns = max(1e5 · largest abs. strain component, 2) per point: %s measured (mean)" %
         fmt(next((t["dem_steps_per_eval"] for n_, g, t, e in timing_rows if t and n_.startswith("YADE")), None), "%.1f")),
        ("tangent", "contact stiffness, sliding keeps kt", "utils.getStressAndTangent (contact stiffness, sliding keeps kt)"),
        ("Newton stop", "‖R‖ ≤ 1e-2 ‖R₀‖", "‖δu‖/‖u‖ < 1e-2 (rtol on the displacement correction)"),
        ("lateral pressure", "follower (deformed normal)", "fixed x-direction traction per unit current length"),
    ]
    print("Mapping (femxdem | YADE FEMxDEM):")
    for a, b, c in mapping:
        print("  %s: %s | %s" % (a, b, c))

    # ------------------------------------------------------------------------------ report
    x_ng = max(ratios) if ratios else None
    write_report(report, quick, k, timing_rows, ratios, whole_rows, notes, same, comp, mapping, rve_secs, load0, load1,
                 os.path.relpath(os.path.join(figdir, "fe2_vs_yade.png"), os.path.dirname(report)), out)
    log("wrote %s, %s (%.0f s in all)" % (report, os.path.join(figdir, "fe2_vs_yade.png"), time.time() - T0))
    if x_ng is None:
        print("no Gauss-point count was timed by both codes (see above): no ratio")
        sys.exit(1)
    print("the ratio is taken at %d Gauss points, the largest both codes ran" % x_ng)
    print("fe2_speedup_vs_yade=%.2f" % ratios[x_ng])


def compare_curves(curves, tol=None):
    """The peak of each curve, and the check of femxdem's peak against YADE's (PEAK_BAND) on the same mesh
    (a femxdem curve on another mesh is reported, not checked)."""
    res = {"curves": [], "checks": []}
    for name, c in curves:
        (e, v), is_peak = peak(c)
        slope = (c[1][1] - c[0][1]) / (c[1][0] - c[0][0]) if len(c) > 1 else None
        res["curves"].append({"name": name, "points": len(c), "peak": v, "peak_strain": e, "is_peak": is_peak,
                              "initial": c[0][1], "slope": slope, "last": c[-1]})
    y = [x for x in res["curves"] if x["name"].startswith("YADE")]
    for f in [x for x in res["curves"] if x["name"].startswith("femxdem")]:
        if not y:
            break
        y0 = y[0]
        rel = f["peak"] / y0["peak"] - 1.0
        if f["name"].split(", ")[-1] != y0["name"].split(", ")[-1]:
            res["checks"].append((f["name"], None, "another mesh than YADE's curve: peak σ/σ0 %.3f vs YADE's %.3f (%+.1f %%), "
                                  "not checked" % (f["peak"], y0["peak"], 100 * rel)))
            continue
        if not (y0["is_peak"] and f["is_peak"]):
            res["checks"].append((f["name"], None, "still rising at the last step run: %s"
                                  % ", ".join(x["name"] for x in (y0, f) if not x["is_peak"])))
            continue
        res["checks"].append((f["name"], abs(rel) <= PEAK_BAND, "peak σ/σ0 %.3f vs YADE %.3f: %+.1f %% (band ±%.0f %%)"
                              % (f["peak"], y0["peak"], 100 * rel, 100 * PEAK_BAND)))
    for c in res["curves"]:
        print("curve %-22s %3d points: σ/σ0 at 0 %.3f, initial slope d(σ/σ0)/dε %s, peak %.3f at strain %.4f%s, last %.3f at %.4f"
              % (c["name"], c["points"], c["initial"], fmt(c["slope"], "%.1f"), c["peak"], c["peak_strain"],
                 "" if c["is_peak"] else " (still rising: no peak)", c["last"][1], c["last"][0]))
    for name, ok, msg in res["checks"]:
        print("peak check %s: %s — %s" % (name, {True: "within", False: "OUTSIDE", None: "n/a"}[ok], msg))
    res["table"] = curve_table(curves)
    res["tol"] = tol
    return res


def newton_tolerance_check(out, fx, k):
    """femxdem's 512-point curve lies above its 32-point one from the first step, though the problem is
    homogeneous until the peak: is it Newton's stop at 1e-2 of the first residual (met after 1 iteration on
    the fine mesh)? Runs the 512-point problem for k steps with residual_rtol 1e-4 and returns the axial
    stress of steps 0..k for: 32 points at 1e-2, 512 points at 1e-2 (the full run), 512 points at 1e-4."""
    if left() < 90 or fx[(512, FULL_STEPS)]["rc"] != 0:
        log("Newton-tolerance check skipped (%s)" % ("no time left" if left() < 90 else "the 512-point run failed"))
        return None
    p = femxdem_problem(8, 16, k)
    p["newton"]["residual_rtol"] = 1e-4
    name = "femxdem_512gp_%d_rtol1e-4" % k
    f = os.path.join(out, name + ".json")
    common.write_scene(p, f)
    d = os.path.join(out, name)
    log("femxdem, 512 Gauss points, %d load steps, Newton residual_rtol 1e-4 (the tolerance check)" % k)
    rc, wall = run([BIN, "fe2", f, "--out", d, "--threads", str(THREADS)], d + ".log", ROOT, timeout=min(300.0, left() - 20))
    if rc != 0:
        log("  -> failed (exit %s): %s" % (rc, tail(d + ".log", 2)))
        return None
    log("  -> exit 0, %.1f s" % wall)
    tight = [x for x in common.read_csv(os.path.join(d, "reaction.csv")) if x["tag"] == "top"]
    its = json.load(open(os.path.join(d, "summary.json")))["newton_iterations"]
    rows = [("femxdem, 32 GPs, rtol 1e-2", fx[(32, k)]["rows"][:k + 1], fx[(32, k)]["iterations"], fx[(32, k)]["dir"]),
            ("femxdem, 512 GPs, rtol 1e-2", fx[(512, FULL_STEPS)]["rows"][:k + 1], fx[(512, FULL_STEPS)]["iterations"][:k],
             fx[(512, FULL_STEPS)]["dir"]),
            ("femxdem, 512 GPs, rtol 1e-4", tight, its, d)]
    res = []
    for n, r, i, dd in rows:
        # The Gauss points' F at step k: the lateral stretch F11 (mean) and the spread of F11, F22 over the points.
        g = [x for x in common.read_csv(os.path.join(dd, "gauss.csv")) if int(x["step"]) == k]
        f11 = [float(x["F11"]) for x in g]
        f22 = [float(x["F22"]) for x in g]
        spread = max(max(f11) - min(f11), max(f22) - min(f22))
        res.append((n, [-float(x["reaction_y"]) for x in r], i, sum(f11) / len(f11) - 1.0, spread))
    for n, v, i, e11, sp in res:
        print("Newton tolerance check: %-28s σ/σ0 at steps 0..%d: %s (iterations %s), at step %d mean F11 - 1 = %.3e, "
              "spread of F11, F22 over the points %.1e" % (n, k, " ".join("%.4f" % x for x in v), " ".join(map(str, i)), k, e11, sp))
    return res


def curve_table(curves, every=5):
    """Rows (strain, value of each curve or None) at every `every`-th load step."""
    steps = sorted({round(e * 1e3) for _, c in curves for e, _ in c})
    rows = []
    for s in steps:
        if s % every and s != steps[-1] and s > 3:
            continue
        row = [s * 1e-3]
        for _, c in curves:
            v = [val for e, val in c if round(e * 1e3) == s]
            row.append(v[0] if v else None)
        rows.append(row)
    print("axial strain | " + " | ".join(n for n, _ in curves) + "   (axial stress / σ0 = −top force / (initial width · σ0))")
    for r in rows:
        print("%.3f | " % r[0] + " | ".join(fmt(v, "%.4f") for v in r[1:]))
    return rows


def plot(curves, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, c in curves:
        e = [x for x, _ in c]
        v = [y for _, y in c]
        style = "-" if "femxdem" in name else ".-"
        axs[0].plot([100 * x for x in e], v, style, ms=3, label=name)
        (ep, vp), _ = peak(c)
        if len(c) > 1 and vp > v[0]:
            axs[1].plot([x / ep if ep > 0 else 0 for x in e], [(y - v[0]) / (vp - v[0]) for y in v], style, ms=3, label=name)
    axs[0].set_xlabel("axial strain (%)")
    axs[0].set_ylabel("axial stress / σ0  (−top force / (initial width · σ0))")
    axs[0].set_title("Macro stress–strain, biaxial, smooth platens")
    axs[1].set_xlabel("strain / strain at the peak")
    axs[1].set_ylabel("(σ − σ(0)) / (σ_peak − σ(0))")
    axs[1].set_title("Shape: each curve scaled by its own peak")
    for a in axs:
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def write_report(path, quick, k, timing_rows, ratios, whole_rows, notes, same, comp, mapping, rve_secs, load0, load1, fig, out):
    md = ["# FE² speed: YADE's FEMxDEM against femxdem on the same biaxial problem", "",
          "Generated by `validation/bench_fe2_vs_yade.py%s` on this machine (2 cores; femxdem `--threads %d`, "
          "YADE's multiprocessing pool of %d processes); every number below was measured in that run. "
          "Load average (1, 5, 15 min) at the start %.2f %.2f %.2f, at the end %.2f %.2f %.2f "
          "(other work on the machine slows both codes alike only if it is steady)."
          % ((" --quick" if quick else "", THREADS, THREADS) + tuple(load0) + tuple(load1)), "",
          "**Problem.** YADE FEMxDEM's `biaxialSmooth.py` (Guo & Zhao), and femxdem's `examples/fe2_biaxial_yade.json`, the "
          "same configuration in femxdem's units: a 1 × 2 specimen, Q8 elements with 2 × 2 Gauss points, every "
          "Gauss point a copy of one periodic 400-disc REV, smooth platens (the middle of the bottom fixed), a "
          "lateral pressure σ0, the top pushed down by 1e-3 of the height per load step, 100 DEM steps per "
          "evaluation, the contact-stiffness tangent, Newton to 1e-2. Smaller meshes of the same problem for the "
          "timing: 2 × 4 Q8 (32 Gauss points), 4 × 8 (128); the full problem is 8 × 16 (512).", "",
          "**YADE side.** The installed example and modules, copied and patched at run time (nothing of YADE is "
          "committed): `file()` → `open()` (Python 3, also in `saveGauss.py`), a pool of 2 processes (the example "
          "asks for 16), the mesh and the number of load steps, and instrumentation that only counts and times. "
          "Variant *shipped*: `simDEM.shear2D` as installed (`O.run(ns, True)`, which polls with a 40 ms sleep). "
          "Variant *step_loop*: the same with `for _ in range(ns): O.step()`. The ratio is taken against the faster "
          "of the two. The time compared is that of `prob.solve` (the Newton loop: DEM evaluations, scene "
          "(de)serialisation, escript solves); the example's per-step post-processing (void ratio, fabric, VTK, "
          "Gauss files) is in the column *all*. femxdem's time is its step as `reaction.csv` reports it (`wall_s`: the "
          "Newton loop — evaluations, assembly, LU — its outputs and checkpoint excluded, like `prob.solve`); the "
          "whole runs below also give the process time, everything included. YADE's RVE: `prepareRVE.py` as installed (%s)." % (
              "%.1f s" % rve_secs if rve_secs else "cached in the out folder, keyed by the script's hash"), "",
          "## Wall time per load step (load steps 1–%d; setup and step 0 excluded)" % k, "",
          "Only %d load steps are timed at each size (YADE is slow); the time per step is their mean, so a time "
          "for more steps is an extrapolation (Newton iterations per step grow towards the peak)." % k, "",
          "| code | Gauss points | s per load step | all (s) | Newton iterations per step | DEM evaluations per step | DEM steps per evaluation | REV particle-steps/s | cores used / busy on the machine |",
          "|---|---|---|---|---|---|---|---|---|"]
    for name, ng, t, err in timing_rows:
        if t is None:
            md.append("| %s | %d | not measured: %s | | | | | | |" % (name, ng, (err or "").replace("\n", " ")[:200]))
            continue
        md.append("| %s | %d | %.4f | %s | %s | %.2f | %.1f | %.3e | %s |" % (name, ng, t["per_step"], fmt(t.get("per_step_all"), "%.3f"),
                  " ".join(map(str, t["iterations"])), t["evals_per_step"], t["dem_steps_per_eval"], t["pps"], cores(t["cores"])))
    md += [""]
    for ng, x in sorted(ratios.items()):
        md.append("- YADE (faster variant) / femxdem at %d Gauss points: **%.2f**" % (ng, x))
    if ratios:
        md += ["", "`fe2_speedup_vs_yade=%.2f` (at %d Gauss points, the largest both ran)." % (ratios[max(ratios)], max(ratios))]
    md += ["", "Newton iterations are each code's own count. YADE (msFEM2D) first solves with the last converged "
           "tangent and stress, evaluates every Gauss point there, and then counts one iteration per further "
           "solve and evaluation, so a step costs iterations + 1 DEM evaluations. femxdem evaluates at the committed "
           "state first (which answers without a DEM step) and then once per iteration, so a step costs as many DEM "
           "evaluations as iterations; `summary.json`'s `evaluations` also counts the free one, which is not "
           "counted here. A DEM evaluation is one run of every Gauss point's REV: 100 DEM steps in femxdem, "
           "ns = max(1e5·max|Δε|, 2) in YADE (counted per point). Particle-steps/s = DEM steps × discs over the "
           "same wall time as the column *s per load step*. *Cores used / busy*: the run's CPU seconds (all its processes) "
           "over its wall seconds, for the whole process (setup included), and the cores busy on the whole machine "
           "meanwhile (/proc/stat); busy − used is what other work on the machine took from the 2 cores. Before each "
           "run the script waits up to %.0f s (about %.0f s in all; %.0f s were spent) for the machine to be quiet."
           % (QUIET_WAIT, QUIET_TOTAL, WAITED)]
    # Other work on the machine during the timed runs: the cores busy minus the cores the run itself used.
    others = [t["cores"][1] - t["cores"][0] for _, _, t, _ in timing_rows if t and t["cores"][0] == t["cores"][0]]
    if others and max(others) > 0.3:
        md += ["", "**The machine was shared during this run**: other work took %.2f–%.2f of the 2 cores during the "
               "timed runs, so the absolute times are longer and the rates lower than on an idle machine, and the "
               "ratios carry that noise (both codes were slowed, not necessarily alike)." % (min(others), max(others))]
    if same:
        md += ["", "The two YADE variants give the same results: largest relative difference of the top force "
               + "; ".join("%.3g at %d points (steps 0–%d)" % (d, ng, n) for ng, n, d in same) + "."]
    if whole_rows:
        md += ["", "## Whole runs", "",
               "| code | Gauss points | load steps done | s in the load steps | s per load step | process wall (s) | cores used / busy | REV particle-steps/s | Newton iterations per step (mean, min–max) |",
               "|---|---|---|---|---|---|---|---|---|"]
        for name, ng, done, steps, wall, total, pps, its, err, cpu in whole_rows:
            md.append("| %s | %d | %d of %d%s | %.1f | %.3f | %.1f | %s | %s | %s |" % (
                name, ng, done, steps, (" (%s)" % err.splitlines()[0][:80]) if err else "", wall, wall / max(done, 1), total,
                cores(cpu), fmt(pps, "%.3e"), ("%.2f, %d–%d" % (sum(its) / len(its), min(its), max(its))) if its else "—"))
        md += [""] + ["- " + n_ for n_ in notes]
    md += ["", "## Macro stress–strain", "",
           "Axial stress = −(top force) / (initial width · σ0) against the axial strain (1e-3 per step); YADE's "
           "top force is the one biaxialSmooth.py writes (the projected stress integrated over the deformed top), "
           "femxdem's the top platen's reaction. ![curves](%s)" % fig, "",
           "| axial strain | " + " | ".join(c["name"] for c in comp["curves"]) + " |",
           "|---|" + "---|" * len(comp["curves"])]
    for r in comp["table"]:
        md.append("| %.3f | " % r[0] + " | ".join(fmt(v, "%.4f") for v in r[1:]) + " |")
    md += ["", "| curve | points | σ/σ0 at 0 | initial slope d(σ/σ0)/dε | peak σ/σ0 | strain at the peak | last |", "|---|---|---|---|---|---|---|"]
    for c in comp["curves"]:
        md.append("| %s | %d | %.3f | %s | %.3f%s | %.4f | %.3f at %.4f |" % (c["name"], c["points"], c["initial"], fmt(c["slope"], "%.1f"),
                  c["peak"], "" if c["is_peak"] else " (still rising)", c["peak_strain"], c["last"][1], c["last"][0]))
    md += ["", "Tolerance, fixed before the run: the REVs are not the same (packing, kn/σ0, damping, integrator, "
           "friction; see the mapping), so only the shape is compared: femxdem's peak σ/σ0 within ±%.0f %% of "
           "YADE's. The strain at the peak and the initial slope scale with kn/σ0 and are reported, not checked." % (100 * PEAK_BAND)]
    for name, ok, msg in comp["checks"]:
        md.append("- %s: **%s** — %s" % (name, {True: "within the band", False: "outside the band", None: "not compared"}[ok], msg))
    if comp.get("tol"):
        kk = len(comp["tol"][0][1]) - 1
        md += ["", "femxdem's 512-point curve lies above its 32-point one from the first step on, while the deformation "
               "of the first steps is nearly uniform (the spread of F over the Gauss points below). Newton's stop at "
               "1e-2 of the first residual is met after one or two iterations on the fine mesh, before the lateral "
               "expansion has developed; the same %d steps with 1e-4, measured in this run (σ/σ0 per step):" % kk, "",
               "| run | " + " | ".join("step %d" % i for i in range(kk + 1)) + " | Newton iterations | mean F11 − 1 at step %d | spread of F11, F22 at step %d |" % (kk, kk),
               "|---|" + "---|" * (kk + 4)]
        for n_, v, its, e11, sp in comp["tol"]:
            md.append("| %s | " % n_ + " | ".join("%.4f" % x for x in v) + " | %s | %.3e | %.1e |" % (" ".join(map(str, its)), e11, sp))
    md += ["", "## Mapping of the two REVs", "", "| | femxdem | YADE FEMxDEM |", "|---|---|---|"]
    for a, b, c in mapping:
        md.append("| %s | %s | %s |" % (a, b, c))
    md += ["", "Runs, logs and the patched YADE copies: `%s/`." % os.path.relpath(out, ROOT)]
    with open(path, "w") as f:
        f.write("\n".join(md) + "\n")


if __name__ == "__main__":
    main()

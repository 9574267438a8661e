#!/usr/bin/env python3
"""The dolfinx cross-validation: the same problems in femxdem's native FE² solver
(`femxdem fe2`) and in dolfinx 0.5.2 with femxdem's material points (fenics/femxdem_dolfinx.py).

Checks, with tolerances stated before anything runs:
 (i)   analytic material: native FE (neo-Hookean, T3 and T6) against dolfinx's own UFL
       neo-Hookean form, and against dolfinx with femxdem's NeoHookeanBatch: reaction curves
       within 1e-8 relative at every step;
 (ii)  FE² with DEM REVs (biaxial and shear, 100-disc REVs, fixed-step protocol, contact-stiffness
       tangent, Newton to 1e-12): reactions within 1e-6 relative at every step, and the same det Q
       sign at every Gauss point and step. Where the two part (an REV is discontinuous in F: a
       contact opens or starts sliding), the first step and point where the difference jumps are
       named, the event is shown by re-running that REV with both F's, and the divergence is
       checked against the sample-to-sample scatter — never a reason to loosen the steps before it;
 (iii) MPI: dolfinx under `mpirun -n 2` against serial dolfinx, within 1e-8;
 (iv)  overhead: time per Newton iteration outside the material and the linear solve, dolfinx
       (Python, pyo3) against native, and the pyo3 call cost per point.

Usage: .venv/bin/python validation/compare_dolfinx.py [--quick]
  --quick: small versions (seconds), report into validation/out/dolfinx_quick/DOLFINX_REPORT.md;
  full:    the shipped sizes, report into validation/DOLFINX_REPORT.md.
Exit 1 if a check fails. Raw runs go to validation/out/dolfinx_{quick,full}/.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "femxdem")
FENICS = os.path.join(ROOT, "fenics")
PY = sys.executable
TOL_ANALYTIC, TOL_FE2, TOL_MPI = 1e-8, 1e-6, 1e-8
MPI_ENV = dict(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", RAYON_NUM_THREADS="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
TIGHT = {"residual_rtol": 1e-13, "residual_atol": 1e-13, "increment_rtol": 1e-15, "max_iterations": 50}

sys.path.insert(0, os.path.join(ROOT, "python"))
import femxdem  # noqa: E402


def log(m):
    print(m, flush=True)


def write_problem(src, dst, edit):
    with open(src) as fh:
        p = json.load(fh)
    edit(p)
    with open(dst, "w") as fh:
        json.dump(p, fh, indent=1)
    return dst


def run(cmd, env=None, label=""):
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.stderr.write(r.stdout[-3000:] + r.stderr[-5000:])
        raise SystemExit(f"compare_dolfinx: {label or cmd[0]} failed (exit {r.returncode})")
    return wall, r.stderr


def native(problem, out):
    return run([BIN, "fe2", problem, "--out", out], label=f"femxdem fe2 {os.path.basename(problem)}")


def dolfinx(problem, out, material="femxdem", ranks=1, cache=None, threads=None):
    cmd = [PY, os.path.join(FENICS, "femxdem_problem.py"), problem, "--out", out, "--material", material]
    if cache:
        cmd += ["--cache", cache]
    env = {} if threads is None else {"RAYON_NUM_THREADS": str(threads)}
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
        env = MPI_ENV
    return run(cmd, env=env, label=f"dolfinx {os.path.basename(problem)} ({material}, {ranks} rank(s))")


def reactions(d):
    t = femxdem.read_table(os.path.join(d, "reaction.csv"))
    with open(os.path.join(d, "reaction.csv")) as fh:
        tags = [ln.split(",")[2] for ln in fh.read().splitlines()[1:]]
    out = {}
    for k, tag in enumerate(tags):
        out[(int(t["step"][k]), tag)] = np.array([t["reaction_x"][k], t["reaction_y"][k]])
    return out


def compare_reactions(a, b):
    """Per step, the largest over tags of |R_b − R_a| / |R_a| (vector norms; a zero reaction
    is compared against 1e-12 of the curve's largest). Returns (steps, rel per step)."""
    if set(a) != set(b):
        raise SystemExit(f"compare_dolfinx: reaction rows differ: {sorted(set(a) ^ set(b))[:6]}")
    scale = max(np.linalg.norm(v) for v in a.values())
    steps = sorted({s for s, _ in a})
    rel = []
    for s in steps:
        rel.append(max(np.linalg.norm(b[k] - a[k]) / max(np.linalg.norm(a[k]), 1e-12 * scale)
                       for k in a if k[0] == s))
    return np.array(steps), np.array(rel)


def gauss(d):
    t = femxdem.read_table(os.path.join(d, "gauss.csv"))
    steps = np.unique(t["step"]).astype(int)
    n = int(t["point"].max()) + 1
    def field(names):
        return np.stack([t[c] for c in names], axis=1).reshape(len(steps), n, -1)
    return dict(steps=steps, F=field(["F11", "F12", "F21", "F22"]), P=field(["P11", "P12", "P21", "P22"]),
                detq=t["detq_min"].reshape(len(steps), n), x=np.stack([t["x"], t["y"]], 1)[:n])


class Report:
    def __init__(self):
        self.checks, self.lines = [], []

    def check(self, name, value, tol, ok=None, note=""):
        ok = bool(value <= tol) if ok is None else bool(ok)
        self.checks.append((name, value, tol, ok, note))
        log(f"  {'ok  ' if ok else 'FAIL'} {name}: {value:.3e} (tolerance {tol:.0e}) {note}")
        return ok

    def text(self, s=""):
        self.lines.append(s)


def native_iteration_costs(stderr):
    """Per Newton iteration of a native run: (F and assembly, material, LU factor, solve) seconds,
    means."""
    pat = re.compile(r"iteration \d+: .*\(material ([0-9.e+-]+) s, F and assembly ([0-9.e+-]+) s, "
                     r"LU factor ([0-9.e+-]+) s \+ solve ([0-9.e+-]+) s\)")
    rows = np.array([[float(m.group(i)) for i in (2, 1, 3, 4)] for m in pat.finditer(stderr)])
    return rows.mean(axis=0) if len(rows) else np.full(4, np.nan), len(rows)


def event_analysis(problem, nat, dx, k, cache, rep):
    """The first step k whose reactions part by more than TOL_FE2: the Gauss point whose P
    differs most, its REV re-run from the native history with both codes' F at step k, and the
    sample-to-sample scatter of P there."""
    gn, gd = gauss(nat), gauss(dx)
    dP = np.abs(gd["P"][k] - gn["P"][k]).max(axis=1)
    g = int(np.argmax(dP))
    rep.text(f"- First step where the reactions part by more than {TOL_FE2:g}: step {k}; the Gauss point whose P "
             f"differs most is {g} at {gn['x'][g].tolist()} (|ΔP| = {dP[g]:.3e}, "
             f"|ΔF| = {np.abs(gd['F'][k][g] - gn['F'][k][g]).max():.3e}).")
    with open(os.path.join(nat, "summary.json")) as fh:
        cut = sum(json.load(fh)["cutbacks"][: k - 1])
    if cut:
        rep.text(f"- (The native run cut {cut} step(s) back before step {k}: its REVs committed sub-steps that "
                 "gauss.csv does not hold, so the replay below follows the nominal steps only.)")
    b = femxdem.RevBatch(problem, 1, points=[g], cache=cache)
    for j in range(1, k):
        b.evaluate(gn["F"][j][g].reshape(1, 2, 2))
        b.commit()
    Pn, An = b.evaluate(gn["F"][k][g].reshape(1, 2, 2))
    b.rollback()
    Pd, _ = b.evaluate(gd["F"][k][g].reshape(1, 2, 2))
    dF = np.linalg.norm(gd["F"][k][g] - gn["F"][k][g])
    jump = np.linalg.norm(Pd - Pn) / max(dF, 1e-300)
    stiff = np.linalg.norm(An)
    replay = np.abs(Pn.ravel() - gn["P"][k][g]).max()
    rep.text(f"- Re-running that REV (its native F history, then both F's of step {k}): |ΔP|/|ΔF| = {jump:.3e} "
             f"against a tangent of norm {stiff:.3e} (the replay reproduces the native P to {replay:.1e}).")
    event = jump > 10 * stiff
    seeds = [1000 + s for s in range(8)]
    pool = femxdem.RevBatch(problem, len(seeds), seeds=seeds, assign="same", cache=cache)
    for j in range(1, k + 1):
        pool.evaluate(np.repeat(gn["F"][j][g].reshape(1, 2, 2), len(seeds), 0))
        pool.commit()
    Pp, _ = pool.evaluate(np.repeat(gn["F"][k][g].reshape(1, 2, 2), len(seeds), 0), tangent=False)
    scatter = float(np.std(Pp.reshape(len(seeds), 4), axis=0, ddof=1).max())
    rep.text(f"- Sample-to-sample scatter of P at that point (8 other packings along the same F history): "
             f"std {scatter:.3e}; the two codes' P differ by {dP[g]:.3e}.")
    rep.check(f"step {k}: the divergence is a contact event (|ΔP|/|ΔF| > 10 |A|)", jump / (10 * stiff), 1.0,
              ok=event)
    rep.check(f"step {k}: the divergence at point {g} is within the sample-to-sample scatter", dP[g] / scatter, 1.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    mode = "quick" if a.quick else "full"
    out = os.path.join(HERE, "out", f"dolfinx_{mode}")
    os.makedirs(out, exist_ok=True)
    report_file = os.path.join(out, "DOLFINX_REPORT.md") if a.quick else os.path.join(HERE, "DOLFINX_REPORT.md")
    if not os.path.exists(BIN):
        raise SystemExit(f"compare_dolfinx: no {BIN} (cargo build --release)")
    rep = Report()
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    log(f"compare_dolfinx ({mode}): tolerances: analytic {TOL_ANALYTIC:g}, FE² {TOL_FE2:g}, MPI {TOL_MPI:g}")

    # (i) analytic material ------------------------------------------------------------------
    rep.text("## (i) Analytic material: native FE against dolfinx")
    rep.text()
    rep.text("examples/fe_neohookean.json (neo-Hookean μ = 1, λ = 2, rough platens, top down by 15 %, "
             "follower side pressure 0.1)" + (", a 2 × 4 copy in 4 steps" if a.quick else ", as shipped") +
             f"; Newton tightened to {TIGHT['residual_rtol']:g}. Largest relative reaction difference over the "
             "steps and tags (vector norms):")
    rep.text()
    rep.text("| element | dolfinx UFL form | dolfinx + NeoHookeanBatch | UFL vs batch |")
    rep.text("|---|---|---|---|")
    for el in ["t3", "t6"]:
        def edit(p, el=el):
            p["mesh"]["rectangle"]["element"] = el
            if a.quick:
                p["mesh"]["rectangle"]["cells"] = [2, 4]
                p["steps"] = 4
            p["newton"] = dict(TIGHT)
            p["output_every"] = 0
        prob = write_problem(os.path.join(ROOT, "examples", "fe_neohookean.json"),
                             os.path.join(out, f"neohookean_{el}.json"), edit)
        d_nat, d_ufl, d_bat = (os.path.join(out, f"neohookean_{el}_{s}") for s in ("native", "ufl", "batch"))
        native(prob, d_nat)
        dolfinx(prob, d_ufl, "ufl")
        dolfinx(prob, d_bat, "femxdem")
        rn, ru, rb = reactions(d_nat), reactions(d_ufl), reactions(d_bat)
        e_u = compare_reactions(rn, ru)[1].max()
        e_b = compare_reactions(rn, rb)[1].max()
        e_ub = compare_reactions(ru, rb)[1].max()
        rep.check(f"(i) {el}: native vs dolfinx UFL neo-Hookean", e_u, TOL_ANALYTIC)
        rep.check(f"(i) {el}: native vs dolfinx + femxdem.NeoHookeanBatch", e_b, TOL_ANALYTIC)
        rep.text(f"| {el.upper()} | {e_u:.2e} | {e_b:.2e} | {e_ub:.2e} |")
    rep.text()

    # (ii) FE² with DEM REVs -------------------------------------------------------------------
    rep.text("## (ii) FE² with DEM REVs: native against dolfinx")
    rep.text()
    rep.text("The same mesh, the same REV per Gauss point (dolfinx's quadrature points matched to femxdem's "
             "Gauss points by coordinates within 1e-12, so per-point seeds agree), 100-disc periodic REVs with "
             "the fixed-step protocol (P(F) deterministic) and the contact-stiffness tangent, the same Newton "
             "on both sides (femxdem's own natively, PETSc's SNES with femxdem's convergence test in dolfinx: "
             "full Newton with Aitken relaxation, Dirichlet rows and columns replaced, the prescribed "
             "increment lifted), converged to residual_rtol 1e-12.")
    rep.text()
    rep.text("| problem | Gauss points | steps | max relative reaction difference | worst step | det Q sign pattern | "
             "Newton iterations native / dolfinx |")
    rep.text("|---|---|---|---|---|---|---|")
    fe2 = [("biaxial", "fe2_biaxial_small.json", None), ("shear", "fe2_shear_small.json", None)]
    if not a.quick:
        def longer(p):
            p["mesh"]["rectangle"]["cells"] = [2, 4]
            p["steps"] = 8
            p["dirichlet"][2]["uy"] = -0.008
        fe2.append(("biaxial 2 × 4", "fe2_biaxial_small.json", longer))
    timings = {}
    for name, fname, edit in fe2:
        src = os.path.join(HERE, "problems", fname)
        prob = write_problem(src, os.path.join(out, f"fe2_{name.replace(' ', '_')}.json"), edit or (lambda p: None))
        d_nat, d_dx = os.path.join(out, f"fe2_{name.replace(' ', '_')}_native"), \
            os.path.join(out, f"fe2_{name.replace(' ', '_')}_dolfinx")
        w_nat, err_nat = native(prob, d_nat)
        cache = os.path.join(d_nat, "packings")
        w_dx, _ = dolfinx(prob, d_dx, cache=cache)
        steps, rel = compare_reactions(reactions(d_nat), reactions(d_dx))
        gn, gd = gauss(d_nat), gauss(d_dx)
        same_sign = bool(np.array_equal(np.sign(gn["detq"]), np.sign(gd["detq"]), equal_nan=True))
        bad = np.nonzero(rel > TOL_FE2)[0]
        it_n = int(sum(v for (s, t), v in _iters(d_nat).items() if t == 0))
        it_d = int(sum(v for (s, t), v in _iters(d_dx).items() if t == 0))
        rep.text(f"| {name} | {gn['P'].shape[1]} | {len(steps) - 1} | {rel.max():.2e} | {int(steps[rel.argmax()])} | "
                 f"{'same' if same_sign else 'differs'} ({int((gn['detq'] > 0).sum())} of {gn['detq'].size} "
                 f"positive) | {it_n} / {it_d} |")
        if len(bad):
            k = int(steps[bad[0]])
            rep.check(f"(ii) {name}: reactions before the first event (steps < {k})",
                      rel[: bad[0]].max() if bad[0] > 0 else 0.0, TOL_FE2)
            event_analysis(prob, d_nat, d_dx, k, cache, rep)
        else:
            rep.check(f"(ii) {name}: reactions at every step", rel.max(), TOL_FE2)
        rep.check(f"(ii) {name}: det Q sign pattern over the Gauss points and steps", 0.0 if same_sign else 1.0,
                  0.0, ok=same_sign)
        timings[name] = (w_nat, w_dx, err_nat, d_dx)
    rep.text()

    # (iii) MPI ----------------------------------------------------------------------------------
    rep.text("## (iii) MPI: dolfinx under `mpirun -n 2` against serial dolfinx")
    rep.text()
    rep.text("Each rank evaluates the Gauss points of the cells it owns (its RevBatch is built with "
             "`points=` their global indices, so every REV is the serial run's); one rayon thread per rank.")
    rep.text()
    rep.text("| problem | max relative reaction difference | wall serial, 1 thread | wall serial, 2 rayon threads | "
             "wall 2 ranks × 1 thread | Newton iterations serial / 2 ranks |")
    rep.text("|---|---|---|---|---|---|")
    mpi_cases = [("neo-Hookean T6", os.path.join(out, "neohookean_t6.json"), os.path.join(out, "neohookean_t6_batch"), None),
                 ("biaxial FE²", os.path.join(out, "fe2_biaxial.json"), os.path.join(out, "fe2_biaxial_dolfinx"),
                  os.path.join(out, "fe2_biaxial_native", "packings"))]
    if not a.quick:
        mpi_cases.append(("biaxial 2 × 4 FE²", os.path.join(out, "fe2_biaxial_2_×_4.json"),
                          os.path.join(out, "fe2_biaxial_2_×_4_dolfinx"),
                          os.path.join(out, "fe2_biaxial_2_×_4_native", "packings")))
    for name, prob, d_serial, cache in mpi_cases:
        w1, _ = dolfinx(prob, d_serial + "_1thread", cache=cache, threads=1)
        w0, _ = dolfinx(prob, d_serial + "_2threads", cache=cache, threads=2)
        d2 = d_serial + "_mpi2"
        w2, _ = dolfinx(prob, d2, ranks=2, cache=cache)
        e = compare_reactions(reactions(d_serial), reactions(d2))[1].max()
        rep.check(f"(iii) {name}: mpirun -n 2 vs serial", e, TOL_MPI)
        its = [sum(v for (s, t), v in _iters(d).items() if t == 0) for d in (d_serial, d2)]
        rep.text(f"| {name} | {e:.2e} | {w1:.2f} s | {w0:.2f} s | {w2:.2f} s | {its[0]} / {its[1]} |")
    rep.text()
    rep.text("Wall times are whole processes (Python start-up, JIT-cached forms, REV packings read from the "
             "native run's cache) on this 2-core machine. A serial run already evaluates its batch on both cores "
             "(rayon), so two ranks of one thread each use the same cores; they also partition the assembly and "
             "the solve, and their round-off (a different summation order) can change the Aitken iterates and so "
             "the iteration count, not the converged solution.")
    rep.text()

    # (iv) overhead --------------------------------------------------------------------------------
    rep.text("## (iv) Overhead per Newton iteration outside the material and the linear solve")
    rep.text()
    size = [8, 8] if a.quick else [32, 32]

    def big(p):
        p["mesh"]["rectangle"]["cells"] = size
        p["steps"] = 2
        p["newton"] = dict(TIGHT)
        p["output_every"] = 0
    prob = write_problem(os.path.join(ROOT, "examples", "fe_neohookean.json"), os.path.join(out, "overhead_t6.json"), big)
    _, err = native(prob, os.path.join(out, "overhead_native"))
    (n_out, mat, fac, sol), n_it = native_iteration_costs(err)
    dolfinx(prob, os.path.join(out, "overhead_dolfinx"))
    with open(os.path.join(out, "overhead_dolfinx", "timing.json")) as fh:
        tj = json.load(fh)
    # dolfinx's timers include the first assembly of each step and the initial one (3 here),
    # which the native iterations do not count: per assembly, and per solve.
    it = tj["iterations"] + 3
    d_out = (tj["F"] + tj["write"] + tj["assemble"]) / it
    d_mat, d_sol = tj["material"] / it, tj["solve"] / tj["iterations"]
    rep.text(f"A {size[0]} × {size[1]} T6 neo-Hookean block ({tj['dofs']} dofs, {tj['points']} Gauss points), "
             f"per Newton iteration (means over {n_it} native and {tj['iterations']} dolfinx iterations):")
    rep.text()
    rep.text("| | outside material and solve | material | linear solve (LU factor + solve) |")
    rep.text("|---|---|---|---|")
    rep.text(f"| native (Rust: F, assembly into the fixed pattern) | {n_out * 1e3:.2f} ms | {mat * 1e3:.3f} ms | "
             f"{(fac + sol) * 1e3:.2f} ms (faer) |")
    rep.text(f"| dolfinx + pyo3 (Expression.eval of F, copy into x.array, PETSc assembly of J and R) | "
             f"{d_out * 1e3:.2f} ms | {d_mat * 1e3:.3f} ms | {d_sol * 1e3:.2f} ms (MUMPS) |")
    rep.text()
    rep.text(f"dolfinx's overhead is {d_out / max(n_out, 1e-12):.1f}× the native one here "
             f"(F {tj['F'] / it * 1e3:.2f} ms, copy {tj['write'] / it * 1e3:.2f} ms, assembly "
             f"{tj['assemble'] / it * 1e3:.2f} ms per iteration).")
    F = np.tile(np.eye(2), (100000, 1, 1)) * 1.01
    costs = {}
    for n in [1, 100, 10000, 100000]:
        bb = femxdem.NeoHookeanBatch(n, 1.0, 2.0)
        Fn = F[:n].copy()
        reps = max(3, int(2e5 // n))
        ts = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(reps):
                bb.evaluate(Fn)
            ts.append((time.perf_counter() - t0) / reps)
        costs[n] = min(ts)
    per_point = (costs[100000] - costs[1]) / (100000 - 1)
    native_pp = mat / tj["points"]
    rep.text()
    rep.text("pyo3 call cost (NeoHookeanBatch.evaluate with the tangent, min of 5): "
             + ", ".join(f"{n} point(s) {c * 1e6:.1f} µs" for n, c in costs.items())
             + f"; a fixed {costs[1] * 1e6:.1f} µs per call and {per_point * 1e9:.0f} ns per point, against "
             f"{native_pp * 1e9:.0f} ns per point for the same law inside the native solver (material time per "
             "iteration / Gauss points). One call per Newton iteration: the call cost is negligible against an REV "
             "(≈ 0.5 ms per 100-disc point at 100 DEM steps).")
    rep.text()
    for name, (w_nat, w_dx, err_nat, d_dx) in timings.items():
        (asm, mat, fac, sol), n_it = native_iteration_costs(err_nat)
        tot = asm + mat + fac + sol
        with open(os.path.join(d_dx, "timing.json")) as fh:
            tj = json.load(fh)
        rep.text(f"FE² {name}: per Newton iteration native {tot * 1e3:.2f} ms (REVs {mat * 1e3:.2f} ms, outside "
                 f"REVs and solve {asm * 1e3:.3f} ms), dolfinx "
                 f"{tj['run_s'] / max(tj['iterations'], 1) * 1e3:.2f} ms (whole loop; REVs "
                 f"{tj['material'] / max(tj['iterations'], 1) * 1e3:.2f} ms, the batch call as Python sees it); whole "
                 f"runs {w_nat:.2f} s native (packings prepared, or read from its cache when an earlier run left "
                 f"them) and {w_dx:.2f} s dolfinx (packings read from the native run's cache).")
    rep.text()

    # Report ---------------------------------------------------------------------------------------
    ok = all(c[3] for c in rep.checks)
    head = [f"# femxdem against dolfinx 0.5.2 ({mode})", "",
            f"Written by `validation/compare_dolfinx.py{' --quick' if a.quick else ''}` in "
            f"{time.perf_counter() - t_start:.0f} s. Tolerances, fixed before the runs: analytic material "
            f"{TOL_ANALYTIC:g}, FE² {TOL_FE2:g} at every step, MPI {TOL_MPI:g} (relative reaction differences). "
            f"Raw runs: `validation/out/dolfinx_{mode}/`. Machine: {os.cpu_count()} cores, load average "
            f"{load0:.1f} at the start and {os.getloadavg()[0]:.1f} at the end (timings include whatever else ran).",
            "",
            f"**{sum(c[3] for c in rep.checks)} of {len(rep.checks)} checks pass.**", "",
            "| check | value | tolerance | |", "|---|---|---|---|"]
    head += [f"| {n} | {v:.2e} | {t:.0e} | {'ok' if o else 'FAIL'} |" for n, v, t, o, _ in rep.checks]
    with open(report_file, "w") as fh:
        fh.write("\n".join(head + [""] + rep.lines) + "\n")
    log(f"compare_dolfinx: report {os.path.relpath(report_file, ROOT)}")
    log(f"compare_dolfinx ({mode}): {sum(c[3] for c in rep.checks)} passed, {sum(not c[3] for c in rep.checks)} failed")
    sys.exit(0 if ok else 1)


def _iters(d):
    """{(step, tag index): newton iterations} of a reaction.csv."""
    t = femxdem.read_table(os.path.join(d, "reaction.csv"))
    out, seen = {}, {}
    for s, n in zip(t["step"].astype(int), t["newton_iters"].astype(int)):
        k = seen.get(s, 0)
        out[(s, k)] = n
        seen[s] = k + 1
    return out


if __name__ == "__main__":
    main()

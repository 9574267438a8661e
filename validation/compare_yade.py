#!/usr/bin/env python3
"""Cross-validation of femxdem's REV against YADE on the same packings.

    python validation/compare_yade.py --quick     # N = 400, 2 seeds, to 2 % strain, elastic check (CI)
    python validation/compare_yade.py --full      # N = 1024 and 3025, 8 seeds, periodic and walls, to alpha = 1
    options: --jobs J (parallel runs, default 2), --out DIR, --report-only (run nothing: report the runs
    already finished; a group with a missing run is listed as pending, not as passed), --only condensed
    (the condensed group alone, and its report only)

Groups: elastic, paths, onset (full), dt convergence, and condensed: YADE exports its relaxed states at the
tangent rows, `femxdem condense` condenses them, and their det Q is compared with femxdem's own condensed rows
(YADE_CONDENSED.md).

femxdem prepares every packing (`femxdem prepare`); YADE loads it through yade_scripts/rev_*.py, which
take the same scene file. femxdem runs with "clip_tension": false and "torque_arm": "contact_point", the settings that reproduce YADE's
Law2_ScGeom_FrictViscoPhys_CundallStrackVisco (no clipping of a tensile total normal force, |ft| <= mu|fn|,
torque arm r - delta/2).
Path: the paper's biaxial test F = I + alpha*diag(0.2, -0.2) at I = 1e-3 (strain = 0.2 alpha).

Exit code 0 when every check passes, 1 when one fails (the report says which), 2 for bad arguments.
The tolerances below are fixed before anything runs; a failure is reported, not tuned away.
"""
import argparse
import concurrent.futures as cf
import glob
import json
import math
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import (combined_se, load_scene, mean_std, num, onset_alpha, read_csv, read_header,  # noqa: E402
                    run_timed, set_fields, write_scene)

NAN = float("nan")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# FEMXDEM_BIN: a copy of the binary for a long run, so that a rebuild meanwhile does not change it.
BIN = os.environ.get("FEMXDEM_BIN") or os.path.join(ROOT, "target", "release", "femxdem")

# ---------------------------------------------------------------------------------------------- tolerances
TOL = {
    # (i) elastic response to a strain increment of 1e-4 from the prepared state: each component of the
    # stress increments dP = B*eps whose size is at least 5 % of the largest differs by at most 1 %
    # relative; a smaller component differs by at most 1 % of the largest.
    "elastic_eps": 1e-4,
    "elastic_rel": 0.01,
    "elastic_major": 0.05,
    # (ii) ensemble paths at every 1 % of strain: |mean_femxdem - mean_yade| <= 2 x combined standard
    # error, for q/p and p/sigma0; peak q/p within 3 %, final q/p within 5 % (relative, ensemble means).
    "path_se_factor": 2.0,
    "peak_rel": 0.03,
    "final_rel": 0.05,
    # (iii) onset of det Q <= 0 (first tangent row, same protocol): |mean difference| <= 2 x ensemble std.
    "onset_std_factor": 2.0,
    # (v) the condensed tangent across codes: YADE's states at the tangent rows, relaxed as femxdem relaxes its
    # own (unbalanced <= 1e-4), read onto the same packing by `femxdem condense` (normal forces within 1 % of the
    # mean |fn|, a contact touching in one code only counted with its force against zero: at an overlap of
    # round-off, contacts graze in one code and not in the other; Love stress within 1e-3 relative) and condensed with
    # femxdem's operator; against femxdem's own condensed rows: at the start (the same packing relaxed by each
    # code) min det Q and B within 5 % in each sample; at every row the ensemble means of min det Q within
    # 2 x combined standard error; the onset (first row with min det Q <= 0) in as many samples and its mean
    # within 2 x combined standard error.
    "condensed_fn_diff": 0.01,
    "condensed_stress_diff": 1e-3,
    "condensed_start_rel": 0.05,
    "condensed_se_factor": 2.0,
}

MODES = {
    "quick": dict(sizes=[400], seeds=2, boundaries=["periodic", "walls"], alpha_end=0.1,
                  onset=None, dt_conv=dict(n=400, factors=[0.08, 0.04, 0.02, 0.01, 0.005], alpha_end=0.02),
                 condensed=dict(n=400, seeds=2, alpha_end=0.1)),
    "full": dict(sizes=[1024, 3025], seeds=8, boundaries=["periodic", "walls"], alpha_end=1.0,
                 onset=dict(n=1024, seeds=8, alpha_end=1.0),
                 dt_conv=dict(n=1024, factors=[0.08, 0.04, 0.02, 0.01], alpha_end=0.02),
                 condensed=dict(n=1024, seeds=4, alpha_end=1.0)),
}
STRAIN_PER_ALPHA = 0.2
OUTPUT_EVERY = 0.01  # rows every 0.2 % strain; compared at every 1 % (every 5th row)
COMPARE_EVERY = 5


def log(msg):
    print("compare_yade: " + msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------- running
def run_cmd(cmd, logfile, env=None, cwd=ROOT):
    e = dict(os.environ)
    e.update(env or {})
    with open(logfile, "w") as f:
        return run_timed(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=e, cwd=cwd)


def yade_exe():
    return shutil.which("yade")


class Job:
    """One run of one code; skipped when its DONE marker exists for the same scene text (a rerun
    resumes a study; delete the output folder after changing a code)."""

    def __init__(self, name, code, scene, out, boundary):
        self.name, self.code, self.scene, self.out, self.boundary = name, code, scene, out, boundary

    def done_file(self):
        return os.path.join(self.out, "DONE.json")

    def run(self):
        with open(self.scene) as f:
            scene_text = f.read()
        if os.path.isfile(self.done_file()):
            with open(self.done_file()) as f:
                info = json.load(f)
            if info.get("scene") == scene_text:
                return info
        os.makedirs(self.out, exist_ok=True)
        logf = os.path.join(self.out, "run.log")
        if self.code == "femxdem":
            rc, secs = run_cmd([BIN, "rev", self.scene, "--out", self.out], logf, env={"RAYON_NUM_THREADS": "1"})
        else:
            script = os.path.join(ROOT, "yade_scripts", "rev_%s.py" % self.boundary)
            rc, secs = run_cmd([yade_exe(), "-n", "-j1", "-x", script, self.scene, self.out], logf,
                               env={"PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"})
        if rc != 0:
            tail = open(logf).read().strip().splitlines()[-3:]
            raise RuntimeError("%s (%s) failed with exit %d: %s" % (self.name, self.code, rc, " | ".join(tail)))
        info = {"seconds": secs, "scene": scene_text}
        with open(self.done_file(), "w") as f:
            json.dump(info, f)
        return info


def run_all(jobs, workers):
    results = {}
    with cf.ThreadPoolExecutor(max_workers=workers) as ex:
        futs = {ex.submit(j.run): j for j in jobs}
        for k, fu in enumerate(cf.as_completed(futs)):
            j = futs[fu]
            results[j.name] = fu.result()
            log("%d/%d %s" % (k + 1, len(jobs), j.name))
    return results


def prepare(out, n, seed, boundary, dry=False):
    path = os.path.join(out, "packings", "%s_N%d_s%d.json" % (boundary, n, seed))
    if not os.path.isfile(path) and not dry:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        rc, _ = run_cmd([BIN, "prepare", "--n", str(n), "--seed", str(seed), "--boundary", boundary,
                         "--out", path], path + ".log")
        if rc != 0:
            raise RuntimeError("femxdem prepare failed: see %s.log" % path)
    return path


def scene(path, packing, boundary, alpha_end, tangent=None, dt_factor=None, output_every=OUTPUT_EVERY):
    d = load_scene(os.path.join(ROOT, "examples", "biaxial_isochoric_400.json"))
    fields = {
        "description": "cross-validation against YADE: " + d["description"],
        "packing": packing,
        # The example states sample.n = 400; femxdem refuses a packing of another size against it.
        "sample.n": load_scene(packing)["summary"]["n"],
        # YADE's CundallStrackVisco: no clipping (|ft| <= mu|fn|), torque arm r - delta/2.
        "contact.clip_tension": False,
        "contact.torque_arm": "contact_point",
        "boundary": "periodic" if boundary == "periodic" else {"walls": {"mu": 0.0}},
        "loading.alpha_end": alpha_end,
        "loading.output_every": output_every,
    }
    if dt_factor is not None:
        fields["numerics.dt_factor"] = dt_factor
    if tangent is not None:
        fields["tangent"] = tangent
    return write_scene(set_fields(d, fields), path)


TANGENT_PATH = {"every": 5, "kind": "perturbation", "df": 0.1, "eps": 2e-6, "scheme": "forward",
                "inertial": 1e-4, "sliding": "keep_kt", "unbalanced": 1e-4,
                # YADE's saveTmp/loadTmp runs leave the rattlers as the relaxation left them.
                "rattlers": "moving"}


# femxdem's default tangent; YADE exports its relaxed states at these rows for `femxdem condense`.
TANGENT_CONDENSED = {"every": 5, "kind": "condensed", "sliding": "keep_kt", "geometric": True, "unbalanced": 1e-4}


def engine_bench(out, scenes, steps=4000):
    """Engine cost alone, one thread each, one after the other: YADE's engines with velGrad held (no Python
    per step) on the seed-1 periodic packing of each size, and `femxdem bench` (its own sample of the same
    size and law). Cached in OUT/bench.json."""
    f = os.path.join(out, "bench.json")
    if os.path.isfile(f):
        with open(f) as fh:
            cached = json.load(fh)
        if cached.get("sizes") == sorted(scenes):
            return cached["rows"]
    rows_ = []
    for n in sorted(scenes):
        script = os.path.join(ROOT, "yade_scripts", "rev_periodic.py")
        r = subprocess.run([yade_exe(), "-n", "-j1", "-x", script, "--bench", scenes[n], str(steps)], cwd=ROOT,
                           capture_output=True, text=True, stdin=subprocess.DEVNULL,
                           env=dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1"))
        y = [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith("{")]
        r2 = subprocess.run([BIN, "bench", "--sizes", str(n), "--steps", str(steps), "--json"], cwd=ROOT,
                            capture_output=True, text=True, env=dict(os.environ, RAYON_NUM_THREADS="1"))
        fx = json.loads(r2.stdout) if r2.returncode == 0 else []
        if y and fx:
            rows_.append((n, y[0]["ns_per_particle_step"], fx[0]["ns_per_particle_step"]))
        else:
            log("bench for N = %d failed: %s %s" % (n, r.stderr[-200:], r2.stderr[-200:]))
    with open(f, "w") as fh:
        json.dump({"sizes": sorted(scenes), "rows": rows_}, fh)
    return rows_


# ---------------------------------------------------------------------------------------------- reading
def rows(out):
    return read_csv(os.path.join(out, "path.csv"))


def header(out):
    return read_header(os.path.join(out, "path.csv"))


B_NAMES = ["B%d%d%d%d" % (i, j, k, l) for i in (1, 2) for j in (1, 2) for k in (1, 2) for l in (1, 2)]


# ---------------------------------------------------------------------------------------------- checks
class Verdicts:
    def __init__(self):
        self.items = []

    def add(self, name, ok, detail):
        self.items.append((name, bool(ok), detail))
        log("%s %s: %s" % ("PASS" if ok else "FAIL", name, detail))

    def failed(self):
        return [i for i in self.items if not i[1]]


def elastic_check(res, v):
    """res: list of (label, femxdem row 0, yade row 0)."""
    table = []
    for label, a, b in res:
        # The wall box cannot shear in YADE: those columns are NaN there and not compared.
        bf = [num(a, c) for c in B_NAMES]
        by = [num(b, c) for c in B_NAMES]
        both = [(x, y) for x, y in zip(bf, by) if x == x and y == y]
        big = max([max(abs(x), abs(y)) for x, y in both] or [float("nan")])
        worst_major = worst_minor = 0.0
        for x, y in both:
            if max(abs(x), abs(y)) >= TOL["elastic_major"] * big:
                worst_major = max(worst_major, abs(x - y) / max(abs(x), abs(y)))
            else:
                worst_minor = max(worst_minor, abs(x - y) / big)
        ok = len(both) >= 8 and worst_major <= TOL["elastic_rel"] and worst_minor <= TOL["elastic_rel"]
        table.append((label, bf, by, worst_major, worst_minor, ok))
        v.add("elastic %s" % label, ok, "%d components: major max rel. diff %.2e, minor max diff %.2e of max|dP| (tol %g)"
              % (len(both), worst_major, worst_minor, TOL["elastic_rel"]))
    return table


def path_check(group, ff, yy, v):
    """ff, yy: lists of row lists (one per sample). Returns table rows."""
    n_rows = min(min(len(r) for r in ff), min(len(r) for r in yy))
    table = []
    ok_all = True
    worst = 0.0
    exceed = total = 0
    for k in range(COMPARE_EVERY, n_rows, COMPARE_EVERY):
        alpha = num(ff[0][k], "alpha")
        line = [alpha * STRAIN_PER_ALPHA]
        for col in ("q_over_p", "p"):
            f_stats = mean_std([num(r[k], col) for r in ff])
            y_stats = mean_std([num(r[k], col) for r in yy])
            (mf, sf, _), (my, sy, _) = f_stats, y_stats
            se = combined_se(f_stats, y_stats)
            d = abs(mf - my)
            ok = d <= TOL["path_se_factor"] * se + 1e-12
            ok_all &= ok
            exceed += not ok
            total += 1
            worst = max(worst, d / (TOL["path_se_factor"] * se) if se > 0 else (0.0 if d == 0 else float("inf")))
            line += [mf, sf, my, sy, d, TOL["path_se_factor"] * se, ok]
        table.append(line)
    # Every comparison at 2 SE has about a 5 % chance of exceeding it for statistically identical ensembles, so
    # the count of exceedances is reported beside the verdict (the verdict itself is the stated tolerance).
    # Levels are correlated (the same samples all along), so this sign count is a hint of a bias, not a test.
    higher = sum(1 for ln in table if ln[3] > ln[1])
    v.add("paths %s" % group, ok_all, "%d strain levels x (q/p, p): %d of %d beyond 2 SE (about %.1f expected by "
          "chance alone), worst abs(diff) / (2 SE) = %.2f; YADE's mean q/p above femxdem's at %d of %d levels"
          % (len(table), exceed, total, 0.0455 * total, worst, higher, len(table)))
    peaks = []
    for name, tol, pick in (("peak", TOL["peak_rel"], max), ("final", TOL["final_rel"], lambda xs: xs[-1])):
        mf = mean_std([pick([num(r, "q_over_p") for r in rr]) for rr in ff])
        my = mean_std([pick([num(r, "q_over_p") for r in rr]) for rr in yy])
        rel = abs(mf[0] - my[0]) / abs(my[0])
        v.add("%s q/p %s" % (name, group), rel <= tol, "femxdem %.4f +- %.4f, YADE %.4f +- %.4f: %.2f %% (tol %g %%)"
              % (mf[0], mf[1], my[0], my[1], 100 * rel, 100 * tol))
        peaks.append((name, mf, my, rel, tol, rel <= tol))
    return table, peaks


def onset_check(ff, yy, v):
    of = [onset_alpha(r) for r in ff]
    oy = [onset_alpha(r) for r in yy]
    mf, sf, nf = mean_std(of)
    my, sy, ny = mean_std(oy)
    std = max(sf, sy)
    ok = nf > 0 and ny > 0 and abs(mf - my) <= TOL["onset_std_factor"] * std + 1e-12
    v.add("onset", ok, "femxdem %.3f +- %.3f (%d of %d samples), YADE %.3f +- %.3f (%d of %d): abs(diff) %.3f, 2 std %.3f"
          % (mf, sf, nf, len(of), my, sy, ny, len(oy), abs(mf - my), TOL["onset_std_factor"] * std))
    return of, oy, (mf, sf, nf), (my, sy, ny), ok


# ---------------------------------------------------------------------------------------------- (v) condensed
B_COLS = ["B%d%d%d%d" % (i, j, k, l) for i in (1, 2) for j in (1, 2) for k in (1, 2) for l in (1, 2)]


def condense_yade(job, scene_path):
    """femxdem's condensed tangent of the states a YADE run exported, into its condensed.csv. Always
    recomputed (a second per state): a table left by another build is never read."""
    states = sorted(glob.glob(os.path.join(job.out, "states", "row_*.json")))
    table = os.path.join(job.out, "condensed.csv")
    if os.path.exists(table):
        os.remove(table)
    if not states:
        return []
    rc, _ = run_cmd([BIN, "condense", scene_path] + states + ["--out", table], table + ".log")
    if rc != 0:
        raise RuntimeError("femxdem condense failed on %s: see %s.log" % (job.name, table))
    return read_csv(table)


def first_onset(rows):
    """alpha of the first row (in alpha order) with min det Q <= 0; NaN when none."""
    for a in sorted(rows):
        if num(rows[a], "detq_min") <= 0.0:
            return a
    return NAN


def condensed_check(samples, v):
    """samples: per seed, (femxdem's path rows, the condensed rows of YADE's states). Returns the report's
    tables: the per-sample start comparison, the per-row ensemble table and the onsets."""
    key = lambda r: round(num(r, "alpha"), 9)  # noqa: E731
    fx = [{key(r): r for r in ff if r["detq_min"] != ""} for ff, _ in samples]
    yd = [{key(r): r for r in yy} for _, yy in samples]
    imp = [r for y in yd for r in y.values()]
    worst = lambda c: max((num(r, c) for r in imp), default=NAN)  # noqa: E731
    lost = sum(int(r["contacts"]) - int(r["matched"]) for r in imp)
    extra = sum(int(r["extra"]) for r in imp)
    ok = bool(imp) and worst("fn_diff") <= TOL["condensed_fn_diff"] \
        and worst("stress_diff") <= TOL["condensed_stress_diff"]
    v.add("condensed: YADE states read", ok,
          "%d states, %d contacts: %d not found touching (largest |fn| among them %.1e of the mean), %d extra; max fn "
          "difference %.2e of the mean |fn| (a contact on one side only against zero; tol %g), max Love stress "
          "difference %.2e (tol %g); unbalanced ratio of the states %.1e to %.1e in femxdem (YADE %.1e to %.1e)"
          % (len(imp), sum(int(r["contacts"]) for r in imp), lost, worst("missing_force"), extra, worst("fn_diff"),
             TOL["condensed_fn_diff"], worst("stress_diff"),
             TOL["condensed_stress_diff"], min((num(r, "unbalanced") for r in imp), default=NAN), worst("unbalanced"),
             min((num(r, "unbalanced_file") for r in imp), default=NAN), worst("unbalanced_file")))
    start = []
    for f, y in zip(fx, yd):
        a0 = min(f) if f else None
        if a0 is None or a0 not in y:
            start.append((NAN, NAN, NAN, NAN))
            continue
        bf = [num(f[a0], c) for c in B_COLS]
        by = [num(y[a0], c) for c in B_COLS]
        qf, qy = num(f[a0], "detq_min"), num(y[a0], "detq_min")
        rb = math.sqrt(sum((a - b) ** 2 for a, b in zip(bf, by))) / math.sqrt(sum(a * a for a in bf))
        start.append((qf, qy, abs(qy - qf) / abs(qf), rb))
    w = max((max(t[2], t[3]) for t in start), default=NAN)
    ok = bool(start) and all(t[2] == t[2] for t in start) and w <= TOL["condensed_start_rel"]
    v.add("condensed: start", ok, "%d samples: max relative difference of min det Q or B %.2e (tol %g)"
          % (len(start), w, TOL["condensed_start_rel"]))
    table, bad = [], 0
    fac = TOL["condensed_se_factor"]
    for a in sorted(set().union(*[set(f) for f in fx])):
        mf = mean_std([num(f[a], "detq_min") for f in fx if a in f])
        my = mean_std([num(y[a], "detq_min") for y in yd if a in y])
        complete = mf[2] == my[2] == len(samples) and len(samples) > 1
        se = combined_se(mf, my) if complete else NAN
        d = abs(mf[0] - my[0])
        ok_a = complete and d <= fac * se
        bad += not ok_a
        table.append((a, mf, my, d, fac * se, ok_a))
    v.add("condensed: det Q along the path", bool(table) and bad == 0,
          "%d rows, %d outside %g combined SE (or with a sample missing)" % (len(table), bad, fac))
    of, oy = [first_onset(f) for f in fx], [first_onset(y) for y in yd]
    mo_f, mo_y = mean_std(of), mean_std(oy)
    end = max((max(f) for f in fx if f), default=NAN)
    if mo_f[2] == 0 and mo_y[2] == 0:
        ok, detail = True, "no row with min det Q <= 0 in either code up to alpha = %g (%d samples)" % (end, len(fx))
    else:
        se = combined_se(mo_f, mo_y) if mo_f[2] and mo_y[2] else NAN
        ok = mo_f[2] == mo_y[2] and abs(mo_f[0] - mo_y[0]) <= fac * se + 1e-12
        detail = "femxdem %.3f +- %.3f (%d of %d samples), YADE states %.3f +- %.3f (%d of %d); 2 SE %.3f" % (
            mo_f[0], mo_f[1], mo_f[2], len(of), mo_y[0], mo_y[1], mo_y[2], len(oy), fac * se)
    v.add("condensed: onset", ok, detail)
    return {"start": start, "rows": table, "onsets": (of, oy, ok, detail)}


def plot_condensed(res, figdir, plt, mode):
    os.makedirs(figdir, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    a = [r[0] for r in res["rows"]]
    for k, lab, mk in ((1, "femxdem's states", "o"), (2, "YADE's states", "s")):
        m = [r[k][0] for r in res["rows"]]
        e = [r[k][1] / math.sqrt(max(r[k][2], 1)) for r in res["rows"]]
        ax.errorbar(a, m, yerr=e, marker=mk, capsize=3, label=lab + " (mean ± SE)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("α (axial strain 0.2 α)")
    ax.set_ylabel("min det Q / σ0²")
    ax.set_title("Condensed tangent of each code's relaxed states", fontsize=10)
    ax.legend()
    fig.text(0.01, 0.01, "%s, %s: python validation/compare_yade.py --%s" % (
        time.strftime("%Y-%m-%d"), common.cpu_model(), mode), fontsize=6, color="0.4")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    f = os.path.join(figdir, "yade_condensed_detq.png")
    fig.savefig(f, dpi=120)
    plt.close(fig)
    return f


def write_condensed_report(path, mode, cfg, res, v, fig, only=None):
    c = cfg["condensed"]
    L = []
    w = L.append
    w("# The condensed tangent across codes: femxdem's operator on YADE's states\n")
    w("Generated by `python validation/compare_yade.py --%s%s` (%s, %s). Periodic cell, N = %d, %d seeds, the "
      "biaxial path F = I + α·diag(0.2, −0.2) at I = 1e-3 to α = %g, the same packings and law in both codes "
      "(see YADE_REPORT.md). At every tangent row (Δα = 0.05) each code relaxes a copy of its path state to an "
      "unbalanced ratio ≤ 1e-4 with F held; YADE writes its copy (positions, velocities, spins, cell, every contact "
      "with fn and its tangential spring: `yade_scripts/femxdem_yade.py`), `femxdem condense` reads it onto the "
      "packing (the contact network and springs kept, fn recomputed from the geometry) and condenses it with "
      "`%s`; femxdem's own rows are the same tangent of its own relaxed copy.\n"
      % (mode, " --only " + only if only else "", time.strftime("%Y-%m-%d"), common.cpu_model(), c["n"], c["seeds"],
         c["alpha_end"],
         json.dumps(TANGENT_CONDENSED)))
    w("## Verdicts\n\n| check | verdict | detail |\n|---|---|---|")
    for name, ok, detail in v.items:
        if name.startswith("condensed"):
            w("| %s | %s | %s |" % (name, "pass" if ok else "**FAIL**", detail))
    w("\n## At the start: the same packing relaxed by each code\n")
    w("| seed | min det Q femxdem | min det Q YADE state | rel. diff | ‖ΔB‖/‖B‖ |\n|---|---|---|---|---|")
    for k, t in enumerate(res["start"]):
        w("| %d | %.1f | %.1f | %.2e | %.2e |" % ((k + 1,) + t))
    w("\n## min det Q along the path (σ0², mean ± std over seeds)\n")
    w("| α | femxdem | YADE states | abs. diff | 2 SE | |\n|---|---|---|---|---|---|")
    for a, mf, my, d, se2, ok in res["rows"]:
        w("| %.2f | %.1f ± %.1f | %.1f ± %.1f | %.1f | %.1f | %s |" % (a, mf[0], mf[1], my[0], my[1], d, se2,
                                                                      "pass" if ok else "**FAIL**"))
    of, oy, ok, detail = res["onsets"]
    w("\n## Onset (first row with min det Q ≤ 0)\n")
    w("| seed | femxdem | YADE states |\n|---|---|---|")
    for k, (a, b) in enumerate(zip(of, oy)):
        w("| %d | %s | %s |" % (k + 1, "none" if a != a else "%.2f" % a, "none" if b != b else "%.2f" % b))
    w("\n%s: %s\n" % ("pass" if ok else "**FAIL**", detail))
    if fig:
        w("![min det Q](%s)\n" % os.path.relpath(fig, os.path.dirname(path)))
    w("A contact that one code finds touching and the other not is at an overlap of round-off; it enters the "
      "force comparison against zero (the verdict gives the largest such force).\n")
    w("The states of the two codes part along the path (a granular packing's trajectory depends on round-off), "
      "so past the start they are compared as ensembles, as the stress paths are.")
    with open(path, "w") as f:
        f.write("\n".join(L) + "\n")


# ---------------------------------------------------------------------------------------------- plots
def plot_paths(groups, figdir):
    plt = common.pyplot(log)
    if plt is None:
        return []
    os.makedirs(figdir, exist_ok=True)
    files = []
    for g, (ff, yy) in groups.items():
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for rr, lab, col in ((ff, "femxdem (Gear PC3)", "C0"), (yy, "YADE (leapfrog)", "C3")):
            n = min(len(r) for r in rr)
            eps = [STRAIN_PER_ALPHA * num(rr[0][k], "alpha") * 100 for k in range(n)]
            for a, c in ((ax[0], "q_over_p"), (ax[1], "p")):
                ms = [mean_std([num(r[k], c) for r in rr]) for k in range(n)]
                m = [x[0] for x in ms]
                s = [x[1] for x in ms]
                a.plot(eps, m, color=col, label=lab + " (%d samples)" % len(rr))
                a.fill_between(eps, [x - y for x, y in zip(m, s)], [x + y for x, y in zip(m, s)], color=col, alpha=0.2)
        ax[0].set_ylabel("q/p")
        ax[1].set_ylabel("p/σ0")
        for a in ax:
            a.set_xlabel("axial strain 0.2α (%)")
            a.grid(alpha=0.3)
        ax[0].legend()
        fig.suptitle("Biaxial path, %s: mean ± std" % g)
        fig.tight_layout()
        fn = os.path.join(figdir, "yade_%s.png" % g.replace(" ", "_").replace("=", ""))
        fig.savefig(fn, dpi=110)
        plt.close(fig)
        files.append(fn)
    return files


# ---------------------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true")
    g.add_argument("--full", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--only", choices=["condensed"], default=None,
                    help="run only this group and write only its report (YADE_REPORT.md is left as it is)")
    args = ap.parse_args()
    mode = "full" if args.full else "quick"
    cfg = MODES[mode]
    if args.jobs < 1:
        print("compare_yade: --jobs must be >= 1, got %d" % args.jobs, file=sys.stderr)
        return 2
    if not yade_exe():
        print("compare_yade: yade is not installed (scripts/install_deps.sh installs it)", file=sys.stderr)
        return 1
    out = os.path.abspath(args.out or os.path.join(ROOT, "validation", "out", "yade_" + mode))
    os.makedirs(out, exist_ok=True)
    if not os.path.isfile(BIN):
        rc, _ = run_cmd(["cargo", "build", "--release", "-q"], os.path.join(out, "build.log"))
        if rc != 0:
            print("compare_yade: cargo build failed (see %s/build.log)" % out, file=sys.stderr)
            return 1
    log("mode %s, tolerances %s" % (mode, json.dumps(TOL)))
    jobs, elastic, paths, onset, dtc, cond = [], [], {}, [], [], []

    def pair(name, sc, boundary):
        a = Job(name + " femxdem", "femxdem", sc, os.path.join(out, name, "femxdem"), boundary)
        b = Job(name + " yade", "yade", sc, os.path.join(out, name, "yade"), boundary)
        jobs.extend([a, b])
        return a, b

    c = cfg["condensed"]
    os.makedirs(os.path.join(out, "scenes"), exist_ok=True)
    for seed in range(1, c["seeds"] + 1):
        pk = prepare(out, c["n"], seed, "periodic", args.report_only)
        tag = "periodic_N%d_s%d" % (c["n"], seed)
        sc = scene(os.path.join(out, "scenes", "condensed_%s.json" % tag), pk, "periodic", c["alpha_end"],
                   tangent=TANGENT_CONDENSED)
        cond.append((sc,) + pair("condensed/" + tag, sc, "periodic"))
    for boundary in ([] if args.only else cfg["boundaries"]):
        for n in cfg["sizes"]:
            grp = "%s N=%d" % (boundary, n)
            paths[grp] = []
            for s in range(1, cfg["seeds"] + 1):
                pk = prepare(out, n, s, boundary, args.report_only)
                d = os.path.join(out, "scenes")
                os.makedirs(d, exist_ok=True)
                tag = "%s_N%d_s%d" % (boundary, n, s)
                el = scene(os.path.join(d, "elastic_%s.json" % tag), pk, boundary, 1e-6,
                           tangent=dict(TANGENT_PATH, every=1, df=0.0, eps=TOL["elastic_eps"]), output_every=1e-6)
                elastic.append(("%s s%d" % (grp, s),) + pair("elastic/" + tag, el, boundary))
                ps = scene(os.path.join(d, "path_%s.json" % tag), pk, boundary, cfg["alpha_end"])
                paths[grp].append(pair("path/" + tag, ps, boundary))
    if cfg["onset"] and not args.only:
        o = cfg["onset"]
        for s in range(1, o["seeds"] + 1):
            pk = prepare(out, o["n"], s, "periodic", args.report_only)
            tag = "periodic_N%d_s%d" % (o["n"], s)
            sc = scene(os.path.join(out, "scenes", "onset_%s.json" % tag), pk, "periodic", o["alpha_end"],
                       tangent=TANGENT_PATH)
            onset.append(pair("onset/" + tag, sc, "periodic"))
    c = cfg["dt_conv"]
    pk = prepare(out, c["n"], 1, "periodic", args.report_only)
    for fct in ([] if args.only else c["factors"]):
        sc = scene(os.path.join(out, "scenes", "dt_%g.json" % fct), pk, "periodic", c["alpha_end"], dt_factor=fct)
        dtc.append((fct,) + pair("dt/c%g" % fct, sc, "periodic"))
    # Cheap and most informative first (elastic, dt, the smaller size, onset, then the largest size), so
    # that an interrupted study has whole groups to report; a rerun resumes.
    stage = lambda j: (not j.name.startswith("elastic"), not j.name.startswith("dt"), "N3025" in j.name,  # noqa: E731
                       j.name.startswith("onset"), j.name.startswith("condensed"))
    jobs.sort(key=stage)
    if args.report_only:
        timing = {}
        for j in jobs:
            try:
                info = json.load(open(j.done_file()))
                if info.get("scene") == open(j.scene).read():
                    timing[j.name] = info
            except (OSError, ValueError):
                pass
        log("report only: %d of %d runs finished" % (len(timing), len(jobs)))
    else:
        log("%d runs on %d workers -> %s" % (len(jobs), args.jobs, out))
        timing = run_all(jobs, args.jobs)
    have = lambda *js: all(j.name in timing for j in js)  # noqa: E731
    pending = sorted(j.name for j in jobs if j.name not in timing)
    elastic = [e for e in elastic if have(e[1], e[2])]
    paths = {g: prs for g, prs in paths.items() if all(have(a, b) for a, b in prs)}
    onset = onset if all(have(a, b) for a, b in onset) else []
    dtc = dtc if all(have(a, b) for _, a, b in dtc) else []
    cond = cond if cond and all(have(a, b) for _, a, b in cond) else []

    v = Verdicts()
    cond_res = None
    if cond:
        cond_res = condensed_check([(rows(a.out), condense_yade(b, sc)) for sc, a, b in cond], v)
        plt = common.pyplot(log)
        cdir = os.path.join(ROOT, "validation", "figures") if mode == "full" else os.path.join(out, "figures")
        cfig = plot_condensed(cond_res, cdir, plt, mode) if plt else None
        crep = os.path.join(ROOT, "validation", "YADE_CONDENSED.md") if mode == "full" else os.path.join(out, "YADE_CONDENSED.md")
        write_condensed_report(crep, mode, cfg, cond_res, v, cfig, args.only)
    if args.only:
        bad = v.failed()
        print("compare_yade %s %s --only %s: %d checks, %d failed, %d runs pending" % (
            "FAIL" if bad or not v.items else "PASS", mode, args.only, len(v.items), len(bad), len(pending)))
        return 1 if bad or not v.items else 0
    # The YADE scripts read femxdem's column list (src/io/path_columns.csv): both tables must agree.
    for _, a, b in (elastic + [(None,) + p for prs in paths.values() for p in prs])[:1]:
        v.add("path.csv columns", header(a.out) == header(b.out), "YADE's header %s femxdem's"
              % ("equals" if header(a.out) == header(b.out) else "differs from"))
    el_table = elastic_check([(lab, rows(a.out)[0], rows(b.out)[0]) for lab, a, b in elastic], v)
    path_tables, groups = {}, {}
    for grp, prs in paths.items():
        ff = [rows(a.out) for a, _ in prs]
        yy = [rows(b.out) for _, b in prs]
        groups[grp] = (ff, yy)
        path_tables[grp] = path_check(grp, ff, yy, v)
    onset_res = None
    if onset:
        onset_res = onset_check([rows(a.out) for a, _ in onset], [rows(b.out) for _, b in onset], v)
    # dt convergence: final stress of each code against the other and against its own finest dt.
    dt_rows = []
    sig = lambda r: [num(r, c) for c in ("sxx", "sxy", "syx", "syy")]  # noqa: E731
    norm = lambda x: math.sqrt(sum(t * t for t in x))  # noqa: E731
    fin_f = {f: sig(rows(a.out)[-1]) for f, a, _ in dtc}
    fin_y = {f: sig(rows(b.out)[-1]) for f, _, b in dtc}
    if dtc:
        finest = min(fin_f)
        for f in sorted(fin_f, reverse=True):
            ref = norm(fin_y[finest])
            dt_rows.append((f, norm([x - y for x, y in zip(fin_f[f], fin_y[f])]) / ref,
                            norm([x - y for x, y in zip(fin_f[f], fin_f[finest])]) / ref,
                            norm([x - y for x, y in zip(fin_y[f], fin_y[finest])]) / ref))
        coarse, fine = dt_rows[0][1], dt_rows[-1][1]
        v.add("dt convergence", fine < coarse, "femxdem-YADE stress difference %.2e at c = %g, %.2e at c = %g"
              % (coarse, dt_rows[0][0], fine, dt_rows[-1][0]))
    # Speed: the path runs of each code, one thread each, in this run.
    sp = {"femxdem": [0.0, 0.0], "yade": [0.0, 0.0], "yade_path_only": [0.0, 0.0]}
    for grp, prs in paths.items():
        for a, b in prs:
            ra = rows(a.out)
            steps = int(ra[-1]["step"]) - int(ra[0]["step"])
            n = int(grp.split("N=")[1])
            sp["femxdem"][0] += timing[a.name]["seconds"]
            sp["femxdem"][1] += steps * n
            with open(os.path.join(b.out, "yade_timing.json")) as f:
                yt = json.load(f)
            sp["yade"][0] += timing[b.name]["seconds"]
            sp["yade"][1] += yt["path_steps"] * n
            sp["yade_path_only"][0] += yt["path_seconds_incl_outputs"]
            sp["yade_path_only"][1] += yt["path_steps"] * n
    ns = {k: 1e9 * s / max(w, 1) for k, (s, w) in sp.items()}
    bench_scenes = {n: os.path.join(out, "scenes", "path_periodic_N%d_s1.json" % n) for n in cfg["sizes"]
                    if os.path.isfile(os.path.join(out, "packings", "periodic_N%d_s1.json" % n))}
    bench = engine_bench(out, bench_scenes) if bench_scenes and not args.report_only else []
    if args.report_only and os.path.isfile(os.path.join(out, "bench.json")):
        bench = json.load(open(os.path.join(out, "bench.json")))["rows"]
    figdir = os.path.join(ROOT, "validation", "figures") if mode == "full" else os.path.join(out, "figures")
    figs = plot_paths(groups, figdir)
    report = os.path.join(ROOT, "validation", "YADE_REPORT.md") if mode == "full" else os.path.join(out, "YADE_REPORT.md")
    run_seconds = sum(t["seconds"] for t in timing.values())
    write_report(report, mode, cfg, v, el_table, path_tables, onset_res, dt_rows, ns, figs, run_seconds,
                 pending, bench)
    bad = v.failed()
    if pending:
        log("%d runs not finished (listed in the report): %s" % (len(pending), ", ".join(pending[:6])))
    if not v.items:
        print("compare_yade FAIL %s: no finished runs to compare" % mode)
        return 1
    summary = "%s: %d checks, %d failed, %d runs pending; speed YADE/femxdem per particle-step = %.1f (path only %.1f); report %s" % (
        mode, len(v.items), len(bad), len(pending), ns["yade"] / max(ns["femxdem"], 1e-300), ns["yade_path_only"] / max(ns["femxdem"], 1e-300), report)
    print(("compare_yade FAIL " if bad else "compare_yade PASS ") + summary)
    return 1 if bad else 0


def write_report(path, mode, cfg, v, el_table, path_tables, onset_res, dt_rows, ns, figs, seconds, pending, bench):
    L = []
    w = L.append
    w("# femxdem against YADE: the same packings, law and paths\n")
    w("Generated by `python validation/compare_yade.py --%s`; the runs took %.0f s of wall time summed over runs "
      "(2 at a time, one thread each; a rerun reuses finished runs). "
      "Sizes %s, %d seeds, boundaries %s, biaxial path F = I + α·diag(0.2, −0.2) at I = 1e-3 to α = %g "
      "(strain %g %%). femxdem runs with `\"clip_tension\": false` and `\"torque_arm\": \"contact_point\"`, which is YADE's "
      "CundallStrackVisco law (no clipping of a tensile normal force, |ft| ≤ μ|fn|, torque arm r − δ/2); YADE loads femxdem's packings and takes the same "
      "scene (`yade_scripts/femxdem_yade.py` prints and writes the parameter mapping in each run's "
      "`yade_params.json`).\n" % (mode, seconds, cfg["sizes"], cfg["seeds"], cfg["boundaries"], cfg["alpha_end"],
                                   100 * STRAIN_PER_ALPHA * cfg["alpha_end"]))
    if pending:
        w("**Incomplete: %d runs have not finished yet**, so the groups that need them are not reported (a rerun "
          "of the same command resumes): %s.\n" % (len(pending), ", ".join(pending)))
    w("## Verdicts\n")
    w("| check | verdict | detail |\n|---|---|---|")
    for name, ok, detail in v.items:
        w("| %s | %s | %s |" % (name, "pass" if ok else "**FAIL**", detail))
    w("\nThe path tolerance is pointwise: at 2 SE each comparison exceeds it about 5 % of the time even for "
      "statistically identical ensembles (about 1.8 of 40 per group), and a group fails on one exceedance. The "
      "detail gives the count observed, and on how many levels YADE's mean q/p is the higher one (the levels share "
      "their samples, so that count hints at a bias; it is not a test).")
    w("\n## Tolerances (fixed in the script before the runs)\n")
    w("- (i) elastic: from the prepared state, the 4 strain increments ε·Δ^{kL} with ε = %g, relaxed to unbalanced "
      "≤ 1e-4; each component of dP = B·ε at least %g %% of the largest: relative difference ≤ %g %%; smaller "
      "components: difference ≤ %g %% of the largest." % (TOL["elastic_eps"], 100 * TOL["elastic_major"],
                                                         100 * TOL["elastic_rel"], 100 * TOL["elastic_rel"]))
    w("- (ii) paths: at every 1 %% of strain, |mean_femxdem − mean_yade| ≤ %g × sqrt(s_f²/n + s_y²/n) for q/p and "
      "p/σ0; peak q/p within %g %%, final q/p within %g %%." % (TOL["path_se_factor"], 100 * TOL["peak_rel"],
                                                              100 * TOL["final_rel"]))
    w("- (iii) onset (first tangent row with min det Q ≤ 0, same 4-perturbation protocol): |difference of the means| "
      "≤ %g × the larger ensemble std.\n" % TOL["onset_std_factor"])
    w("## (i) Elastic response: B = dP/ε (ε = %g)\n" % TOL["elastic_eps"])
    w("| sample | B1111 f / y | B2222 f / y | B1212 f / y | max rel. diff (major) | max diff / max (minor) | verdict |")
    w("|---|---|---|---|---|---|---|")
    for lab, bf, by, wm, wn, ok in el_table:
        w("| %s | %.2f / %.2f | %.2f / %.2f | %.2f / %.2f | %.2e | %.2e | %s |" % (
            lab, bf[0], by[0], bf[15], by[15], bf[5], by[5], wm, wn, "pass" if ok else "FAIL"))
    w("\nBoth codes relax each run until the unbalanced force ratio is ≤ 1e-4, which leaves a stress residual of "
      "order 1e-4·σ0 against increments dP of order 0.1·σ0: differences of order 1e-3 are that floor, not the law.")
    w("\n## (ii) Ensemble paths\n")
    for grp, (table, peaks) in path_tables.items():
        w("### %s\n" % grp)
        w("| strain % | q/p femxdem | q/p YADE | diff / 2SE | p/σ0 femxdem | p/σ0 YADE | diff / 2SE |")
        w("|---|---|---|---|---|---|---|")
        for ln in table:
            e, q, p = ln[0], ln[1:8], ln[8:15]
            fmt = lambda t: "%.4f ± %.4f | %.4f ± %.4f | %.3f / %.3f%s" % (  # noqa: E731
                t[0], t[1], t[2], t[3], t[4], t[5], "" if t[6] else " **FAIL**")
            w("| %.1f | %s | %s |" % (100 * e, fmt(q), fmt(p)))
        for name, mf, my, rel, tol, ok in peaks:
            w("\n%s q/p: femxdem %.4f ± %.4f, YADE %.4f ± %.4f, difference %.2f %% (tolerance %g %%): %s" % (
                name, mf[0], mf[1], my[0], my[1], 100 * rel, 100 * tol, "pass" if ok else "**FAIL**"))
        w("")
    if onset_res:
        of, oy, f, y, ok = onset_res
        w("## (iii) Onset of det Q ≤ 0 (periodic N = %d, tangent every Δα = 0.05, δf = 0.1, ε = 2e-6)\n"
          % cfg["onset"]["n"])
        w("| seed | femxdem | YADE |\n|---|---|---|")
        for k, (a, b) in enumerate(zip(of, oy)):
            w("| %d | %.3f | %.3f |" % (k + 1, a, b))
        w("\nmean ± std: femxdem %.3f ± %.3f, YADE %.3f ± %.3f: %s\n" % (f[0], f[1], y[0], y[1],
                                                                        "pass" if ok else "**FAIL**"))
    else:
        w("## (iii) Onset\n\nNot in the quick mode (`--full` runs it).\n")
    w("## (v) The condensed tangent across codes\n\nfemxdem's condensed operator on YADE's relaxed states against "
      "femxdem's own, at the tangent rows of a periodic path (the `condensed:` verdicts above): YADE_CONDENSED.md "
      "beside this report.\n")
    w("## dt convergence (short path to strain %g %%, periodic, seed 1)\n" % (100 * STRAIN_PER_ALPHA * cfg["dt_conv"]["alpha_end"]))
    if dt_rows:
        w("c is the time-step factor in dt = c·sqrt(m_min/kn); differences are ‖Δσ‖/‖σ‖ of the final stress.\n")
        w("| c | femxdem − YADE | femxdem − femxdem(finest) | YADE − YADE(finest) |\n|---|---|---|---|")
        for f, d, a, b in dt_rows:
            w("| %g | %.2e | %.2e | %.2e |" % (f, d, a, b))
        w("\nEach code converges with dt (its distance to its own finest-dt result falls from %.1e / %.1e at "
          "c = %g to %.1e / %.1e at c = %g). The femxdem − YADE difference goes from %.1e to %.1e: what remains at "
          "the finest dt is the distance between the two codes' dt → 0 limits, a residual model difference (see "
          "the known differences below)." % (dt_rows[0][2], dt_rows[0][3], dt_rows[0][0], dt_rows[-2][2],
                                              dt_rows[-2][3], dt_rows[-2][0], dt_rows[0][1], dt_rows[-1][1]))
    else:
        w("Pending.")
    w("\n## (iv) Speed (the path runs above, one thread each, same machine, same run)\n")
    w("| | ns per particle-step |\n|---|---|")
    w("| femxdem (whole process) | %.1f |" % ns["femxdem"])
    w("| YADE (whole process) | %.1f |" % ns["yade"])
    w("| YADE (path loop only: engines plus the per-step Python that sets velGrad) | %.1f |" % ns["yade_path_only"])
    if ns["femxdem"] > 0:
        w("\nRatio YADE / femxdem: %.1f (whole process), %.1f (path loop only).\n" % (
            ns["yade"] / ns["femxdem"], ns["yade_path_only"] / ns["femxdem"]))
    if bench:
        w("Engines alone (4000 steps of the biaxial path, one thread, run one after the other in this study; YADE "
          "on the seed-1 periodic packing with velGrad held and no Python per step, femxdem `bench` on its own "
          "sample of the same size):\n")
        w("| N | YADE ns/particle-step | femxdem ns/particle-step | ratio |\n|---|---|---|---|")
        for n, y, f in bench:
            w("| %d | %.1f | %.1f | %.1f |" % (n, y, f, y / f))
        w("")
    if figs:
        w("## Figures\n")
        for fn in figs:
            w("![%s](%s)\n" % (os.path.basename(fn), os.path.relpath(fn, os.path.dirname(path))))
    w("## Known differences between the two codes\n")
    w("- Integrators: Gear PC3 (femxdem) against YADE's leapfrog; the dashpot sees the half-step velocity in YADE.")
    w("- YADE rotates the shear spring with the contact normal by an incremental, first-order rotation; femxdem keeps "
      "the scalar spring along t = perp(n), exact in 2D.")
    with open(path, "w") as f:
        f.write("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())

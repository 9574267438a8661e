#!/usr/bin/env python3
"""Speed against error: what each numerical knob costs in wall time and what it buys in accuracy.

    .venv/bin/python validation/speed_vs_error.py           # full: validation/SPEED_VS_ERROR.md, figures/speed_vs_error_*.png
    .venv/bin/python validation/speed_vs_error.py --quick   # a handful of small runs (<= 3 min): validation/out/speed_vs_error_quick/
    options: --out DIR (runs and report of this mode go there), --threads T (FE² Gauss-point threads, default 2)

Three studies, each against a converged reference computed in the same invocation:
  (1) the REV path (the paper's isochoric biaxial F = I + alpha*diag(0.2, -0.2), periodic, N = 1024, seed 1):
      q/p and p along the path against the time-step factor c (numerics.dt_factor), the inertial number I
      (loading.inertial_number), the equilibrium tolerance (loading.relax_at_output with
      loading.equilibrium.unbalanced) and N (independent samples of other sizes against the N = 1024 reference),
      with YADE's points (yade_scripts/rev_periodic.py on the same packing, at two time-step factors);
  (2) the det Q onset along a path with the paper's tangent every few output rows, against delta-f, epsilon, the
      relaxation tolerance of the perturbations and the tangent kind (one path for all: only the tangent changes);
  (3) one FE² load step (2 x 4 Q4, 100-disc REVs, femxdem fe2 --max-steps 1): the top reaction against the
      evaluation protocol (equilibrium at several I and tolerances, fixed_steps with several step counts) and the
      Newton tangent (contact stiffness or perturbation, with or without Aitken).

Every run is cached in OUT/runs/ under a key that hashes the whole scene or problem JSON, the femxdem binary
(sha256) and, for runs on a packing, the packing file's content; a changed scene, packing or binary never reuses
a run. Wall times are those of the run when it executed (one process at a time; REV runs on one thread). The last
stdout line is `speed_vs_error PASS <summary>` (every run finished and the report was written) or
`speed_vs_error FAIL <why>`.
"""
import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_yade as cy  # noqa: E402
import common  # noqa: E402
from common import load_scene, num, onset_alpha, read_csv, run_timed, set_fields, write_scene  # noqa: E402

ROOT = cy.ROOT
BIN = cy.BIN
STRAIN_PER_ALPHA = 0.2
LEVELS = (0.01, 0.05)

# ---------------------------------------------------------------------------------------------- settings
# A REV path setting: c (dt factor), I (inertial number), relax (None: no relaxation at outputs; else the
# unbalanced-force ratio every output row is relaxed to, F held).
BASE = dict(c=0.08, I=1e-3, relax=None)
PAPER_TANGENT = {"every": 2, "kind": "perturbation", "df": 0.1, "eps": 2e-6, "scheme": "forward",
                 "inertial": 1e-4, "sliding": "keep_kt", "unbalanced": 1e-4}

MODES = {
    "full": dict(
        rev=dict(n=1024, seed=1, alpha_end=0.2, early=0.05, output_every=0.01,
                 ref=dict(c=0.02, I=3e-5, relax=1e-5),
                 checks=[dict(c=0.04, I=3e-5, relax=1e-5), dict(c=0.02, I=1e-4, relax=1e-5)],
                 sweeps=[("c", [0.24, 0.16, 0.08, 0.04, 0.02]), ("I", [1e-2, 3e-3, 1e-3, 3e-4, 1e-4]),
                         ("relax", [1e-2, 1e-3, 1e-4, 1e-5])],
                 combined=[dict(c=0.16, I=3e-3), dict(c=0.24, I=1e-2), dict(c=0.16, I=3e-4),
                           dict(c=0.04, I=3e-4), dict(c=0.08, I=1e-4, relax=1e-4)],
                 sizes=[400, 1024, 3025], size_seeds=[2, 3, 4],
                 yade=[0.08, 0.02]),
        onset=dict(n=1024, seed=1, alpha_end=0.4, every=2,
                   ref=dict(unbalanced=1e-6),
                   sweeps=[("df", [0.05, 0.25, 0.5, 1.0]), ("eps", [2e-7, 2e-5, 2e-4]),
                           ("unbalanced", [1e-3, 3e-4, 1e-4, 1e-5])],
                   others=[("contact stiffness, keep kt", {"kind": "contact_stiffness", "sliding": "keep_kt"}),
                           ("contact stiffness, drop kt", {"kind": "contact_stiffness", "sliding": "drop_kt"}),
                           ("central scheme", {"scheme": "central"}),
                           ("df 1, unbalanced 1e-5", {"df": 1.0, "unbalanced": 1e-5}),
                           ("eps 2e-5, unbalanced 1e-5", {"eps": 2e-5, "unbalanced": 1e-5}),
                           ("paired reference", {"reference": "paired"})],
                   # the onset of the paper's protocol and of a tight one on longer paths and other seeds
                   extension=dict(alpha_end=0.6, every=5, seeds=[1, 2, 3], unbalanced=[1e-4, 1e-5])),
        fe2=dict(cells=[2, 4], n=100, seed=11, top_uy=-0.005,
                 ref=("equilibrium", dict(I=5e-5, unbalanced=1e-5)),
                 checks=[("equilibrium", dict(I=1e-4, unbalanced=1e-5))],
                 protocols=[("fixed_steps", dict(steps=100)), ("fixed_steps", dict(steps=400)),
                            ("fixed_steps", dict(steps=1600)), ("fixed_steps", dict(steps=6400)),
                            ("equilibrium", dict(I=1e-3, unbalanced=1e-3)),
                            ("equilibrium", dict(I=1e-3, unbalanced=1e-4)),
                            ("equilibrium", dict(I=3e-4, unbalanced=1e-3)),
                            ("equilibrium", dict(I=1e-4, unbalanced=1e-3))],
                 tangent_protocols=[("equilibrium", dict(I=1e-3, unbalanced=1e-3)), ("fixed_steps", dict(steps=400))]),
    ),
    "quick": dict(
        rev=dict(n=400, seed=1, alpha_end=0.05, early=0.03, output_every=0.01,
                 ref=dict(c=0.04, I=1e-4, relax=1e-5),
                 checks=[],
                 sweeps=[("c", [0.16, 0.08]), ("I", [3e-3, 1e-3]), ("relax", [1e-3])],
                 combined=[],
                 sizes=[100, 400], size_seeds=[2],
                 yade=[0.08]),
        onset=dict(n=400, seed=1, alpha_end=0.1, every=2,
                   ref=dict(unbalanced=1e-5),
                   sweeps=[("unbalanced", [1e-4])],
                   others=[("contact stiffness, keep kt", {"kind": "contact_stiffness", "sliding": "keep_kt"}),
                           ("paired reference", {"reference": "paired"})],
                   extension=None),
        fe2=dict(cells=[1, 2], n=100, seed=11, top_uy=-0.005,
                 ref=("equilibrium", dict(I=1e-4, unbalanced=1e-5)),
                 checks=[],
                 protocols=[("fixed_steps", dict(steps=400)), ("equilibrium", dict(I=1e-3, unbalanced=1e-3))],
                 tangent_protocols=[("equilibrium", dict(I=1e-3, unbalanced=1e-3))]),
    ),
}

FE2_NEWTON = {"max_iterations": 100, "residual_rtol": 1e-4, "residual_atol": 1e-10, "increment_rtol": 1e-6}
FE2_MIN_FRACTION = 0.5  # a step that Newton cannot converge fails after one cut-back instead of halving on
FE2_TIMEOUT = 900
PERT_NEWTON = {"kind": "perturbation", "df": 0.1, "eps": 2e-6, "inertial": 1e-4, "unbalanced": 1e-4}
CS_NEWTON = {"kind": "contact_stiffness", "sliding": "keep_kt"}


def child_cpu():
    """CPU seconds (user + system) of the finished child processes so far: the difference around one run is that
    run's CPU time, which does not depend on the load of the machine (the runs go one at a time)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def log(msg):
    print("speed_vs_error: " + msg, file=sys.stderr, flush=True)


def sha256_file(path, _memo={}):
    st = os.stat(path)
    k = (path, st.st_size, st.st_mtime_ns)
    if k not in _memo:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _memo[k] = h.hexdigest()
    return _memo[k]


def key_of(payload):
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def fmt_g(x):
    return "%g" % x


def setting_label(s):
    return "c %s, I %s, %s" % (fmt_g(s["c"]), fmt_g(s["I"]),
                               "no relaxation" if s.get("relax") is None else "relax to %s" % fmt_g(s["relax"]))


# ---------------------------------------------------------------------------------------------- runs (cached)
class Runs:
    """Runs femxdem and YADE through compare_yade's Job and run_cmd, each in OUT/runs/<kind>_<key>/."""

    def __init__(self, out):
        self.dir = os.path.join(out, "runs")
        os.makedirs(self.dir, exist_ok=True)
        self.bin_sha = sha256_file(BIN)
        self.yade_sha = key_of([sha256_file(os.path.join(ROOT, "yade_scripts", f))
                                for f in ("femxdem_yade.py", "rev_periodic.py")] + [cy.yade_exe() or ""])
        self.executed = 0
        self.cached = 0
        self.failed = []
        self._seen = set()

    def _count(self, cached, key):
        """Counts a distinct run once: executed now, or found finished in the cache at its first use."""
        if key in self._seen:
            return
        self._seen.add(key)
        if cached:
            self.cached += 1
        else:
            self.executed += 1

    def prepare(self, n, seed):
        """A periodic packing of n discs (femxdem prepare, defaults); returns (path, seconds)."""
        k = key_of({"n": n, "seed": seed, "bin": self.bin_sha})
        d = os.path.join(self.dir, "prep_" + k)
        done = os.path.join(d, "DONE.json")
        path = os.path.join(d, "packing.json")
        if os.path.isfile(done) and os.path.isfile(path):
            self._count(k not in self._seen, k)
            return path, json.load(open(done))["seconds"]
        os.makedirs(d, exist_ok=True)
        log("prepare N = %d seed %d" % (n, seed))
        cpu0 = child_cpu()
        rc, secs = cy.run_cmd([BIN, "prepare", "--n", str(n), "--seed", str(seed), "--out", path],
                              os.path.join(d, "prepare.log"))
        if rc != 0:
            raise RuntimeError("femxdem prepare --n %d --seed %d failed (exit %d): see %s/prepare.log" % (n, seed, rc, d))
        json.dump({"seconds": secs, "cpu": child_cpu() - cpu0}, open(done, "w"))
        self._count(False, k)
        return path, secs

    def rev(self, label, scene, code="femxdem"):
        """A path run of `scene` (a dict naming its packing) by femxdem (one thread) or YADE (-j1)."""
        payload = {"code": code, "scene": scene, "packing": sha256_file(scene["packing"]),
                   "software": self.bin_sha if code == "femxdem" else self.yade_sha}
        k = key_of(payload)
        d = os.path.join(self.dir, "%s_%s" % ("rev" if code == "femxdem" else "yade", k))
        sc = write_scene(scene, d + ".json")
        timing = d + ".timing.json"
        cached = os.path.isfile(os.path.join(d, "DONE.json")) and os.path.isfile(timing)
        if not cached:
            log("run %s (%s)" % (label, code))
            if os.path.isfile(os.path.join(d, "DONE.json")):
                os.remove(os.path.join(d, "DONE.json"))  # finished without its CPU time: run again
        load = os.getloadavg()[0]
        cpu0 = child_cpu()
        try:
            info = cy.Job(label, code, sc, d, "periodic").run()
        except RuntimeError as e:
            self.failed.append("%s: %s" % (label, e))
            log("FAILED %s: %s" % (label, e))
            return None
        if not cached:
            json.dump({"cpu": child_cpu() - cpu0, "load": load}, open(timing, "w"))
        tm = json.load(open(timing))
        self._count(cached and k not in self._seen, k)
        rows = read_csv(os.path.join(d, "path.csv"))
        r = {"label": label, "dir": d, "seconds": info["seconds"], "cpu": tm["cpu"], "load": tm["load"], "rows": rows,
             "steps": int(rows[-1]["step"]) - int(rows[0]["step"]), "cached": cached}
        if code == "yade":
            r["yade_timing"] = json.load(open(os.path.join(d, "yade_timing.json")))
        return r

    def fe2(self, label, problem, threads, packings):
        """One `femxdem fe2 PROBLEM --max-steps 1` run; a step Newton cannot converge is a result (converged
        False), any other failure is a failed run. Prepared packings are shared through `packings`."""
        payload = {"problem": problem, "threads": threads, "bin": self.bin_sha}
        k = key_of(payload)
        d = os.path.join(self.dir, "fe2_" + k)
        pf = write_scene(problem, d + ".json")
        done = os.path.join(d, "DONE.json")
        text = open(pf).read()
        if os.path.isfile(done) and json.load(open(done)).get("problem") == text and "cpu" in json.load(open(done)):
            info = json.load(open(done))
            self._count(k not in self._seen, k)
        else:
            log("run FE² %s" % label)
            if os.path.isdir(d):
                shutil.rmtree(d)
            os.makedirs(os.path.join(d, "packings"))
            for f in os.listdir(packings):
                shutil.copy2(os.path.join(packings, f), os.path.join(d, "packings", f))
            logf = os.path.join(d + ".log")
            load = os.getloadavg()[0]
            cpu0 = child_cpu()
            try:
                with open(logf, "w") as fh:
                    rc, secs = run_timed([BIN, "fe2", pf, "--out", d, "--max-steps", "1", "--threads", str(threads)],
                                         stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=ROOT,
                                         timeout=FE2_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.failed.append("%s: timed out after %d s" % (label, FE2_TIMEOUT))
                log("FAILED %s: timeout" % label)
                return None
            for f in os.listdir(os.path.join(d, "packings")):
                if not os.path.exists(os.path.join(packings, f)):
                    shutil.copy2(os.path.join(d, "packings", f), os.path.join(packings, f))
            tail = open(logf).read().strip().splitlines()[-1:] or [""]
            # exit 1 naming the load step: Newton (or an REV) could not converge it, even after the cut-back
            newton_failed = rc == 1 and "runtime failure: load step" in tail[0]
            if rc != 0 and not newton_failed:
                self.failed.append("%s: femxdem fe2 exit %d: %s" % (label, rc, tail[0][:200]))
                log("FAILED %s: exit %d %s" % (label, rc, tail[0][:200]))
                return None
            rx = os.path.join(d, "reaction.csv")
            rows = read_csv(rx if rc == 0 else rx + ".part")
            info = {"problem": text, "rc": rc, "seconds": secs, "cpu": child_cpu() - cpu0, "load": load, "rows": rows,
                    "why": "" if rc == 0 else tail[0][:400]}
            if rc == 0:
                s = json.load(open(os.path.join(d, "summary.json")))
                info.update(newton=s["newton_iterations"], cutbacks=s["cutbacks"], evaluations=s["evaluations"],
                            unsettled=s["unsettled_evaluations"], fallbacks=s["tangent_fallbacks"])
            json.dump(info, open(done, "w"))
            self._count(False, k)
        rows = info["rows"]
        top = {int(r["step"]): r for r in rows if r["tag"] == "top"}
        res = {"label": label, "dir": d, "converged": info["rc"] == 0, "why": info["why"], "seconds": info["seconds"],
               "cpu": info["cpu"], "load": info["load"],
               "prep_seconds": num(top[0], "wall_s"), "ry0": num(top[0], "reaction_y")}
        if res["converged"]:
            res.update(ry=num(top[1], "reaction_y"), step_seconds=num(top[1], "wall_s"), iters=info["newton"][0],
                       cutbacks=info["cutbacks"][0], evaluations=info["evaluations"], unsettled=info["unsettled"])
        else:
            # Newton gave up: the wall time after the preparation, no reaction.
            res.update(ry=float("nan"), step_seconds=info["seconds"] - res["prep_seconds"], iters=None,
                       cutbacks=None, evaluations=None, unsettled=None)
        return res


# ---------------------------------------------------------------------------------------------- scenes
def rev_scene(packing, n, cfg, s, tangent=None, alpha_end=None, law="femxdem", scratch=None):
    """The isochoric biaxial scene on `packing` with setting s (c, I, relax) and an optional tangent section.
    law "yade": compare_yade's scene (YADE's CundallStrackVisco law: no clipping, torque arm r - delta/2)."""
    a_end = cfg["alpha_end"] if alpha_end is None else alpha_end
    if law == "yade":
        d = load_scene(cy.scene(scratch, packing, "periodic", a_end, dt_factor=s["c"], output_every=cfg["output_every"]))
    else:
        d = load_scene(os.path.join(ROOT, "examples", "biaxial_isochoric_400.json"))
        d = set_fields(d, {"description": "speed_vs_error: " + d["description"], "packing": packing,
                           "sample.n": n, "loading.alpha_end": a_end, "loading.output_every": cfg["output_every"],
                           "numerics.dt_factor": s["c"]})
    fields = {"loading.inertial_number": s["I"], "loading.relax_at_output": s.get("relax") is not None}
    if s.get("relax") is not None:
        fields["loading.equilibrium.unbalanced"] = s["relax"]
        fields["loading.equilibrium.max_steps"] = 5000000
    if tangent is not None:
        fields["tangent"] = tangent
    return set_fields(d, fields)


# ---------------------------------------------------------------------------------------------- errors
def series(rows, col):
    return np.array([num(r, "alpha") for r in rows]), np.array([num(r, col) for r in rows])


def path_errors(run, ref, early):
    """Errors of a path against the reference on the reference's output grid (alpha every output_every):
    e_qp = max_k |q/p - ref| / max_k |ref|, e_p likewise for p, e_early the q/p one over alpha_k <= early only,
    e_peak = |max q/p - max ref| / max ref; and the mean unbalanced-force ratio of the run's rows."""
    out = {}
    for col in ("q_over_p", "p"):
        ar, yr = series(ref["rows"], col)
        a, y = series(run["rows"], col)
        yi = np.interp(ar, a, y)
        out[col] = float(np.max(np.abs(yi - yr)) / np.max(np.abs(yr)))
        if col == "q_over_p":
            m = ar <= early + 1e-9
            out["early"] = float(np.max(np.abs(yi[m] - yr[m])) / np.max(np.abs(yr[m])))
    out["unbalanced"] = float(np.mean(series(run["rows"], "unbalanced")[1][1:]))
    _, qr = series(ref["rows"], "q_over_p")
    _, q = series(run["rows"], "q_over_p")
    out["peak"] = abs(q.max() - qr.max()) / qr.max()
    return out


def kind_fields(t):
    """A tangent section without the fields its kind ignores (femxdem refuses them)."""
    if t.get("kind") == "contact_stiffness":
        return {k: v for k, v in t.items() if k in ("every", "kind", "sliding", "bisect")}
    if t.get("reference") == "paired":
        return {k: v for k, v in t.items() if k != "unbalanced"}
    return {k: v for k, v in t.items() if k not in ("paired_steps", "main_unbalanced")}


def tangent_rows(run):
    return [(num(r, "alpha"), num(r, "detq_min")) for r in run["rows"] if r.get("detq_min", "") != ""]


def onset_of(run):
    """(first alpha with det Q <= 0 or NaN, whether a tangent row failed (NaN det Q))."""
    return onset_alpha(run["rows"]), any(d != d for _, d in tangent_rows(run))


def onset_error(a, a_ref, a_end):
    """(relative error, in strain, is_lower_bound): |alpha - alpha_ref| / alpha_ref; an onset that one side does
    not have within [0, a_end] counts as at a_end, which makes the error a lower bound; neither has one: 0."""
    has, has_ref = a == a, a_ref == a_ref
    if not has and not has_ref:
        return 0.0, 0.0, False
    if has and has_ref:
        return abs(a - a_ref) / a_ref, STRAIN_PER_ALPHA * abs(a - a_ref), False
    x, xr = (a if has else a_end), (a_ref if has_ref else a_end)
    return abs(x - xr) / xr, STRAIN_PER_ALPHA * abs(x - xr), True


def detq_error(run, ref):
    """max over the tangent rows of |det Q - ref| over the mean |ref| of the rows."""
    d = dict(tangent_rows(run))
    r = tangent_rows(ref)
    diffs = [abs(d.get(a, float("nan")) - x) for a, x in r]
    if any(v != v for v in diffs):
        return float("nan")
    return max(diffs) / (sum(abs(x) for _, x in r) / len(r))


# ---------------------------------------------------------------------------------------------- study 1: REV path
def study_rev(runs, cfg, out):
    n, seed = cfg["n"], cfg["seed"]
    pk, _ = runs.prepare(n, seed)
    ref = runs.rev("reference " + setting_label(cfg["ref"]), rev_scene(pk, n, cfg, cfg["ref"]))
    if ref is None:
        raise RuntimeError("the REV reference failed")
    res = {"ref": ref, "checks": [], "sweeps": [], "combined": [], "sizes": [], "yade": [], "yade_law": {}}
    for s in cfg["checks"]:
        r = runs.rev("reference check " + setting_label(s), rev_scene(pk, n, cfg, s))
        if r:
            r.update(setting=s, err=path_errors(r, ref, cfg["early"]))
            res["checks"].append(r)
    for knob, values in cfg["sweeps"]:
        for v in values:
            s = dict(BASE, **{knob: v})
            if s == BASE and any(r["setting"] == BASE for r in res["sweeps"]):
                continue
            r = runs.rev(setting_label(s), rev_scene(pk, n, cfg, s))
            if r:
                r.update(setting=s, knob="base" if s == BASE else knob, err=path_errors(r, ref, cfg["early"]))
                res["sweeps"].append(r)
    for s0 in cfg["combined"]:
        s = dict(BASE, **s0)
        r = runs.rev(setting_label(s), rev_scene(pk, n, cfg, s))
        if r:
            r.update(setting=s, knob="combined", err=path_errors(r, ref, cfg["early"]))
            res["combined"].append(r)
    for m in cfg["sizes"]:
        for sd in cfg["size_seeds"]:
            p, prep = runs.prepare(m, sd)
            r = runs.rev("N %d seed %d, %s" % (m, sd, setting_label(BASE)), rev_scene(p, m, cfg, BASE))
            if r:
                r.update(n=m, seed=sd, prep_seconds=prep, err=path_errors(r, ref, cfg["early"]))
                res["sizes"].append(r)
    # YADE: same packing, YADE's contact law; errors against femxdem's reference with that law.
    if cfg["yade"] and cy.yade_exe():
        scratch = os.path.join(out, "scratch_scene.json")
        yref = runs.rev("reference, YADE's law", rev_scene(pk, n, cfg, cfg["ref"], law="yade", scratch=scratch))
        if yref:
            res["yade_law"]["ref"] = yref
            res["yade_law"]["ref_err_vs_default_law"] = path_errors(yref, ref, cfg["early"])
            for c in cfg["yade"]:
                s = dict(BASE, c=c)
                sc = rev_scene(pk, n, cfg, s, law="yade", scratch=scratch)
                f = runs.rev("femxdem, YADE's law, c %s" % fmt_g(c), sc)
                y = runs.rev("YADE c %s" % fmt_g(c), sc, code="yade")
                for r in (f, y):
                    if r:
                        r.update(setting=s, err=path_errors(r, yref, cfg["early"]))
                if f and y:
                    res["yade"].append((c, f, y))
    elif cfg["yade"]:
        runs.failed.append("yade is not installed: no YADE points (scripts/install_deps.sh installs it)")
    return res


# ---------------------------------------------------------------------------------------------- study 2: onset
def study_onset(runs, cfg, rev_cfg):
    n, seed = cfg["n"], cfg["seed"]
    pk, _ = runs.prepare(n, seed)
    pcfg = dict(rev_cfg, alpha_end=cfg["alpha_end"])
    tan = lambda extra: kind_fields(dict(PAPER_TANGENT, every=cfg["every"], **extra))  # noqa: E731
    res = {"variants": [], "extension": []}
    plain = runs.rev("onset path without tangents", rev_scene(pk, n, pcfg, BASE))
    res["path_seconds"] = plain["seconds"] if plain else float("nan")
    res["path_cpu"] = plain["cpu"] if plain else float("nan")
    ref = runs.rev("onset reference", rev_scene(pk, n, pcfg, BASE, tangent=tan(cfg["ref"])))
    if ref is None:
        raise RuntimeError("the onset reference failed")
    res["ref"] = ref
    ref["tangent"] = tan(cfg["ref"])
    a_ref, _ = onset_of(ref)
    variants = [("paper's protocol (df 0.1, eps 2e-6, unbalanced 1e-4)", {})]
    for knob, values in cfg["sweeps"]:
        for v in values:
            if PAPER_TANGENT.get(knob) == v:
                continue
            variants.append(("%s %s" % (knob, fmt_g(v)), {knob: v}))
    variants += list(cfg["others"])
    for label, extra in variants:
        t = tan(extra)
        r = runs.rev("onset: " + label, rev_scene(pk, n, pcfg, BASE, tangent=t))
        if not r:
            continue
        a, failed = onset_of(r)
        e, e_strain, lower = onset_error(a, a_ref, cfg["alpha_end"])
        r.update(name=label, tangent=t, onset=a, tangent_failed=failed, err=e, err_strain=e_strain, lower=lower,
                 detq_err=detq_error(r, ref), tangent_seconds=r["cpu"] - res["path_cpu"])
        res["variants"].append(r)
    ext = cfg.get("extension")
    if ext:
        ecfg = dict(rev_cfg, alpha_end=ext["alpha_end"])
        for sd in ext["seeds"]:
            p, _ = runs.prepare(n, sd)
            for u in ext["unbalanced"]:
                t = dict(PAPER_TANGENT, every=ext["every"], unbalanced=u)
                r = runs.rev("onset extension seed %d unbalanced %s" % (sd, fmt_g(u)), rev_scene(p, n, ecfg, BASE, tangent=t))
                if r:
                    a, failed = onset_of(r)
                    d = [x for _, x in tangent_rows(r)]
                    r.update(seed=sd, unbalanced=u, onset=a, tangent_failed=failed,
                             negatives=sum(1 for x in d if x <= 0), rows_t=len(d), detq_median=float(np.nanmedian(d)))
                    res["extension"].append(r)
    return res


# ---------------------------------------------------------------------------------------------- study 3: FE² step
def fe2_problem(cfg, protocol, tangent, aitken):
    kind, p = protocol
    rev = {"sample": {"n": cfg["n"], "seed": cfg["seed"]}, "assign": "per_point", "tangent": tangent}
    if kind == "fixed_steps":
        rev["protocol"] = {"fixed_steps": {"steps": p["steps"]}}
    else:
        rev.update(protocol="equilibrium", inertial_number=p["I"],
                   equilibrium={"unbalanced": p["unbalanced"], "stress": 1e-3, "check_every": 100, "max_steps": 2000000})
    return {
        "description": "speed_vs_error: one FE² step, 1 x 2 specimen, smooth platens (bottom uy = 0, the bottom-left "
                       "corner ux = 0), top pushed down in one step, lateral follower pressure sigma0 = 1",
        "mesh": {"rectangle": {"size": [1.0, 2.0], "cells": cfg["cells"], "element": "q4"}},
        "material": {"rev": rev},
        "dirichlet": [{"on": "bottom", "uy": 0.0}, {"on": "bottom", "at": [0.0, 0.0], "ux": 0.0},
                      {"on": "top", "uy": cfg["top_uy"]}],
        "pressure": [{"on": "left", "value": 1.0, "follower": True}, {"on": "right", "value": 1.0, "follower": True}],
        "steps": 1,
        "min_fraction": FE2_MIN_FRACTION,
        "newton": dict(FE2_NEWTON, aitken=aitken),
        "output_every": 0,
    }


def protocol_label(protocol):
    kind, p = protocol
    if kind == "fixed_steps":
        return "fixed_steps %d" % p["steps"]
    return "equilibrium I %s, unbalanced %s" % (fmt_g(p["I"]), fmt_g(p["unbalanced"]))


def study_fe2(runs, cfg, out, threads):
    packings = os.path.join(out, "fe2_packings_" + runs.bin_sha[:16])
    os.makedirs(packings, exist_ok=True)
    res = {"runs": [], "checks": []}

    def one(protocol, tname, tangent, aitken):
        label = "%s; %s%s" % (protocol_label(protocol), tname, " + Aitken" if aitken else "")
        r = runs.fe2(label, fe2_problem(cfg, protocol, tangent, aitken), threads, packings)
        if r:
            r.update(protocol=protocol, tangent=tname, aitken=aitken)
        return r

    ref = one(cfg["ref"], "contact stiffness", CS_NEWTON, True)
    if ref is None or not ref["converged"]:
        raise RuntimeError("the FE² reference did not converge")
    res["ref"] = ref

    def err(r):
        if r["converged"]:
            r["err"] = abs(r["ry"] - ref["ry"]) / abs(ref["ry"])
            r["err_inc"] = abs((r["ry"] - r["ry0"]) - (ref["ry"] - ref["ry0"])) / abs(ref["ry"] - ref["ry0"])
        else:
            r["err"] = r["err_inc"] = float("nan")
        return r

    for p in cfg["checks"]:
        r = one(p, "contact stiffness", CS_NEWTON, True)
        if r:
            res["checks"].append(err(r))
    for p in cfg["protocols"]:
        r = one(p, "contact stiffness", CS_NEWTON, True)
        if r:
            res["runs"].append(err(r))
    for p in cfg["tangent_protocols"]:
        for tname, t, ait in (("contact stiffness", CS_NEWTON, False), ("perturbation", PERT_NEWTON, False),
                              ("perturbation", PERT_NEWTON, True)):
            r = one(p, tname, t, ait)
            if r:
                res["runs"].append(err(r))
    return res


# ---------------------------------------------------------------------------------------------- recommendations
def cheapest(cands, level, key):
    ok = [c for c in cands if c[key] == c[key] and c[key] <= level]
    return min(ok, key=lambda c: c["seconds"]) if ok else None


def pareto(points):
    """points: (time, error); the ones no cheaper point beats in error, by time."""
    best, front = float("inf"), []
    for t, e in sorted(points):
        if e == e and e < best:
            front.append((t, e))
            best = e
    return front


# ---------------------------------------------------------------------------------------------- figures
def figures(rev, ons, fe2, figdir, tag):
    plt = common.pyplot(log)
    if plt is None:
        return []
    os.makedirs(figdir, exist_ok=True)
    files = []
    FLOOR = 1e-5
    clip = lambda e: max(e, FLOOR)  # noqa: E731
    marks = {"c": ("o", "C0", "dt factor c"), "I": ("s", "C1", "inertial number I"),
             "relax": ("^", "C2", "relaxation at outputs"), "combined": ("D", "C4", "combined c, I"),
             "base": ("o", "k", "base (c 0.08, I 1e-3)")}

    def levels(ax):
        for lv in LEVELS:
            ax.axhline(lv, color="grey", lw=0.8, ls="--")
            ax.text(ax.get_xlim()[0], lv, " %g %%" % (100 * lv), va="bottom", fontsize=7, color="grey")

    # (1) REV path
    fig, axs = plt.subplots(2, 2, figsize=(14, 10))
    axs = axs.ravel()
    for ax, key, title in ((axs[0], "q_over_p", "q/p, whole path (α ≤ %g)" % rev["alpha_end"]),
                           (axs[1], "early", "q/p, hardening part (α ≤ %g)" % rev["early"]),
                           (axs[2], "p", "p, whole path"), (axs[3], "peak", "peak q/p")):
        cand = rev["sweeps"] + rev["combined"]
        for knob, (m, col, lab) in marks.items():
            pts = [r for r in cand if r["knob"] == knob]
            if pts:
                ax.scatter([r["seconds"] for r in pts], [clip(r["err"][key]) for r in pts], marker=m, color=col,
                           label=lab, zorder=3)
                for r in pts:
                    s = r["setting"]
                    txt = {"c": "c=%g" % s["c"], "I": "I=%g" % s["I"], "base": "base",
                           "relax": "relax %g" % (s["relax"] or 0),
                           "combined": "c=%g,I=%g%s" % (s["c"], s["I"], "" if s.get("relax") is None
                                                        else ",relax %g" % s["relax"])}[knob]
                    ax.annotate(txt, (r["seconds"], clip(r["err"][key])), fontsize=6, xytext=(3, 2),
                                textcoords="offset points")
        front = pareto([(r["seconds"], r["err"][key]) for r in cand])
        if front:
            ax.step([t for t, _ in front], [clip(e) for _, e in front], where="post", color="k", lw=0.8,
                    alpha=0.6, label="Pareto front (femxdem, N=%d)" % rev["ref_n"])
        if rev["checks"]:
            ax.scatter([r["seconds"] for r in rev["checks"]], [clip(r["err"][key]) for r in rev["checks"]],
                       marker="*", s=80, color="k", label="reference checks (one notch looser)")
        sz = {}
        for r in rev["sizes"]:
            sz.setdefault(r["n"], []).append(r)
        for k, (m, rs) in enumerate(sorted(sz.items())):
            ax.scatter([np.mean([r["seconds"] for r in rs])], [clip(np.mean([r["err"][key] for r in rs]))],
                       marker="P", s=70, color="C%d" % (5 + k), label="N=%d (mean of seeds %s)"
                       % (m, ",".join(str(r["seed"]) for r in rs)))
        for c, f, y in rev["yade"]:
            ax.scatter([y["seconds"]], [clip(y["err"][key])], marker="X", s=90, color="C3",
                       label="YADE c=%g%s (vs femxdem ref., YADE's law)" % (c, " (default)" if c == 0.08 else ""))
            ax.annotate("YADE c=%g" % c, (y["seconds"], clip(y["err"][key])), fontsize=7, xytext=(3, -8),
                        textcoords="offset points", color="C3")
            ax.scatter([f["seconds"]], [clip(f["err"][key])], marker="x", s=60, color="C3",
                       label="femxdem c=%g, YADE's law" % c)
        ax.scatter([rev["ref"]["seconds"]], [FLOOR], marker="*", s=120, color="gold", edgecolor="k",
                   label="reference (error 0, drawn at %g)" % FLOOR)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time of the run (s, one thread, shared 2-core machine)")
        ax.set_ylabel("error")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        levels(ax)
        if rev["checks"]:
            fl = max(r["err"][key] for r in rev["checks"])
            ax.axhspan(FLOOR / 2, fl, color="grey", alpha=0.12, lw=0)
            ax.text(ax.get_xlim()[1], fl, "reference-check floor %.2g %% " % (100 * fl), ha="right", va="top",
                    fontsize=7, color="dimgrey")
    axs[0].legend(fontsize=6, loc="lower left")
    fig.suptitle("REV path speed against error (isochoric biaxial to α = %g, N = %d, seed %d; grey: below the "
                 "reference checks' error, not resolved)" % (rev["alpha_end"], rev["ref_n"], rev["ref_seed"]))
    common.save_figure(plt, fig, os.path.join(figdir, "speed_vs_error_rev%s.png" % tag), files)

    # (1b) the paths themselves
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
    show = [(rev["ref"], "reference", "k", 2.0)]
    for r in rev["sweeps"]:
        s = r["setting"]
        if (r["knob"] == "I" and s["I"] in (1e-2, 3e-3, 1e-4)) or r["knob"] == "base" or \
                (r["knob"] == "relax" and s["relax"] == 1e-4) or (r["knob"] == "c" and s["c"] == 0.24):
            show.append((r, setting_label(s), None, 1.0))
    for c, f, y in rev["yade"][:1]:
        show.append((y, "YADE c=%g (YADE's law)" % c, "C3", 1.0))
    for r in [r for r in rev["sizes"] if r["seed"] == rev["sizes"][0]["seed"]] if rev["sizes"] else []:
        show.append((r, "N=%d seed %d, base" % (r["n"], r["seed"]), None, 0.8))
    for ax, col, yl in ((axs[0], "q_over_p", "q/p"), (axs[1], "p", "p/σ0")):
        for r, lab, colr, lw in show:
            a, y = series(r["rows"], col)
            ax.plot(100 * STRAIN_PER_ALPHA * a, y, label=lab, color=colr, lw=lw)
        ax.set_xlabel("axial strain 0.2α (%)")
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7)
    common.save_figure(plt, fig, os.path.join(figdir, "speed_vs_error_paths%s.png" % tag), files)

    # (2) onset
    fig, axs = plt.subplots(1, 3, figsize=(16, 5))
    vs = ons["variants"]
    groups = {}
    for r in vs:
        k = r["name"].split(" ")[0] if r["name"].split(" ")[0] in ("df", "eps", "unbalanced") else r["name"]
        groups.setdefault(k, []).append(r)
    for k, (g, rs) in enumerate(groups.items()):
        col = "C%d" % (k % 10)
        axs[0].scatter([r["seconds"] for r in rs], [clip(r["err"]) for r in rs], color=col, label=g,
                       marker="v" if any(r["lower"] for r in rs) else "o")
        axs[1].scatter([r["seconds"] for r in rs], [clip(r["detq_err"]) for r in rs], color=col, label=g)
        for r in rs:
            for ax, v in ((axs[0], r["err"]), (axs[1], r["detq_err"])):
                ax.annotate(r["name"].replace("unbalanced", "unb"), (r["seconds"], clip(v)), fontsize=6,
                            xytext=(3, 2), textcoords="offset points")
    for ax, t in ((axs[0], "onset α: relative error (▼: lower bound, one side has no onset ≤ α_end)"),
                  (axs[1], "det Q along the path: max |Δ det Q| / mean |det Q_ref|")):
        ax.scatter([ons["ref"]["seconds"]], [FLOOR], marker="*", s=120, color="gold", edgecolor="k",
                   label="reference (drawn at %g)" % FLOOR)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time of the run (s, one thread)")
        ax.set_title(t, fontsize=9)
        ax.grid(alpha=0.3, which="both")
        levels(ax)
    axs[0].legend(fontsize=6, loc="lower left")
    a_r, d_r = zip(*tangent_rows(ons["ref"]))
    axs[2].plot(a_r, d_r, "k-o", ms=3, lw=2, label="reference")
    for r in vs:
        if r["name"].startswith("paper") or r["name"] in ("unbalanced 1e-05", "unbalanced 0.001", "eps 2e-05"):
            a, d = zip(*tangent_rows(r))
            axs[2].plot(a, d, "-o", ms=2, lw=1, label=r["name"])
    axs[2].axhline(0, color="grey", lw=0.8)
    axs[2].set_yscale("symlog", linthresh=1e4)
    axs[2].set_xlabel("α")
    axs[2].set_ylabel("min det Q")
    axs[2].legend(fontsize=6)
    axs[2].grid(alpha=0.3)
    fig.suptitle("det Q onset speed against error (N = %d, seed %d, tangent every %g in α)"
                 % (ons["n"], ons["seed"], ons["every_alpha"]))
    common.save_figure(plt, fig, os.path.join(figdir, "speed_vs_error_onset%s.png" % tag), files)

    # (3) FE²
    fig, ax = plt.subplots(figsize=(9, 5.5))
    tcol = {("contact stiffness", True): "C0", ("contact stiffness", False): "C1", ("perturbation", False): "C2",
            ("perturbation", True): "C3"}
    seen = set()
    top = max([r["err"] for r in fe2["runs"] if r["converged"]] + [0.1]) * 3
    for k, r in enumerate(fe2["runs"] + fe2["checks"]):
        m = "s" if r["protocol"][0] == "fixed_steps" else "o"
        lab = "%s%s" % (r["tangent"], " + Aitken" if r["aitken"] else "")
        col = tcol[(r["tangent"], r["aitken"])]
        e = clip(r["err"]) if r["converged"] else top
        ax.scatter([r["step_seconds"]], [e], marker=m if r["converged"] else "x", color=col, s=50,
                   label=None if lab in seen else lab)
        seen.add(lab)
        kind, p = r["protocol"]
        short = "fs%d" % p["steps"] if kind == "fixed_steps" else "eq %g/%g" % (p["I"], p["unbalanced"])
        ax.annotate("%s, %s" % (short, ("%d it" % r["iters"]) if r["converged"] else "no conv."),
                    (r["step_seconds"], e), fontsize=6, xytext=(3, 3 + 7 * (k % 3)), textcoords="offset points",
                    rotation=20)
    ax.scatter([fe2["ref"]["step_seconds"]], [FLOOR], marker="*", s=120, color="gold", edgecolor="k",
               label="reference (drawn at %g)" % FLOOR)
    if fe2["checks"]:
        fl = max(r["err"] for r in fe2["checks"])
        ax.axhspan(FLOOR / 2, fl, color="grey", alpha=0.12, lw=0, label="below the reference check's error (%.2g %%)"
                   % (100 * fl))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time of the load step (s, %d threads; squares fixed_steps, circles equilibrium, "
                  "x no convergence drawn at the top)" % fe2["threads"], fontsize=8)
    ax.set_ylabel("|R_top,y − R_ref| / |R_ref|")
    ax.text(0.99, 0.01, "labels: fsN = fixed_steps N, eq I/u = equilibrium at I to unbalanced u; it = Newton "
            "iterations", transform=ax.transAxes, ha="right", va="bottom", fontsize=6)
    ax.grid(alpha=0.3, which="both")
    levels(ax)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("One FE² step: top reaction error against wall time (%d×%d Q4, %d-disc REVs)"
                 % (fe2["cells"][0], fe2["cells"][1], fe2["n"]))
    common.save_figure(plt, fig, os.path.join(figdir, "speed_vs_error_fe2%s.png" % tag), files)
    return files


# ---------------------------------------------------------------------------------------------- report
def reading(rev, ons, fe2, rc, oc):
    """Observations, each computed from the runs (no number or direction is written in advance)."""
    L = []
    w = L.append
    ref = rev["ref"]
    if rev["checks"]:
        fw = max(r["err"]["q_over_p"] for r in rev["checks"])
        fe = max(r["err"]["early"] for r in rev["checks"])
        w("- **Floor of the path errors.** The reference checks, both tighter than every swept setting, differ from the "
          "reference by up to %s in q/p over the whole path but %s over α ≤ %g: errors below those are not resolved. "
          "Swept settings with a whole-path q/p error at or below that floor: %s (%s)." % (
              pct(fw), pct(fe), rc["early"],
              "%d" % sum(1 for r in rev["sweeps"] + rev["combined"] if r["err"]["q_over_p"] <= fw),
              ", ".join(setting_label(r["setting"]) for r in rev["sweeps"] + rev["combined"]
                        if r["err"]["q_over_p"] <= fw) or "none"))
    by = lambda knob: sorted([r for r in rev["sweeps"] if r["knob"] in (knob, "base")],  # noqa: E731
                             key=lambda r: r["setting"][knob] if r["setting"][knob] is not None else 0)
    w("- **Time step.** e(q/p, α ≤ %g) and the mean unbalanced-force ratio: %s." % (rc["early"], "; ".join(
        "c %g: %s, %.2g" % (r["setting"]["c"], pct(r["err"]["early"]), r["err"]["unbalanced"]) for r in by("c"))))
    w("- **Inertial number.** e(q/p, α ≤ %g), e(p): %s." % (rc["early"], "; ".join(
        "I %g: %s, %s" % (r["setting"]["I"], pct(r["err"]["early"]), pct(r["err"]["p"])) for r in by("I"))))
    _, qr = series(ref["rows"], "q_over_p")
    ar = series(ref["rows"], "alpha")[0]
    m = (ar <= rc["early"] + 1e-9) & (ar > 0)
    rl = [r for r in rev["sweeps"] if r["knob"] in ("relax", "base")]

    def bias(r):
        a, q = series(r["rows"], "q_over_p")
        return float(np.mean(np.interp(ar[m], a, q) - qr[m]))
    w("- **Relaxation at the outputs** (F held, at I = %g): mean of q/p − q/p_ref over 0 < α ≤ %g: %s." % (
        BASE["I"], rc["early"], "; ".join("%s: %+.4f" % ("none" if r["setting"]["relax"] is None else
                                                          "to %g" % r["setting"]["relax"], bias(r)) for r in
                                          sorted(rl, key=lambda r: -(r["setting"]["relax"] or 1)))))
    if rev["yade"]:
        w("- **YADE against femxdem**, same law, packing and setting (errors against femxdem's reference with that "
          "law): %s." % "; ".join("c %g: e(q/p, α ≤ %g) YADE %s, femxdem %s; wall %.1f s against %.1f s" % (
              c, rc["early"], pct(y["err"]["early"]), pct(f["err"]["early"]), y["seconds"], f["seconds"])
              for c, f, y in rev["yade"]))
    oref = ons["ref"]
    a_ref, _ = onset_of(oref)
    dref = [d for _, d in tangent_rows(oref)]
    unb = sorted([r for r in ons["variants"] if r["name"].startswith("unbalanced") or r["name"].startswith("paper")],
                 key=lambda r: -r["tangent"]["unbalanced"])
    w("- **Onset and the relaxation of the perturbations.** The reference (unbalanced %s) has %s; with the "
      "perturbations relaxed to %s." % (
          fmt_g(oc["ref"]["unbalanced"]),
          ("its first det Q ≤ 0 row at α = %g" % a_ref) if a_ref == a_ref else
          "no det Q ≤ 0 row up to α = %g (min det Q %.3g)" % (oc["alpha_end"], min(dref)),
          "; ".join("%s: %d of %d rows with det Q ≤ 0, first at %s" % (
              fmt_g(r["tangent"]["unbalanced"]), sum(1 for _, x in tangent_rows(r) if x <= 0), len(tangent_rows(r)),
              ("α = %g" % r["onset"]) if r["onset"] == r["onset"] else "none") for r in unb)))
    if ons["extension"]:
        w("- **Other seeds, longer path** (α ≤ %g): %s." % (oc["extension"]["alpha_end"], "; ".join(
            "seed %d, unbalanced %s: onset %s (%d of %d rows ≤ 0)" % (
                r["seed"], fmt_g(r["unbalanced"]), ("%g" % r["onset"]) if r["onset"] == r["onset"] else "none",
                r["negatives"], r["rows_t"]) for r in ons["extension"])))
    conv = [r for r in fe2["runs"] if r["converged"]]
    byp = {}
    for r in conv:
        byp.setdefault(protocol_label(r["protocol"]), []).append(r)
    spreads = [(max(x["ry"] for x in rs) - min(x["ry"] for x in rs)) / abs(fe2["ref"]["ry"]) for rs in byp.values()
               if len(rs) > 1]
    if spreads:
        w("- **FE²: the tangents at one protocol.** There the converged tangents' "
          "reactions differ by at most %.1e of R_ref, against protocol errors from %s to %s; Newton iterations %s."
          % (max(spreads), pct(min(r["err"] for r in conv)), pct(max(r["err"] for r in conv)), "; ".join(
              "%s%s: %s" % (t, " + Aitken" if a else "", ", ".join(str(r["iters"]) for r in conv
                                                                   if r["tangent"] == t and r["aitken"] == a))
              for t, a in (("contact stiffness", True), ("contact stiffness", False), ("perturbation", False),
                           ("perturbation", True)) if any(r["tangent"] == t and r["aitken"] == a for r in conv))))
    nc = [r for r in fe2["runs"] if not r["converged"]]
    if nc:
        w("- **FE²: not converged:** %s." % "; ".join("%s, %s%s" % (protocol_label(r["protocol"]), r["tangent"],
                                                                    " + Aitken" if r["aitken"] else "") for r in nc))
    return L


def pct(x):
    return "—" if x != x else ("%.2f %%" % (100 * x) if x < 10 else "%.0f %%" % (100 * x))


def write_report(path, mode, cfg, rev, ons, fe2, figs, runs, wall, load):
    L = []
    w = L.append
    rc, oc, fc = cfg["rev"], cfg["onset"], cfg["fe2"]
    w("# Speed against error: REV path, det Q onset, one FE² step\n")
    w("Generated by `.venv/bin/python validation/speed_vs_error.py%s` in %.0f s of wall time (%d runs executed in "
      "this invocation, %d reused from the cache in `%s`, whose keys hash the whole scene or problem JSON, the "
      "femxdem binary (sha256 %s…) and the packing). Every number below is measured by these runs; wall times are "
      "those of each run, on a %d-core machine shared with other jobs (load average %.2f at the start, %.2f at the "
      "end; each run's own is in the tables), one run at a time: they are noisy, compare them within this report only. "
      "Each run's CPU time (user + system of its process) is given beside its wall time: for the one-thread REV runs "
      "it is the load-independent cost."
      % (" --quick" if mode == "quick" else "", wall, runs.executed, runs.cached,
         os.path.relpath(runs.dir, ROOT), runs.bin_sha[:12], os.cpu_count(), load[0], load[1]))
    if runs.failed:
        w("**Runs that failed:** " + "; ".join(runs.failed) + "\n")
    w("## Definitions\n")
    w("- **Path**: the paper's isochoric biaxial path F = I + α·diag(0.2, −0.2), periodic cell, default contact law "
      "(κ = 1000, μ = 0.5, ζ = 0.7), from one packing prepared by `femxdem prepare --n %d --seed %d` (defaults), to "
      "α = %g (axial strain %g %%), output every Δα = %g. Base setting: c = %g, I = %g, no relaxation at outputs "
      "(the shipped scene). A knob is varied alone from the base, unless listed as combined."
      % (rc["n"], rc["seed"], rc["alpha_end"], 100 * STRAIN_PER_ALPHA * rc["alpha_end"], rc["output_every"],
         BASE["c"], BASE["I"]))
    w("- **Reference** (path): %s (relaxation at every output row to that unbalanced-force ratio, F held). "
      "Reference checks: the same with one knob a notch looser; their error is the floor below which an error "
      "cannot be resolved." % setting_label(rc["ref"]))
    w("- **Path errors** on the reference's output grid (α every %g): e(q/p) = max_k |q/p(α_k) − q/p_ref(α_k)| / "
      "max_k |q/p_ref|; e(q/p, α ≤ %g) the same over the hardening part only (axial strain ≤ %g %%); e(p) as e(q/p) "
      "for p; e(peak) = |max q/p − max q/p_ref| / max q/p_ref." % (rc["output_every"], rc["early"],
                                                                  100 * STRAIN_PER_ALPHA * rc["early"]))
    w("- **N**: a sample of size N with seeds %s (other packings than the reference's seed %d) at the base setting, "
      "against the N = %d reference; the error is the mean over those seeds of the errors above, so it is the "
      "sample-to-sample and size effect (plus the base setting's own numerical error, measured above). Wall time: "
      "the path run (mean over seeds); preparation is listed apart." % (rc["size_seeds"], rc["seed"], rc["n"]))
    w("- **YADE**: `yade_scripts/rev_periodic.py` (compare_yade's runner and scene, `yade -j1`) on the same packing "
      "with YADE's contact law (no clipping of a tensile normal force, torque arm r − δ/2), so its error is against "
      "femxdem's reference computed with that law (`\"clip_tension\": false, \"torque_arm\": \"contact_point\"`); "
      "its wall time is the whole process, as for femxdem.")
    w("- **Onset**: the first output row with min det Q ≤ 0 (`common.onset_alpha`) along the base path to α = %g "
      "with the tangent every %d output rows (Δα = %g: the resolution), N = %d, seed %d; every variant runs the "
      "same path (the tangent is computed on copies), so only the tangent differs. Reference: the paper's "
      "perturbation protocol (δf = 0.1, ε = 2e-6, forward, perturbations at I = 1e-4) with the perturbations "
      "relaxed to unbalanced %s. Onset error: |α − α_ref| / α_ref (and |Δα|·0.2 in strain); when one side has "
      "no onset up to α_end it counts as α_end, so the error is a lower bound (marked ≥); when neither has one, 0. "
      "det Q error: max over the tangent rows of |det Q − det Q_ref| / mean |det Q_ref| (continuous, and < "
      "min det Q_ref / mean |det Q_ref| guarantees the same sign at every row). Wall time: the whole run; the "
      "path alone takes %.1f s." % (oc["alpha_end"], oc["every"], oc["every"] * rc["output_every"], oc["n"],
                                     oc["seed"], fmt_g(oc["ref"]["unbalanced"]), ons["path_seconds"]))
    w("- **FE² step**: `femxdem fe2 PROBLEM --max-steps 1 --threads %d`: a 1 × 2 specimen, %d × %d Q4 (%d Gauss "
      "points), %d-disc periodic REVs (per-point packings from seed %d), smooth platens, the top pushed down by %g "
      "(%.2f %% axial strain) in one step, lateral follower pressure σ0 = 1; Newton to ‖R‖ ≤ %g ‖R₀‖ (or a "
      "correction ≤ %g ‖u‖, at most %d iterations, one cut-back allowed). Reference: %s, contact stiffness + Aitken. "
      "Error: |R_top,y − R_ref| / |R_ref| at the end of the step (R_top,y(λ = 0) = %.4f: the lateral pressure on "
      "the specimen's width); the increment error |ΔR − ΔR_ref| / |ΔR_ref| is given too. Wall time: the step "
      "(`reaction.csv` wall_s), without the preparation of the packings."
      % (fe2["threads"], fc["cells"][0], fc["cells"][1], 4 * fc["cells"][0] * fc["cells"][1], fc["n"], fc["seed"],
         -fc["top_uy"], -100 * fc["top_uy"] / 2.0, FE2_NEWTON["residual_rtol"], FE2_NEWTON["increment_rtol"],
         FE2_NEWTON["max_iterations"], protocol_label(fc["ref"]), fe2["ref"]["ry0"]))

    # --- recommendations
    w("\n## Recommended settings (the cheapest measured setting within each error level)\n")
    w("| quantity | ≤ 1 % | ≤ 5 % |\n|---|---|---|")
    cand = rev["sweeps"] + rev["combined"]
    rows_ = []
    for key, name in (("q_over_p", "q/p, whole path"), ("early", "q/p, α ≤ %g" % rc["early"]), ("p", "p, whole path"),
                      ("peak", "peak q/p")):
        for c in cand:
            c[key + "_e"] = c["err"][key]
        cells = []
        for lv in LEVELS:
            b = cheapest(cand, lv, key + "_e")
            cells.append("%s: %.1f s (CPU %.1f s), error %s" % (setting_label(b["setting"]), b["seconds"], b["cpu"],
                                                                 pct(b["err"][key]))
                         if b else "none of the measured settings")
        rows_.append("| %s (N = %d) | %s | %s |" % (name, rc["n"], cells[0], cells[1]))
    sz = {}
    for r in rev["sizes"]:
        sz.setdefault(r["n"], []).append(r)
    for key, name in (("q_over_p", "q/p, whole path"), ("early", "q/p, α ≤ %g" % rc["early"]), ("peak", "peak q/p")):
        cells = []
        for lv in LEVELS:
            ok = [m for m, rs in sorted(sz.items()) if np.mean([r["err"][key] for r in rs]) <= lv]
            cells.append(("N = %d (mean error %s over seeds %s)" % (ok[0], pct(np.mean([r["err"][key] for r in sz[ok[0]]])),
                                                                     rc["size_seeds"])) if ok else "none of the sizes measured")
        rows_.append("| %s: one sample of size N against the reference sample | %s | %s |" % (name, cells[0], cells[1]))
    same_op = [r for r in ons["variants"] if r["tangent"]["kind"] == ons["ref"]["tangent"]["kind"]]
    for key, name in (("err", "onset α"), ("detq_err", "det Q along the path")):
        cells = []
        for lv in LEVELS:
            b = cheapest(same_op if key == "err" else ons["variants"], lv, key)
            cells.append("%s: %.1f s (CPU %.1f s), error %s" % (b["name"], b["seconds"], b["cpu"], pct(b[key])) if b else
                         "none of the measured tangents")
        rows_.append("| %s | %s | %s |" % (name, cells[0], cells[1]))
    fcands = [r for r in fe2["runs"] if r["converged"]]
    for r in fcands:
        r["seconds_all"] = r["seconds"]
    cells = []
    for lv in LEVELS:
        ok = [r for r in fcands if r["err"] <= lv]
        b = min(ok, key=lambda r: r["step_seconds"]) if ok else None
        cells.append("%s; %s%s: %.1f s, %d iterations, error %s" % (
            protocol_label(b["protocol"]), b["tangent"], " + Aitken" if b["aitken"] else "", b["step_seconds"],
            b["iters"], pct(b["err"])) if b else "none of the measured protocols")
    rows_.append("| FE² step reaction | %s | %s |" % (cells[0], cells[1]))
    L.extend(rows_)
    w("\nThe reference itself and the reference checks are not candidates. For the onset only tangents of the "
      "reference's kind (%s) are: another kind is another operator (its det Q error is listed below), whose onset "
      "error can be 0 merely because neither it nor the reference has an onset in the window (not candidates: %s)."
      % (ons["ref"]["tangent"]["kind"], ", ".join(r["name"] for r in ons["variants"] if r not in same_op) or "none"))
    w("Floors (an error below them is not resolved: two settings both tighter than anything above differ by that "
      "much): the path reference checks differ from the reference by %s; the FE² check by %s."
      % ("; ".join("%s: %s (q/p), %s (q/p, α ≤ %g), %s (p), %s (peak)" % (
          setting_label(r["setting"]), pct(r["err"]["q_over_p"]), pct(r["err"]["early"]), rc["early"], pct(r["err"]["p"]),
          pct(r["err"]["peak"])) for r in rev["checks"]) or "—",
         ", ".join(pct(r["err"]) for r in fe2["checks"]) or "—"))

    w("\n## Reading the tables\n")
    L.extend(reading(rev, ons, fe2, rc, oc))

    # --- REV table
    ref = rev["ref"]
    _, qr = series(ref["rows"], "q_over_p")
    _, pr = series(ref["rows"], "p")
    w("\n## (1) REV path: error against wall time\n")
    ar_ = series(ref["rows"], "alpha")[0]
    w("Reference: %s — %.1f s, %d steps; peak q/p %.4f at α = %g, final q/p %.4f, final p/σ0 %.4f, mean unbalanced "
      "ratio of its (relaxed) rows %.2g. \"mean unbalanced\" is the mean over a run's output rows after α = 0.\n"
      % (setting_label(rc["ref"]), ref["seconds"], ref["steps"], qr.max(), ar_[int(np.argmax(qr))], qr[-1], pr[-1],
         float(np.mean(series(ref["rows"], "unbalanced")[1][1:]))))
    w("| knob | setting | wall (s) | CPU (s) | load | steps | ns/particle-step (CPU) | mean unbalanced | e(q/p) | "
      "e(q/p, α ≤ %g) | e(p) | e(peak) |" % rc["early"])
    w("|---|---|---|---|---|---|---|---|---|---|---|---|")

    def line(knob, lab, r, n):
        w("| %s | %s | %.2f | %.2f | %.1f | %d | %.0f | %.2g | %s | %s | %s | %s |" % (
            knob, lab, r["seconds"], r["cpu"], r["load"], r["steps"], 1e9 * r["cpu"] / max(r["steps"] * n, 1),
            r["err"]["unbalanced"],
            pct(r["err"]["q_over_p"]), pct(r["err"]["early"]), pct(r["err"]["p"]), pct(r["err"]["peak"])))
    for r in rev["checks"]:
        line("reference check", setting_label(r["setting"]), r, rc["n"])
    for r in rev["sweeps"]:
        line({"c": "dt factor", "I": "inertial number", "relax": "equilibrium", "base": "base (all sweeps)"}[r["knob"]],
             setting_label(r["setting"]),
             r, rc["n"])
    for r in rev["combined"]:
        line("combined", setting_label(r["setting"]), r, rc["n"])
    w("\n### N: independent samples against the N = %d reference\n" % rc["n"])
    w("The reference is itself one sample: e(N) does not tend to 0 as N grows, it tends to the reference sample's "
      "own distance from the mean behaviour (and the other samples of N = %d measure the sample-to-sample scatter "
      "at that size).\n" % rc["n"])
    w("| N | seeds | path wall (s, mean) | path CPU (s, mean) | preparation (s, mean) | e(q/p) mean (min–max) | e(q/p, α ≤ %g) mean | e(p) mean | e(peak) mean (min–max) |" % rc["early"])
    w("|---|---|---|---|---|---|---|---|---|")
    for m, rs in sorted(sz.items()):
        eq = [r["err"]["q_over_p"] for r in rs]
        ep = [r["err"]["p"] for r in rs]
        ek = [r["err"]["peak"] for r in rs]
        w("| %d | %s | %.2f | %.2f | %.1f | %s (%s–%s) | %s | %s | %s (%s–%s) |" % (
            m, ",".join(str(r["seed"]) for r in rs), np.mean([r["seconds"] for r in rs]), np.mean([r["cpu"] for r in rs]),
            np.mean([r["prep_seconds"] for r in rs]), pct(np.mean(eq)), pct(min(eq)), pct(max(eq)),
            pct(np.mean([r["err"]["early"] for r in rs])), pct(np.mean(ep)), pct(np.mean(ek)), pct(min(ek)), pct(max(ek))))
    w("\n### YADE on the same packing (YADE's contact law)\n")
    if rev["yade"]:
        yl = rev["yade_law"]
        w("Reference with YADE's law: %s, %.1f s. It differs from the default-law reference by %s (q/p), %s (p), "
          "%s (peak): the effect of the two laws' differences (clipping, torque arm).\n"
          % (setting_label(rc["ref"]), yl["ref"]["seconds"], pct(yl["ref_err_vs_default_law"]["q_over_p"]),
             pct(yl["ref_err_vs_default_law"]["p"]), pct(yl["ref_err_vs_default_law"]["peak"])))
        w("| code | setting | wall (s) | CPU (s) | load | ns/particle-step (CPU) | e(q/p) | e(q/p, α ≤ %g) | e(p) | e(peak) | "
          "YADE path loop (s) |" % rc["early"])
        w("|---|---|---|---|---|---|---|---|---|---|---|")
        for c, f, y in rev["yade"]:
            for code, r in (("femxdem", f), ("YADE", y)):
                w("| %s | %s | %.2f | %.2f | %.1f | %.0f | %s | %s | %s | %s | %s |" % (
                    code, setting_label(r["setting"]), r["seconds"], r["cpu"], r["load"],
                    1e9 * r["cpu"] / max(r["steps"] * rc["n"], 1),
                    pct(r["err"]["q_over_p"]), pct(r["err"]["early"]), pct(r["err"]["p"]), pct(r["err"]["peak"]),
                    "%.2f" % r["yade_timing"]["path_seconds_incl_outputs"] if code == "YADE" else ""))
        sp = ["%.1f× (CPU %.1f×) at c = %g" % (y["seconds"] / f["seconds"], y["cpu"] / f["cpu"], c)
              for c, f, y in rev["yade"]]
        w("\nYADE's wall time over femxdem's at the same setting and law: %s." % ", ".join(sp))
    else:
        w("Not run (no YADE points in this mode or yade missing).")

    # --- onset
    oref = ons["ref"]
    a_ref, _ = onset_of(oref)
    dref = [d for _, d in tangent_rows(oref)]
    w("\n## (2) det Q onset: error against wall time\n")
    w("Reference: %s — %.1f s; onset %s; min det Q over the rows %.4g, mean |det Q| %.4g (%d tangent rows).\n"
      % ("perturbation, δf 0.1, ε 2e-6, unbalanced %s" % fmt_g(oc["ref"]["unbalanced"]), oref["seconds"],
         ("α = %g (strain %.2f %%)" % (a_ref, 100 * STRAIN_PER_ALPHA * a_ref)) if a_ref == a_ref else
         "none up to α = %g" % oc["alpha_end"], min(dref), np.mean(np.abs(dref)), len(dref)))
    w("Tangent part: the run's CPU time less the path's alone (%.1f s CPU; a difference of two times, shown ≥ 0). "
      "Load: the machine's 1-minute load average when the run started.\n" % ons["path_cpu"])
    w("| tangent | wall (s) | CPU (s) | load | tangent part (s) | onset α | onset error (relative) | onset error (strain) | det Q error | min det Q | rows with det Q ≤ 0 |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in ons["variants"]:
        d = [x for _, x in tangent_rows(r)]
        w("| %s | %.1f | %.1f | %.1f | %.1f | %s | %s%s | %s%.3f %% | %s | %.3g | %d of %d%s |" % (
            r["name"], r["seconds"], r["cpu"], r["load"], max(r["tangent_seconds"], 0.0), ("%g" % r["onset"]) if r["onset"] == r["onset"] else "none",
            "≥ " if r["lower"] else "", pct(r["err"]), "≥ " if r["lower"] else "", 100 * r["err_strain"],
            pct(r["detq_err"]), np.nanmin(d), sum(1 for x in d if x <= 0), len(d),
            " (NaN rows)" if r["tangent_failed"] else ""))
    if ons["extension"]:
        ext = oc["extension"]
        w("\n### The onset on longer paths and other seeds (to α = %g, tangent every Δα = %g, N = %d)\n"
          % (ext["alpha_end"], ext["every"] * rc["output_every"], oc["n"]))
        w("| seed | perturbations relaxed to | wall (s) | CPU (s) | onset α | tangent rows with det Q ≤ 0 | median det Q |")
        w("|---|---|---|---|---|---|---|")
        for r in ons["extension"]:
            w("| %d | %s | %.1f | %.1f | %s | %d of %d | %.4g |" % (r["seed"], fmt_g(r["unbalanced"]), r["seconds"], r["cpu"],
                                                           ("%g" % r["onset"]) if r["onset"] == r["onset"] else "none",
                                                           r["negatives"], r["rows_t"], r["detq_median"]))

    # --- FE²
    w("\n## (3) One FE² step: top reaction error against wall time\n")
    fr = fe2["ref"]
    w("Reference: %s; contact stiffness + Aitken — step %.1f s, %d Newton iterations, R_top,y = %.6f.\n"
      % (protocol_label(fc["ref"]), fr["step_seconds"], fr["iters"], fr["ry"]))
    w("CPU: the whole process (%d threads, preparation from the shared packing cache included: a copy); load: the "
      "1-minute load average when the run started.\n" % fe2["threads"])
    w("| protocol | Newton tangent | step wall (s) | process CPU (s) | load | Newton iterations | evaluations | R_top,y | error | increment error |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for r in fe2["checks"] + fe2["runs"]:
        tn = "%s%s" % (r["tangent"], " + Aitken" if r["aitken"] else "")
        if r in fe2["checks"]:
            tn += " (reference check)"
        if r["converged"]:
            w("| %s | %s | %.2f | %.1f | %.1f | %d | %d | %.5f | %s | %s |" % (
                protocol_label(r["protocol"]), tn, r["step_seconds"], r["cpu"], r["load"], r["iters"], r["evaluations"],
                r["ry"], pct(r["err"]), pct(r["err_inc"])))
        else:
            w("| %s | %s | %.2f (failed) | %.1f | %.1f | no convergence | — | — | — | — |" % (
                protocol_label(r["protocol"]), tn, r["step_seconds"], r["cpu"], r["load"]))
    bad = [r for r in fe2["runs"] if not r["converged"]]
    if bad:
        w("\nNot converged (%d): %s" % (len(bad), "; ".join("%s, %s: %s" % (protocol_label(r["protocol"]), r["tangent"],
                                                                             r["why"][:240]) for r in bad)))
    w("\nThe tangent changes only Newton's path: at the same protocol, the converged runs should give the same "
      "reaction to within Newton's tolerance; their spread at one protocol is listed below.\n")
    by = {}
    for r in fe2["runs"]:
        if r["converged"]:
            by.setdefault(protocol_label(r["protocol"]), []).append(r)
    w("| protocol | converged tangents | max \\|ΔR\\| / \\|R_ref\\| between them |\n|---|---|---|")
    for p, rs in by.items():
        if len(rs) > 1:
            ry = [r["ry"] for r in rs]
            w("| %s | %d | %.2e |" % (p, len(rs), (max(ry) - min(ry)) / abs(fr["ry"])))
    if figs:
        w("\n## Figures\n")
        for fn in figs:
            w("![%s](%s)\n" % (os.path.basename(fn), os.path.relpath(fn, os.path.dirname(path))))
    with open(path, "w") as f:
        f.write("\n".join(L) + "\n")


# ---------------------------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    mode = "quick" if args.quick else "full"
    cfg = MODES[mode]
    if args.threads < 1:
        print("speed_vs_error: --threads must be >= 1, got %d" % args.threads, file=sys.stderr)
        return 2
    out = os.path.abspath(args.out or os.path.join(ROOT, "validation", "out",
                                                   "speed_vs_error_quick" if args.quick else "speed_vs_error"))
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    load0 = os.getloadavg()[0]
    if not os.path.isfile(BIN):
        rc, _ = cy.run_cmd(["cargo", "build", "--release", "-q"], os.path.join(out, "build.log"))
        if rc != 0:
            print("speed_vs_error FAIL cargo build failed (see %s/build.log)" % out)
            return 1
    runs = Runs(out)
    try:
        rev = study_rev(runs, cfg["rev"], out)
        rev.update(alpha_end=cfg["rev"]["alpha_end"], early=cfg["rev"]["early"], ref_n=cfg["rev"]["n"],
                   ref_seed=cfg["rev"]["seed"])
        ons = study_onset(runs, cfg["onset"], cfg["rev"])
        ons.update(n=cfg["onset"]["n"], seed=cfg["onset"]["seed"],
                   every_alpha=cfg["onset"]["every"] * cfg["rev"]["output_every"])
        fe2 = study_fe2(runs, cfg["fe2"], out, args.threads)
        fe2.update(threads=args.threads, cells=cfg["fe2"]["cells"], n=cfg["fe2"]["n"])
    except RuntimeError as e:
        print("speed_vs_error FAIL %s: %s" % (mode, e))
        return 1
    figdir = os.path.join(ROOT, "validation", "figures") if mode == "full" else os.path.join(out, "figures")
    figs = figures(rev, ons, fe2, figdir, "")
    report = os.path.join(ROOT, "validation", "SPEED_VS_ERROR.md") if mode == "full" else os.path.join(out, "SPEED_VS_ERROR.md")
    wall = time.time() - t0
    write_report(report, mode, cfg, rev, ons, fe2, figs, runs, wall, (load0, os.getloadavg()[0]))
    base = [r for r in rev["sweeps"] if r["setting"] == BASE][:1]
    pap = [r for r in ons["variants"] if r["name"].startswith("paper")][:1]
    fdef = [r for r in fe2["runs"] if r["converged"] and r["protocol"] == ("equilibrium", dict(I=1e-3, unbalanced=1e-3))
            and r["tangent"] == "contact stiffness" and r["aitken"]][:1]
    summary = "%s: %d runs (%d executed, %d cached) in %.0f s; base path e(q/p) %s e(p) %s; paper's onset %s (ref. %s); " \
              "FE² default protocol reaction error %s; report %s" % (
                  mode, runs.executed + runs.cached, runs.executed, runs.cached, wall,
                  pct(base[0]["err"]["q_over_p"]) if base else "—", pct(base[0]["err"]["p"]) if base else "—",
                  ("%g" % pap[0]["onset"]) if pap and pap[0]["onset"] == pap[0]["onset"] else "none",
                  ("%g" % onset_of(ons["ref"])[0]) if onset_of(ons["ref"])[0] == onset_of(ons["ref"])[0] else "none",
                  pct(fdef[0]["err"]) if fdef else "—", os.path.relpath(report, ROOT))
    if runs.failed:
        print("speed_vs_error FAIL %s; %d runs failed: %s" % (summary, len(runs.failed), " | ".join(runs.failed)[:500]))
        return 1
    print("speed_vs_error PASS " + summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""FE² Newton with each REV tangent: iterations per step, cut-backs, wall time, and the converged reactions
against each other.

    python validation/fe2_tangents.py [--quick] [--no-dolfinx] [--report-only]

Problems (each run to its first steps, the same increment per step as the example):
  - fe2_biaxial: examples/fe2_biaxial.json (72 Gauss points, 100-disc REVs, the equilibrium protocol, rough
    platens, weak zone), 4 of its 16 steps, without its det Q tangent (the Newton solve does not use it);
  - fe2_biaxial_yade: examples/fe2_biaxial_yade.json on 2 x 4 Q8 elements (32 points, 400-disc REVs,
    fixed_steps 100, Newton to 1e-2 as YADE), 4 of its 100 steps;
  - dolfinx_readme: the dolfinx example of docs/python.md with DEM REVs (2 x 4 Q4, 32 points, one 100-disc packing
    per point, fixed_steps 100, Newton to 1e-10 with Aitken), 4 steps, natively and in dolfinx 0.5.2.
Tangent choices: the contact stiffness with and without Aitken, the paper's perturbation protocol, the
paired one, the condensed tangent (keep_kt, with and without Aitken; drop_kt, coulomb; geometric terms on). The reactions of every
choice are compared with the contact stiffness + Aitken run: converged solutions of the same problem agree
to its Newton tolerance.

Writes validation/FE2_TANGENTS.md and validation/fe2_tangents.json (quick: fe2_biaxial_yade on 1 x 2
elements of 100-disc REVs, 2 steps, into validation/out/fe2_tangents_quick/). Runs are kept in
validation/out/fe2_tangents[_quick]/ with the problem that made them and reused only when it is the same.
"""
import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("FEMXDEM_BIN") or os.path.join(ROOT, "target", "release", "femxdem")
PY = os.path.join(ROOT, ".venv", "bin", "python")
CHOICES = [
    ("contact stiffness + Aitken", {"kind": "contact_stiffness", "sliding": "keep_kt"}, True),
    ("contact stiffness", {"kind": "contact_stiffness", "sliding": "keep_kt"}, False),
    ("paper's perturbation", {"kind": "perturbation", "df": 0.1, "eps": 2e-6, "inertial": 1e-4, "unbalanced": 1e-4,
                              "rattlers": "moving"}, False),
    ("paired", {"kind": "perturbation", "reference": "paired", "rattlers": "moving"}, False),
    ("condensed keep_kt", {"kind": "condensed", "sliding": "keep_kt", "geometric": True}, False),
    ("condensed keep_kt + Aitken", {"kind": "condensed", "sliding": "keep_kt", "geometric": True}, True),
    ("condensed drop_kt", {"kind": "condensed", "sliding": "drop_kt", "geometric": True}, False),
    ("condensed coulomb", {"kind": "condensed", "sliding": "coulomb", "geometric": True}, False),
]


def log(msg):
    print("fe2_tangents: " + msg, file=sys.stderr, flush=True)


def problems(quick):
    ex = lambda n: common.load_scene(os.path.join(ROOT, "examples", n))  # noqa: E731
    out = []
    y = ex("fe2_biaxial_yade.json")
    if quick:
        y["mesh"]["rectangle"]["cells"] = [1, 2]
        y["material"]["rev"]["sample"]["n"] = 100
        steps = 2
    else:
        y["mesh"]["rectangle"]["cells"] = [2, 4]
        steps = 4
    y["dirichlet"][2]["uy"] *= steps / y["steps"]
    y["steps"], y["output_every"] = steps, 0
    out.append(("fe2_biaxial_yade", y, False))
    if quick:
        return out
    b = ex("fe2_biaxial.json")
    b["dirichlet"][1]["uy"] *= 4 / b["steps"]
    b["steps"], b["output_every"] = 4, 0
    b["material"]["rev"].pop("detq_tangent", None)
    out.insert(0, ("fe2_biaxial", b, False))
    d = {"mesh": {"rectangle": {"size": [1.0, 2.0], "cells": [2, 4], "element": "q4"}}, "quadrature_degree": 2,
         "material": {"rev": {"sample": {"n": 100, "seed": 5}, "assign": "per_point",
                              "protocol": {"fixed_steps": {"steps": 100}}, "tangent": {}}},
         "dirichlet": [{"on": "bottom", "uy": 0.0}, {"on": "bottom", "at": [0.0, 0.0], "ux": 0.0},
                       {"on": "top", "uy": -0.004}],
         "pressure": [{"on": s, "value": 1.0, "follower": True} for s in ("left", "right")],
         "steps": 4, "output_every": 0,
         "newton": {"max_iterations": 100, "residual_rtol": 1e-10, "residual_atol": 1e-12, "increment_rtol": 1e-10}}
    out.append(("dolfinx_readme", d, True))
    return out


TIMEOUT = {"quick": 300, "full": 240}  # wall seconds a run may take before it is stopped and reported so


def run(cmd, d, key, report_only, timeout, env=None):
    done = os.path.join(d, "DONE.json")
    if os.path.isfile(done) and json.load(open(done))["key"] == key:
        return json.load(open(done))
    if report_only:
        raise RuntimeError("%s: no kept run (--report-only)" % d)
    os.makedirs(d, exist_ok=True)
    if os.path.isfile(done):
        os.remove(done)
    t0 = time.time()
    with open(os.path.join(d, "stderr.log"), "w") as err:
        try:
            rc = subprocess.call(cmd, stdout=subprocess.DEVNULL, stderr=err, env=dict(os.environ, **(env or {})),
                                 cwd=ROOT, timeout=timeout)
        except subprocess.TimeoutExpired:
            rc = None
    secs = time.time() - t0
    info = {"key": key, "rc": rc, "seconds": secs}
    if rc == 0:
        info.update(read_run(d))
    elif rc is None:
        info["error"] = "stopped after %.0f s (the time limit of a run)" % timeout
    else:
        info["error"] = " | ".join(open(os.path.join(d, "stderr.log")).read().strip().splitlines()[-1:])
    json.dump(info, open(done, "w"))
    return info


def read_run(d):
    rows = common.read_csv(os.path.join(d, "reaction.csv"))
    steps = sorted({int(r["step"]) for r in rows if int(r["step"]) > 0})
    iters = [int(next(r for r in rows if int(r["step"]) == k)["newton_iters"]) for k in steps]
    last = [r for r in rows if int(r["step"]) == steps[-1]]
    reac = {r["tag"]: [float(r["reaction_x"]), float(r["reaction_y"])] for r in last}
    s = os.path.join(d, "summary.json")
    extra = {}
    if os.path.isfile(s):
        sm = json.load(open(s))
        extra = {"cutbacks": sm.get("cutbacks"), "fallbacks": sm.get("tangent_fallbacks"),
                 "unrelaxed": sm.get("unrelaxed_condensations")}
    return dict(iters=iters, reactions=reac, **extra)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-dolfinx", action="store_true")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    base = os.path.join(ROOT, "validation", "out", "fe2_tangents_quick" if args.quick else "fe2_tangents")
    results = []
    t0 = time.time()
    for name, prob, dolfinx in problems(args.quick):
        for label, tangent, aitken in CHOICES:
            p = json.loads(json.dumps(prob))
            p["material"]["rev"]["tangent"] = tangent
            p.setdefault("newton", {})["aitken"] = aitken
            tag = label.replace(" ", "_").replace("+", "").replace("'", "")
            d = os.path.join(base, name, tag)
            os.makedirs(d, exist_ok=True)
            pf = common.write_scene(p, os.path.join(d, "problem.json"))
            codes = [("femxdem", [BIN, "fe2", pf, "--out", os.path.join(d, "native"), "--threads", "2"])]
            if dolfinx and not args.no_dolfinx:
                codes.append(("dolfinx", [PY, "fenics/femxdem_problem.py", pf, "--out", os.path.join(d, "dolfinx"),
                                          "--cache", os.path.join(base, "packings")]))
            for code, cmd in codes:
                log("%s / %s / %s" % (name, label, code))
                info = run(cmd, os.path.join(d, "native" if code == "femxdem" else "dolfinx"),
                           {"problem": p, "code": code}, args.report_only, TIMEOUT["quick" if args.quick else "full"],
                           env={"RAYON_NUM_THREADS": "2"})
                results.append(dict(problem=name, choice=label, code=code, **info))
    # The reference of each (problem, code): contact stiffness + Aitken.
    ok = True
    for r in results:
        ref = next(x for x in results if x["problem"] == r["problem"] and x["code"] == r["code"]
                   and x["choice"] == CHOICES[0][0])
        if r["rc"] == 0 and ref["rc"] == 0:
            ry = [v[1] for t, v in ref["reactions"].items() if t == "top"] or [v[1] for v in ref["reactions"].values()]
            my = [v[1] for t, v in r["reactions"].items() if t == "top"] or [v[1] for v in r["reactions"].values()]
            r["reaction_diff"] = abs(my[0] - ry[0]) / abs(ry[0])
        if r["rc"] != 0 and r["choice"] == "condensed keep_kt" and r["code"] == "femxdem":
            ok = False
    write_report(results, args, base, time.time() - t0)
    log("%s (%.0f s)" % ("PASS" if ok else "FAIL: a condensed run failed", time.time() - t0))
    return 0 if ok else 1


def write_report(results, args, base, wall):
    out = base if args.quick else os.path.join(ROOT, "validation")
    L = ["# FE² Newton with each REV tangent\n",
         "Made by `python validation/fe2_tangents.py%s` on %s, %s, 2 threads per run, one run at a time. Each row: Newton iterations of each step, cut-backs, wall seconds, tangents that fell "
         "back (perturbation runs that did not settle) or condensations of unrelaxed states answered with their "
         "affine part, and the last step's top reaction against the contact stiffness + Aitken run of the same "
         "problem and code. A run that cut a step back took other load steps, so its REVs have another history "
         "and its reaction another value (dolfinx's driver does not report cut-backs: —).\n" % (" --quick" if args.quick else "", time.strftime("%Y-%m-%d"), common.cpu_model())]
    for name in dict.fromkeys(r["problem"] for r in results):
        L.append("## %s\n" % name)
        L.append("| tangent | code | Newton iterations per step | total | cut-backs | wall (s) | fallbacks / "
                 "affine answers | top reaction vs. reference |")
        L.append("|---|---|---|---:|---:|---:|---|---:|")
        for r in results:
            if r["problem"] != name:
                continue
            if r["rc"] != 0:
                err = r.get("error", "")
                L.append("| %s | %s | failed: %s | | | %.0f | | |" % (
                    r["choice"], r["code"], err if len(err) < 160 else err[:160] + " …", r["seconds"]))
                continue
            L.append("| %s | %s | %s | %d | %s | %.1f | %s / %s | %s |" % (
                r["choice"], r["code"], ", ".join(map(str, r["iters"])), sum(r["iters"]),
                "—" if r.get("cutbacks") is None else sum(r["cutbacks"]), r["seconds"], r.get("fallbacks", "—"),
                r.get("unrelaxed", "—"),
                "%.1e" % r["reaction_diff"] if "reaction_diff" in r else "—"))
        L.append("")
    with open(os.path.join(out, "FE2_TANGENTS.md"), "w") as f:
        f.write("\n".join(L) + "\n")
    json.dump([{k: v for k, v in r.items() if k != "key"} for r in results],
              open(os.path.join(out, "fe2_tangents.json"), "w"), indent=1)


if __name__ == "__main__":
    sys.exit(main())

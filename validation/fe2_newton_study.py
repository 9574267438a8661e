#!/usr/bin/env python3
"""Which Newton tangent converges in the least wall time for FE² with DEM REVs.

Runs one small biaxial problem (rough platens, lateral follower pressure sigma0 = 1, REVs all copies of
one packing, the paper's equilibrium protocol) with each tangent choice, and reports the Newton
iterations per step, cut-backs, wall time and the final reaction, in validation/FE2_NEWTON.md
(--quick: fewer steps, into validation/out/fe2_newton_quick/).

    python3 validation/fe2_newton_study.py [--quick]
"""
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")

PERT = {"kind": "perturbation", "df": 0.1, "eps": 2e-6, "inertial": 1e-4, "unbalanced": 1e-4}
CS = {"kind": "contact_stiffness"}
VARIANTS = [
    ("perturbation, full Newton", PERT, {}),
    ("perturbation, modified Newton", PERT, {"modified": True}),
    ("perturbation, full Newton + Aitken", PERT, {"aitken": True}),
    ("contact stiffness, full Newton", CS, {}),
    ("contact stiffness + Aitken", CS, {"aitken": True}),
]


def problem(tangent, newton, steps, strain, n):
    nw = {"max_iterations": 40, "residual_rtol": 1e-2, "residual_atol": 1e-6, "increment_rtol": 1e-3}
    nw.update(newton)
    return {
        "description": "fe2_newton_study",
        "mesh": {"rectangle": {"size": [1.0, 2.0], "cells": [2, 4], "element": "q4"}},
        "material": {"rev": {
            "sample": {"n": n, "seed": 1},
            "equilibrium": {"unbalanced": 1e-3, "stress": 1e-3, "check_every": 100, "max_steps": 50000},
            "accept_unsettled": True,
            "tangent": tangent,
        }},
        "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0}, {"on": "top", "ux": 0.0, "uy": -2.0 * strain}],
        "pressure": [{"on": "left", "value": 1.0, "follower": True}, {"on": "right", "value": 1.0, "follower": True}],
        "steps": steps,
        "newton": nw,
        "output_every": 0,
    }


def main():
    quick = "--quick" in sys.argv
    out = os.path.join(ROOT, "validation", "out", "fe2_newton_quick" if quick else "fe2_newton")
    os.makedirs(out, exist_ok=True)
    steps, strain, n = (3, 0.0075, 100) if quick else (8, 0.02, 100)
    limit = 300 if quick else 900
    rows = []
    for name, tangent, newton in VARIANTS:
        d = os.path.join(out, name.replace(" ", "_").replace(",", "").replace("+", "p"))
        f = d + ".json"
        common.write_scene(problem(tangent, newton, steps, strain, n), f)
        t0 = time.time()
        try:
            r = subprocess.run([BIN, "fe2", f, "--out", d], capture_output=True, text=True, timeout=limit)
        except subprocess.TimeoutExpired:
            wall = time.time() - t0
            part = os.path.join(d, "reaction.csv.part")
            done = [x for x in common.read_csv(part) if x["tag"] == "top"] if os.path.isfile(part) else []
            its = " ".join(x["newton_iters"] for x in done[1:])
            rows.append((name, "%s — not finished in %d s (step %d of %d)" % (its, limit, len(done) - 1, steps), "", "", wall, ""))
            print("%-36s timed out after %d s at step %d" % (name, limit, len(done) - 1))
            continue
        wall = time.time() - t0
        if r.returncode != 0:
            rows.append((name, "failed: " + (r.stderr.strip().splitlines() or ["?"])[-1][:120], "", "", wall, ""))
            continue
        s = json.load(open(os.path.join(d, "summary.json")))
        top = [x for x in s["reactions"] if x[0] == "top"][0][1][1]
        rows.append((name, " ".join(map(str, s["newton_iterations"])), sum(s["cutbacks"]), s["evaluations"], wall, top))
        print("%-36s iterations %-30s cut-backs %s wall %.1f s top reaction %.4f" % (name, rows[-1][1], rows[-1][2], wall, top))
    best = min((r for r in rows if r[5] != ""), key=lambda r: r[4], default=None)
    md = ["# FE² Newton: which tangent converges in the least wall time", "",
          "One biaxial problem: a 1 × 2 specimen, 2 × 4 Q4 elements (32 Gauss points), rough platens, a lateral "
          "follower pressure σ0 = 1, %d-disc periodic REVs (all copies of one packing), the paper's equilibrium "
          "protocol (relaxation budget 50 000 steps, `accept_unsettled`), %d steps to %.1f %% axial strain; Newton to "
          "1e-2 of the first residual or a correction below 1e-3 of the displacement (the REVs' noise floor). "
          "Run by `validation/fe2_newton_study.py%s` on this machine (2 threads)." % (n, steps, 100 * strain * 1.0, " --quick" if quick else ""),
          "", "| tangent | Newton iterations per step | cut-backs | evaluations | wall (s) | top reaction at the end |",
          "|---|---|---|---|---|---|"]
    for r in rows:
        md.append("| %s | %s | %s | %s | %.1f | %s |" % (r[0], r[1], r[2], r[3], r[4], ("%.4f" % r[5]) if r[5] != "" else ""))
    if best:
        md += ["", "Least wall time: **%s** (%.1f s)." % (best[0], best[4])]
    path = os.path.join(out if quick else os.path.join(ROOT, "validation"), "FE2_NEWTON.md")
    with open(path, "w") as fh:
        fh.write("\n".join(md) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()

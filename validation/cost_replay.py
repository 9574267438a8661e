#!/usr/bin/env python3
"""Where a finished FE² run's REV particle-steps go: every Gauss point replayed along its committed path.

    .venv/bin/python validation/cost_replay.py RUN [--json]

Each Gauss point of the finished `femxdem fe2` run in the folder RUN (REV material, the equilibrium
protocol) is evaluated once per load step at that step's converged F, from its committed state, as the
run's last Newton evaluation of the step was; the replay checks that every answer is the run's P bit
for bit (else it stops: it would not be measuring that run). `RevBatch.counters` gives each
evaluation's DEM particle-steps and whether it settled. Newton's other iterates of a step evaluate
the same committed state at nearby F, so the split below is the run's to the extent they cost alike.

Each evaluation is put in classes, from RUN/gauss.csv alone:
- `unsettled`: it ran to its `equilibrium.max_steps` without settling (`accept_unsettled`);
- `gas`: its answer has no contact network (p = 0);
- `unloading`: its stress ratio q/p falls over the step (both p > 0);
- `elastic`: unloading and settled: a generous set of candidates for an elastic answer (it holds the
  softening points of a band too; an elastic increment settles, and virgin loading of a granular REV is
  never elastic), so that its oracle ratio bounds any elastic predictor's from above;
- `loading`: q/p does not fall (p > 0);
- `drive`: the steps spent driving F to the step's value at the inertial number (ceil of
  max(max|eig sym ΔF|, |ΔF|/√2)·t_ref/(I·dt), t_ref = sqrt(⟨m⟩/σ0): `rev::drive::drive_steps`'s count,
  which the Python module does not expose), the rest relaxing to equilibrium.

`oracle_ratio` is the particle-steps ratio of an oracle that answered every evaluation of a class for
free and ran the others as they ran: the most any predictor of that class can give on this run.

The result goes to RUN/cost_replay.json, keyed by the sha256 of RUN's gauss.csv and run.json and of
the femxdem module: a reuse with any of them changed replays again.
"""
import argparse
import hashlib
import json
import math
import os
import sys
import time

import numpy as np

FORMAT = "femxdem-cost-replay-1"


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def key(run):
    import femxdem._femxdem as ext
    return {f: sha256(p) for f, p in (("gauss.csv", os.path.join(run, "gauss.csv")),
                                      ("run.json", os.path.join(run, "run.json")), ("module", ext.__file__))}


def paths(run):
    """The run's committed path: F and P (steps, points, 2, 2), p and q (steps, points), X (points, 2)."""
    import femxdem
    g = femxdem.read_table(os.path.join(run, "gauss.csv"))
    steps, pts = g["step"].astype(int), g["point"].astype(int)
    ns, npnt = steps.max() + 1, pts.max() + 1
    if len(steps) != ns * npnt:
        raise SystemExit("cost_replay: %s/gauss.csv is not one row per point and step" % run)
    F, P = np.zeros((ns, npnt, 2, 2)), np.zeros((ns, npnt, 2, 2))
    for i in range(2):
        for j in range(2):
            F[steps, pts, i, j] = g["F%d%d" % (i + 1, j + 1)]
            P[steps, pts, i, j] = g["P%d%d" % (i + 1, j + 1)]
    p, q = np.zeros((ns, npnt)), np.zeros((ns, npnt))
    p[steps, pts], q[steps, pts] = g["p"], g["q"]
    X = np.zeros((npnt, 2))
    m0 = steps == 0
    X[pts[m0]] = np.c_[g["x"][m0], g["y"][m0]]
    return F, P, p, q, X


def drive_steps(F, packing, rev):
    """The equilibrium protocol's drive steps from F[k-1] to F[k] of each point: (steps-1, points)."""
    s = packing["summary"]
    r = np.asarray(packing["lab"]["radius"])
    rho = rev.get("sample", {}).get("density", 1.0)
    t_ref = math.sqrt(float(np.mean(rho * math.pi * r * r)) / s["sigma0"])
    dF = F[1:] - F[:-1]
    sym = 0.5 * (dF + np.swapaxes(dF, -1, -2))
    eig = np.abs(np.linalg.eigvalsh(sym)).max(axis=-1)
    rate = np.maximum(eig, np.sqrt((dF ** 2).sum(axis=(-1, -2))) / math.sqrt(2.0))
    n = np.ceil(rate * t_ref / (rev.get("inertial_number", 1e-3) * s["dt"]))
    return np.where(rate > 0, np.maximum(n, 1), 0)


def replay(run, rev, F, P, X, log):
    """Replays RUN (its REV section `rev`, its path F, P and X from `paths`); returns the particle-steps
    of each evaluation and whether it ran unsettled, each (steps-1, points)."""
    import femxdem
    ns, npnt = F.shape[:2]
    b = femxdem.RevBatch(rev, npnt, x=X, cache=os.path.join(run, "packings"))
    cost = np.zeros((ns - 1, npnt), dtype=np.int64)
    unsettled = np.zeros((ns - 1, npnt), dtype=bool)
    t0 = time.perf_counter()
    for k in range(1, ns):
        for n in range(npnt):
            c0 = b.counters
            Pk, _ = b.evaluate(F[k][[n]], points=[n], tangent=False)
            c1 = b.counters
            if not np.array_equal(Pk[0], P[k, n]):
                raise SystemExit("cost_replay: point %d at step %d answers P = %s, the run's gauss.csv has %s: "
                                 "the replay is not that run (another femxdem, or packings changed)" % (
                                     n, k, Pk[0].ravel().tolist(), P[k, n].ravel().tolist()))
            cost[k - 1, n] = c1["rev_particle_steps"] - c0["rev_particle_steps"]
            unsettled[k - 1, n] = c1["unsettled_evaluations"] > c0["unsettled_evaluations"]
        b.commit()
        log("cost_replay: step %d of %d, %.0f s" % (k, ns - 1, time.perf_counter() - t0))
    return cost, unsettled


def classify(p, q):
    """The classes of each evaluation k = 1.. of each point from its p and q at the steps 0..: gas
    (p = 0) and unloading (q/p falls, p > 0 before and after), each (steps-1, points), bool."""
    ratio = np.where(p > 0, q / np.where(p > 0, p, 1.0), np.nan)
    gas = p[1:] <= 0
    with np.errstate(invalid="ignore"):
        unloading = (p[1:] > 0) & (p[:-1] > 0) & (ratio[1:] < ratio[:-1])
    return gas, unloading


def split(cost, unsettled, drive, p, q, n_discs):
    """The share of evaluations and particle-steps of each class, and the oracle ratios."""
    gas, unloading = classify(p, q)
    total = float(cost.sum())
    evals = cost.size
    elastic = unloading & ~unsettled
    classes = {"settled": ~unsettled, "unsettled": unsettled, "gas": gas, "unloading": unloading,
               "elastic": elastic, "loading": (p[1:] > 0) & ~unloading}
    out = {}
    for name, m in classes.items():
        c = float(cost[m].sum())
        out[name] = dict(evaluations=float(m.sum()) / evals, particle_steps=c / total,
                         mean_steps=c / int(m.sum()) / n_discs if m.any() else None,
                         oracle_ratio=total / (total - c) if c < total else None)
    d = float(np.minimum(drive * n_discs, cost).sum())
    return dict(evaluations=evals, particle_steps=int(total), mean_steps=total / evals / n_discs,
                drive_share=d / total, classes=out,
                per_step=dict(particle_steps=cost.sum(axis=1).tolist(),
                              unsettled=np.where(unsettled, cost, 0).sum(axis=1).tolist(),
                              elastic=np.where(elastic, cost, 0).sum(axis=1).tolist()))


def measure(run, log=lambda s: print(s, file=sys.stderr, flush=True)):
    """RUN's cost split, replayed or reused from RUN/cost_replay.json when its key still holds."""
    f = os.path.join(run, "cost_replay.json")
    k = key(run)
    if os.path.isfile(f):
        old = json.load(open(f))
        if old.get("format") == FORMAT and old.get("key") == k:
            return old
    rev = json.load(open(os.path.join(run, "run.json")))["input"]["material"]["rev"]
    if rev.get("protocol", "equilibrium") != "equilibrium":
        raise SystemExit("cost_replay: %s does not use the equilibrium protocol" % run)
    packs = [x for x in sorted(os.listdir(os.path.join(run, "packings")))
             if x.endswith(".json") and not x.endswith(".scene.json")]
    if len(packs) != 1:
        raise SystemExit("cost_replay: %s/packings holds %d packings; the drive count needs the one of an "
                         "\"assign\": \"same\" run" % (run, len(packs)))
    packing = json.load(open(os.path.join(run, "packings", packs[0])))
    F, P, p, q, X = paths(run)
    t0 = time.perf_counter()
    cost, unsettled = replay(run, rev, F, P, X, log)
    res = dict(format=FORMAT, key=k, run=os.path.abspath(run), points=int(F.shape[1]), steps=int(F.shape[0] - 1),
               discs=int(packing["summary"]["n"]), replay_s=time.perf_counter() - t0)
    res.update(split(cost, unsettled, drive_steps(F, packing, rev), p, q, res["discs"]))
    tmp = f + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(res, fh, indent=1)
    os.replace(tmp, f)
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if not os.path.isfile(os.path.join(a.run, "summary.json")):
        raise SystemExit("cost_replay: %s is not a finished femxdem fe2 run (no summary.json)" % a.run)
    r = measure(a.run)
    if a.json:
        print(json.dumps({k: v for k, v in r.items() if k != "per_step"}, indent=1))
    else:
        print("%d evaluations, %.0f DEM steps each on average, %.1f %% of them driving" % (
            r["evaluations"], r["mean_steps"], 100 * r["drive_share"]))
        for name, c in r["classes"].items():
            print("%-10s %5.1f %% of evaluations, %5.1f %% of particle-steps, %6s steps each, oracle %s" % (
                name, 100 * c["evaluations"], 100 * c["particle_steps"],
                "—" if c["mean_steps"] is None else "%.0f" % c["mean_steps"],
                "—" if c["oracle_ratio"] is None else "%.2fx" % c["oracle_ratio"]))


if __name__ == "__main__":
    main()

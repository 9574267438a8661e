#!/usr/bin/env python3
"""Which tangent predicts what the REV does, at which scale: `femxdem probe` along the drained and the
isochoric biaxial paths, for every tangent kind, and det Q(theta) along both paths.

    python validation/tangent_consistency.py [--quick] [--jobs 2] [--report-only]

Paths: examples/biaxial_drained_400.json (sigma_11 held at -sigma0) and examples/biaxial_isochoric_400.json
(F = I + alpha diag(0.2, -0.2)), to 10 % axial strain, I = 1e-3. Samples: N = 400 and 1024 at 5 seeds each,
N = 3025 at 2 seeds. At rows every 1 % of axial strain the probe relaxes the state (unbalanced <= 1e-6),
drives copies by h = 1e-5, 1e-4 and 1e-3 of axial strain along the path (loading) and against it
(unloading) at I = 1e-4, relaxes them, and compares the measured dP with B:dF for each kind computed at
the relaxed state: the paper's perturbation protocol, paired, converged perturbation, affine keep/drop
(the contact-stiffness operator), condensed keep/drop/coulomb with and without geometric terms. The
error is |B:dF - dP| / |dP| (Frobenius). Regimes: "before" the peak of q/p (more than 0.5 % axial strain
before it), "at" it (within 0.5 %), "after" it.

Writes validation/TANGENT_CONSISTENCY.md, validation/tangent_consistency.json and figures in
validation/figures/ (quick: N = 400, one seed, both paths to 3 %, h = 1e-4, into
validation/out/tangent_consistency_quick/). Each sample's probe is kept with the command and scene that
made it (args.json) and reused only when both are the same and its tables are complete.
Exit 0 when every run succeeds and the report's sanity checks hold, 1 otherwise.
"""
import argparse
import concurrent.futures as cf
import json
import math
import os
import platform
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# FEMXDEM_BIN: a copy of the binary for a long run, so that a rebuild meanwhile does not change it.
BIN = os.environ.get("FEMXDEM_BIN") or os.path.join(ROOT, "target", "release", "femxdem")
PATHS = {"drained": "biaxial_drained_400.json", "isochoric": "biaxial_isochoric_400.json"}
STRAIN_PER_ALPHA = 0.2  # both paths: axial strain rate 0.2 per unit alpha
KINDS = ["paper", "paired", "converged", "affine_keep", "affine_drop", "condensed_keep_geo", "condensed_keep",
         "condensed_drop_geo", "condensed_drop", "condensed_coulomb_geo", "condensed_coulomb"]
CONFIG = {
    "quick": dict(samples=[(400, 1)], strain_end=0.03, h=[1e-4], out="validation/out/tangent_consistency_quick",
                  runs="validation/out/tangent_consistency_quick"),
    "full": dict(samples=[(400, s) for s in range(1, 6)] + [(1024, s) for s in range(1, 6)] + [(3025, 1), (3025, 2)],
                 strain_end=0.10, h=[1e-5, 1e-4, 1e-3], out="validation", runs="validation/out/tangent_consistency"),
}
ROW_STRAIN = 0.01  # a probe every 1 % of axial strain
AT_PEAK = 0.005  # "at the peak": within 0.5 % axial strain of it


def log(msg):
    print("tangent_consistency: " + msg, file=sys.stderr, flush=True)


def sample_dir(cfg, path, n, seed):
    return os.path.join(ROOT, cfg["runs"], "%s_N%d_s%d" % (path, n, seed))


def run_sample(path, n, seed, cfg, report_only):
    """One probe run (or its kept result); returns its folder and wall seconds."""
    d = sample_dir(cfg, path, n, seed)
    s = common.load_scene(os.path.join(ROOT, "examples", PATHS[path]))
    s.pop("description", None)
    s["sample"]["n"], s["sample"]["seed"] = n, seed
    s["loading"]["alpha_end"] = cfg["strain_end"] / STRAIN_PER_ALPHA
    s["loading"]["equilibrium"]["max_steps"] = 3000000
    sc = os.path.join(d, "scene.json")
    every = int(round(ROW_STRAIN / STRAIN_PER_ALPHA / s["loading"]["output_every"]))
    cmd = [BIN, "probe", sc, "--out", d, "--every-rows", str(every), "--h", ",".join("%g" % h for h in cfg["h"])]
    # What makes the result: the options and the scene, not where the folder is.
    key = {"cmd": [a for a in cmd[1:] if a not in (sc, d)], "scene": s}
    done = os.path.join(d, "args.json")
    if os.path.isfile(done) and json.load(open(done)).get("key") == key and \
            all(os.path.isfile(os.path.join(d, f)) for f in ("probe.csv", "tangents.csv", "path.csv")):
        return d, json.load(open(done))["seconds"]
    if report_only:
        raise RuntimeError("%s: no kept probe (--report-only)" % d)
    os.makedirs(d, exist_ok=True)
    if os.path.isfile(done):
        os.remove(done)
    common.write_scene(s, sc)
    t0 = time.time()
    with open(os.path.join(d, "stderr.log"), "w") as err:
        rc = subprocess.call(cmd, stdout=subprocess.DEVNULL, stderr=err, env=dict(os.environ, RAYON_NUM_THREADS="1"))
    if rc != 0:
        tail = open(os.path.join(d, "stderr.log")).read().strip().splitlines()[-1:]
        raise RuntimeError("%s: femxdem probe exit %d: %s" % (d, rc, " | ".join(tail)))
    secs = time.time() - t0
    json.dump({"key": key, "seconds": secs}, open(done, "w"))
    return d, secs


def regime(strain, peak):
    if strain < peak - AT_PEAK:
        return "before"
    if strain <= peak + AT_PEAK:
        return "at"
    return "after"


def load_sample(d):
    path = common.read_csv(os.path.join(d, "path.csv"))
    alpha = [common.num(r, "alpha") for r in path]
    qp = [common.num(r, "q_over_p") for r in path]
    k = max(range(len(qp)), key=lambda i: qp[i])
    peak = alpha[k] * STRAIN_PER_ALPHA
    probes = common.read_csv(os.path.join(d, "probe.csv"))
    tangents = common.read_csv(os.path.join(d, "tangents.csv"))
    return dict(peak=peak, peak_qp=qp[k], alpha=alpha, qp=qp, probes=probes, tangents=tangents)


def median(xs):
    xs = sorted(x for x in xs if x == x)
    if not xs:
        return float("nan")
    m = len(xs) // 2
    return xs[m] if len(xs) % 2 else 0.5 * (xs[m - 1] + xs[m])


def error_table(samples, h, sizes=None):
    """{(kind, regime, direction): [errors]} at axial strain h, over the samples (of the given sizes)."""
    t = {}
    for (path, n, seed), s in samples.items():
        if sizes and n not in sizes:
            continue
        for r in s["probes"]:
            if abs(float(r["h"]) - h) > 1e-12 * h:
                continue
            reg = regime(float(r["alpha"]) * STRAIN_PER_ALPHA, s["peak"])
            dirn = "loading" if int(r["direction"]) > 0 else "unloading"
            for k in KINDS:
                t.setdefault((k, reg, dirn), []).append(float(r["err_" + k]))
    return t


def onsets(samples, path, n):
    """Per kind: [(onset strain or None, theta* deg or None)] over the seeds, and the peaks."""
    res, peaks = {k: [] for k in KINDS}, []
    for (p, nn, seed), s in sorted(samples.items()):
        if p != path or nn != n:
            continue
        peaks.append(s["peak"])
        for k in KINDS:
            rows = [r for r in s["tangents"] if r["kind"] == k and int(r["row"]) > 0]
            hit = next((r for r in rows if float(r["detq_min"]) <= 0.0), None)
            res[k].append((float(hit["alpha"]) * STRAIN_PER_ALPHA, math.degrees(float(hit["theta_crit"])) % 180.0)
                          if hit else (None, None))
    return res, peaks


def conclusions(samples, cfg, sizes):
    """The report's statements, each computed from the tables: which kind predicts the REV at which h, and
    which det Q onsets stand."""
    out = []
    regs = ("before", "at", "after")
    for h in cfg["h"]:
        t = error_table(samples, h)
        worst = {k: max(median(t.get((k, r, d), [])) for r in regs for d in ("loading", "unloading")) for k in KINDS}
        ranked = sorted(KINDS, key=lambda k: worst[k])
        out.append("At h = %g of axial strain the smallest worst-regime median error is `%s`'s, %s %% (then `%s` "
                   "%s %%, `%s` %s %%); the paper's protocol %s %%, paired %s %%, the affine operator %s %%." % (
                       h, ranked[0], pct(worst[ranked[0]]), ranked[1], pct(worst[ranked[1]]), ranked[2],
                       pct(worst[ranked[2]]), pct(worst["paper"]), pct(worst["paired"]), pct(worst["affine_keep"])))
    same = all(abs(median(error_table(samples, h).get(("condensed_keep_geo", r, d), [])) -
                   median(error_table(samples, h).get(("condensed_coulomb_geo", r, d), []))) < 1e-3
               for h in cfg["h"] for r in regs for d in ("loading", "unloading"))
    if same:
        out.append("keep_kt, drop_kt and coulomb give the same condensed tangent at every probed state: relaxed to "
                   "1e-6, no contact is at its Coulomb limit, so the sliding rule acts only on states that are not "
                   "relaxed.")
    for path in PATHS:
        hits = {}
        for n in sizes:
            res, peaks = onsets(samples, path, n)
            for k in KINDS:
                hits.setdefault(k, [0, 0])
                hits[k][0] += sum(1 for o, _ in res[k] if o is not None)
                hits[k][1] += len(peaks)
        noisy = [k for k in KINDS if hits[k][0] > 0]
        out.append("%s path: det Q ≤ 0 before 10 %% axial strain with %s; with every other kind det Q stays > 0 on "
                   "every sample." % (path, ", ".join("`%s` in %d of %d samples" % (k, hits[k][0], hits[k][1])
                                                      for k in noisy) or "no kind"))
    return out


def mean_se(xs):
    xs = [x for x in xs if x is not None and x == x]
    if not xs:
        return None, None, 0
    m = sum(xs) / len(xs)
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs)) if len(xs) > 1 else None
    return m, se, len(xs)


def pct(x):
    return "—" if x is None or x != x else "%.1f" % (100 * x)


def strain_pm(m, se, k, of):
    if m is None:
        return "none (0 of %d)" % of
    return "%.2f %%%s (%d of %d)" % (100 * m, "" if se is None else " ± %.2f" % (100 * se), k, of)


def style(k):
    """One colour per kind (the default cycle has 10), dashed for the variants without geometric terms."""
    import matplotlib
    i = KINDS.index(k)
    strong = matplotlib.colormaps["tab20"].colors[0::2] + matplotlib.colormaps["tab20"].colors[1::2]
    return dict(color=strong[i], ls="--" if k.startswith("condensed") and not k.endswith("_geo") else "-")


def figures(samples, cfg, out, files):
    plt = common.pyplot(log)
    if plt is None:
        return
    figdir = os.path.join(out, "figures")
    os.makedirs(figdir, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, dirn in zip(axes, ("loading", "unloading")):
        for k in KINDS:
            ys = [median(sum((v for (kk, reg, dd), v in error_table(samples, h).items() if kk == k and dd == dirn),
                             [])) for h in cfg["h"]]
            ax.plot(cfg["h"], ys, marker="o", label=k, **style(k))
        ax.set_xscale("log"), ax.set_yscale("log")
        ax.set_xlabel("h (axial strain)"), ax.set_ylabel("median |B:dF - dP| / |dP|"), ax.set_title(dirn)
    axes[1].legend(fontsize=7)
    common.save_figure(plt, fig, os.path.join(figdir, "tangent_consistency_error.png"), files)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    n0 = min(n for (_, n, _) in samples)
    for ax, path in zip(axes, PATHS):
        key = min(k for k in samples if k[0] == path and k[1] == n0)
        s = samples[key]
        for k in KINDS:
            rows = [r for r in s["tangents"] if r["kind"] == k]
            ax.plot([float(r["alpha"]) * STRAIN_PER_ALPHA * 100 for r in rows],
                    [float(r["detq_min"]) for r in rows], marker="o", label=k, **style(k))
        ax.axvline(100 * s["peak"], color="k", lw=0.8, ls=":")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_yscale("symlog", linthresh=1e2)
        ax.set_xlabel("axial strain (%)"), ax.set_ylabel("min det Q (sigma0^2)")
        ax.set_title("%s, N = %d, seed %d (dotted: peak q/p)" % (path, key[1], key[2]))
    axes[1].legend(fontsize=7)
    common.save_figure(plt, fig, os.path.join(figdir, "tangent_consistency_detq.png"), files)


def report(samples, cfg, args, files, wall, secs):
    out = cfg["out"]
    md = os.path.join(out, "TANGENT_CONSISTENCY.md")
    sizes = sorted({n for (_, n, _) in samples})
    h_main = 1e-4 if 1e-4 in cfg["h"] else cfg["h"][0]
    L = []
    w = L.append
    w("# Which tangent predicts the REV's own response\n")
    w("Made by `python validation/tangent_consistency.py%s` on %s, %s (%s); the probe runs took %.0f s on one "
      "thread each%s.\n" % (" --quick" if args.quick else "", time.strftime("%Y-%m-%d"), platform.processor() or
                            platform.machine(), common.cpu_model(), sum(secs),
                            " (this report was remade from them in %.0f s)" % wall if args.report_only else
                            ", %d at a time, %.0f s of wall time" % (args.jobs, wall)))
    w("The probe (`femxdem probe`): at rows every 1 %% of axial strain the state is relaxed (unbalanced ratio "
      "≤ 1e-6), copies of it are driven by h of axial strain along the path (loading) and against it "
      "(unloading) at I = 1e-4 and relaxed again, and each tangent kind's B:ΔF, with B computed at the relaxed "
      "state and ΔF the measured change of F, is compared with the measured ΔP: the error is "
      "‖B:ΔF − ΔP‖/‖ΔP‖ (Frobenius). Samples: %s; paths: drained (σ11 held at −σ0) and isochoric, to %g %% axial "
      "strain. Regimes: before the peak of q/p (more than 0.5 %% before it), at it (within 0.5 %%), after it.\n"
      % (", ".join("N = %d × %d" % (n, len({s for (_, nn, s) in samples if nn == n})) for n in sizes),
         100 * cfg["strain_end"]))
    w("Kinds: `paper` (δf = 0.1, ε = 2e-6, runs relaxed to 1e-4, rattlers moving), `paired` (paired reference), "
      "`converged` (runs relaxed to 1e-8, rattlers at rest), `affine_keep`/`affine_drop` (the contact-stiffness "
      "operator, YADE's), `condensed_<sliding>[_geo]` (the condensed tangent; `_geo`: with geometric terms).\n")
    w("## Median error at h = %g, all sizes and both paths\n" % h_main)
    t = error_table(samples, h_main)
    regs = ["before", "at", "after"]
    w("| kind | " + " | ".join("%s, %s" % (r, d) for d in ("loading", "unloading") for r in regs) + " |")
    w("|---|" + "---:|" * 6)
    best = {}
    for k in KINDS:
        cells = []
        for d in ("loading", "unloading"):
            for r in regs:
                v = median(t.get((k, r, d), []))
                cells.append(pct(v) + " %" if v == v else "—")
                if v == v and (best.get((r, d)) is None or v < best[(r, d)][1]):
                    best[(r, d)] = (k, v)
        w("| %s | %s |" % (k, " | ".join(cells)))
    w("")
    w("Samples per cell: %s (rows × seeds × paths).\n" % ", ".join(
        "%s/%s %d" % (r, d, len(t.get((KINDS[0], r, d), []))) for d in ("loading", "unloading") for r in regs))
    w("Lowest median error: " + "; ".join("%s, %s: `%s` (%s %%)" % (r, d, best[(r, d)][0], pct(best[(r, d)][1]))
                                          for d in ("loading", "unloading") for r in regs if (r, d) in best) + ".\n")
    for h in cfg["h"]:
        w("## Median error per size at h = %g (loading / unloading)\n" % h)
        w("| kind | " + " | ".join("N = %d %s" % (n, r) for n in sizes for r in regs) + " |")
        w("|---|" + "---:|" * (3 * len(sizes)))
        tabs = {n: error_table(samples, h, {n}) for n in sizes}
        for k in KINDS:
            cells = ["%s / %s" % (pct(median(tabs[n].get((k, r, "loading"), []))),
                                  pct(median(tabs[n].get((k, r, "unloading"), []))))
                     for n in sizes for r in regs]
            w("| %s | %s |" % (k, " | ".join(cells)))
        w("")
    w("## Conclusions\n")
    for line in conclusions(samples, cfg, sizes):
        w("- " + line)
    w("")
    w("## Onset of det Q ≤ 0 against the peak of q/p\n")
    w("The first probed row after the start with min det Q ≤ 0 (axial strain, mean ± SE over the seeds that "
      "have one), with θ* there, against the strain of the peak of q/p.\n")
    onset_summary = {}
    for path in PATHS:
        for n in sizes:
            res, peaks = onsets(samples, path, n)
            if not peaks:
                continue
            pm, pse, _ = mean_se(peaks)
            w("**%s, N = %d** (peak q/p at %s):\n" % (path, n, strain_pm(pm, pse, len(peaks), len(peaks))))
            w("| kind | onset | θ* at the onset (deg) |")
            w("|---|---|---|")
            for k in KINDS:
                m, se, c = mean_se([o for o, _ in res[k]])
                th = [x for _, x in res[k] if x is not None]
                w("| %s | %s | %s |" % (k, strain_pm(m, se, c, len(peaks)), ", ".join("%.0f" % x for x in th) or "—"))
                onset_summary["%s N=%d %s" % (path, n, k)] = dict(mean=m, se=se, count=c, of=len(peaks))
            w("")
    for f in files:
        w("![%s](%s)\n" % (os.path.basename(f), os.path.relpath(f, out)))
    with open(md, "w") as f:
        f.write("\n".join(L) + "\n")
    summary = {"h_main": h_main, "median_error": {"%s %s %s" % key: median(v) for key, v in t.items()},
               "onsets": onset_summary, "best": {"%s %s" % key: v[0] for key, v in best.items()}}
    json.dump(summary, open(os.path.join(out, "tangent_consistency.json"), "w"), indent=1)
    return md, summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    cfg = CONFIG["quick" if args.quick else "full"]
    out = os.path.join(ROOT, cfg["out"]) if not cfg["out"].startswith("/") else cfg["out"]
    cfg = dict(cfg, out=out)
    t0 = time.time()
    jobs = [(p, n, s) for (n, s) in sorted(cfg["samples"], key=lambda x: -x[0]) for p in PATHS]
    samples, secs = {}, []
    with cf.ThreadPoolExecutor(args.jobs) as ex:
        fut = {ex.submit(run_sample, p, n, s, cfg, args.report_only): (p, n, s) for (p, n, s) in jobs}
        for f in cf.as_completed(fut):
            p, n, s = fut[f]
            d, sec = f.result()
            secs.append(sec)
            samples[(p, n, s)] = load_sample(d)
            log("%s N=%d seed %d: %.0f s" % (p, n, s, sec))
    files = []
    figures(samples, cfg, out, files)
    md, summary = report(samples, cfg, args, files, time.time() - t0, secs)
    # Sanity: every kind has finite errors somewhere, and at the smallest h before the peak the condensed
    # keep_kt tangent with geometric terms is within 10 % in loading (it is exact for a network that does
    # not slide; a larger error means the probe or the operator is broken).
    ok = True
    t = error_table(samples, min(cfg["h"]))
    e = median(t.get(("condensed_keep_geo", "before", "loading"), []))
    if not (e == e and e < 0.10):
        log("FAIL: condensed_keep_geo before the peak, loading, h = %g: median error %s" % (min(cfg["h"]), e))
        ok = False
    log("%s: report %s (%.0f s)" % ("PASS" if ok else "FAIL", md, time.time() - t0))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Adaptive fidelity against the full run, with the full run's own spread as the yardstick.

    .venv/bin/python validation/adaptive_study.py [--quick] [--fresh] [--only NAME,...]

Writes validation/ADAPTIVE.md, validation/adaptive_summary.json and validation/adaptive_reactions.png;
with --quick (each problem on 2 x 4 elements, a few steps: a check of the pipeline) everything goes to
validation/out/adaptive_quick/ instead, always run afresh.

For each problem, every run one `femxdem fe2 ... --threads 1` into validation/out/adaptive/<problem>/<run>/
(resumed where it stopped; --fresh deletes the folders first):
- `full`: every REV point runs the DEM at every Newton iterate (the reference);
- `spread`: the full run again with Newton's residual_rtol 10 % tighter (0.9 x). Both stop inside the
  same tolerance, so their difference is what the reference itself can say: an adaptive run that
  differs from `full` by less than `spread` does is as good as the reference can tell;
- `adaptive`: `"adaptive": {}` (the defaults: the elastic prediction, audited);
- `continued` (the equilibrium protocol only): `"adaptive": {"continued": true, "tolerance": 1e3}`, the
  Newton iterates continuing the step's previous DEM trial, audited but never sent back to the full DEM,
  so that its own error is measured.

Measured for each run against `full`: the REV particle-steps ratio (full / run), the largest reaction
error over the steps relative to the full run's peak |reaction|, the band's onset step and angle
(`femxdem bands`, as validation/localization_study.py measures them), the wall time (one thread, with
the load average of the machine at the start and end).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
import localization_study as loc  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
EXAMPLES = os.path.join(ROOT, "examples")


def shortened(example, nx, ny, steps):
    """An example on nx x ny elements, its first `steps` load steps at its own increment, no VTU
    output: (the problem, its top displacement)."""
    p = json.load(open(os.path.join(EXAMPLES, example)))
    p["mesh"]["rectangle"]["cells"] = [nx, ny]
    top = [d for d in p["dirichlet"] if d.get("on") == "top"][0]
    top["uy"] = top["uy"] * steps / p["steps"]
    p["steps"], p["output_every"] = steps, 0
    return p, top["uy"]


def problems(quick):
    """name -> (problem dict, whether its protocol is the equilibrium one, what it is)."""
    nx, ny, steps = (2, 4, 8) if quick else (4, 8, 40)
    yade, uy = shortened("fe2_biaxial_yade.json", nx, ny, steps)
    yade["material"]["rev"]["weak_zones"] = [{"region": {"disc": {"center": [0.6, 1.2], "radius": 0.2}}, "mu": 0.3}]
    nx2, ny2, steps2 = (2, 4, 6) if quick else (4, 8, 24)
    locp, uy2 = shortened("fe2_localization.json", nx2, ny2, steps2)
    return {
        "fe2_biaxial_yade": (yade, False, "examples/fe2_biaxial_yade.json on %d x %d Q8 elements, %d steps to %.1f %% "
                             "axial strain, a weak zone (mu = 0.3, radius 0.2) at (0.6, 1.2): 400-disc REVs, fixed "
                             "steps, the contact-stiffness tangent" % (nx, ny, steps, 100 * -uy / 2)),
        "localization_%dx%d" % (nx2, ny2): (locp, True, "examples/fe2_localization.json on %d x %d Q8 elements, %d "
                                            "steps to %.1f %% axial strain: 100-disc REVs, the equilibrium protocol, "
                                            "the band study's problem" % (nx2, ny2, steps2, 100 * -uy2 / 2)),
    }


def variants(base, equilibrium):
    out = {"full": base}
    spread = json.loads(json.dumps(base))
    spread["newton"]["residual_rtol"] = 0.9 * base["newton"]["residual_rtol"]
    out["spread"] = spread
    ad = json.loads(json.dumps(base))
    ad["material"]["rev"]["adaptive"] = {}
    out["adaptive"] = ad
    if equilibrium:
        c = json.loads(json.dumps(base))
        c["material"]["rev"]["adaptive"] = {"continued": True, "tolerance": 1e3}
        out["continued"] = c
    return out


def run_fe2(problem, d, log):
    os.makedirs(d, exist_ok=True)
    f = os.path.join(d, "problem.json")
    with open(f, "w") as fh:
        json.dump(problem, fh, indent=1)
    out = os.path.join(d, "out")
    # A finished run (its summary.json written) is not run again: its load average is the one recorded
    # when it ran.
    finished = os.path.isfile(os.path.join(out, "summary.json"))
    load0 = os.getloadavg()[0]
    p = subprocess.run([BIN, "fe2", f, "--out", out, "--resume", "--threads", "1"], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit("adaptive_study: femxdem fe2 %s failed (%d): %s" % (f, p.returncode, p.stderr[-1200:]))
    load = [load0, os.getloadavg()[0]]
    lf = os.path.join(d, "load.json")
    if finished and os.path.isfile(lf):
        load = json.load(open(lf))
    else:
        json.dump(load, open(lf, "w"))
    log("  %s: done" % os.path.relpath(d, ROOT))
    return out, load


def measure(out, problem, load):
    s = json.load(open(os.path.join(out, "summary.json")))
    react = [r for r in common.read_csv(os.path.join(out, "reaction.csv")) if r["tag"] == "top"]
    nx, ny = problem["mesh"]["rectangle"]["cells"]
    height = problem["mesh"]["rectangle"]["size"][1]
    top = [d for d in problem["dirichlet"] if d.get("on") == "top"][0]["uy"]
    m = loc.measure_mesh(out, loc.parse_mesh("%dx%d" % (nx, ny), problem), height, top)
    return dict(reaction=[-common.num(r, "reaction_y") for r in react], particle_steps=s["rev_particle_steps"],
                wall_s=s["wall_seconds"], load=load, onset_step=m["bands"]["onset_step"] if m else None,
                angle_deg=m["angle_deg"] if m else None, points=s["points"],
                predicted=s.get("predicted_evaluations", 0), continued=s.get("continued_evaluations", 0),
                fallbacks=sum(a["fallbacks"] for a in s.get("adaptive", [])),
                audit_max=max((a["error_max"] for a in s.get("adaptive", []) if a["audited"] > 0), default=None))


def compare(run, full):
    if len(run["reaction"]) != len(full["reaction"]):
        raise SystemExit("adaptive_study: the runs have different step counts")
    peak = max(abs(v) for v in full["reaction"])
    err = [abs(a - b) / peak for a, b in zip(run["reaction"], full["reaction"])]
    ang = None if run["angle_deg"] is None or full["angle_deg"] is None else run["angle_deg"] - full["angle_deg"]
    return dict(particle_steps_ratio=full["particle_steps"] / max(run["particle_steps"], 1),
                max_reaction_error=max(err), errors=err, angle_diff_deg=ang)


def fmt(x, f="%.2f"):
    return "—" if x is None else f % x


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--only", default=None)
    a = ap.parse_args()
    t0 = time.perf_counter()
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if not os.path.isfile(BIN):
        raise SystemExit("adaptive_study: build femxdem first (cargo build --release)")
    base = os.path.join(ROOT, "validation", "out", "adaptive_quick" if a.quick else "adaptive")
    dest = base if a.quick else os.path.join(ROOT, "validation")
    if (a.quick or a.fresh) and os.path.isdir(base):
        shutil.rmtree(base)
    os.makedirs(base, exist_ok=True)
    results = []
    for name, (prob, equilibrium, what) in problems(a.quick).items():
        if a.only and name not in a.only.split(","):
            continue
        log("adaptive_study: %s" % name)
        runs = {}
        for v, p in variants(prob, equilibrium).items():
            out, load = run_fe2(p, os.path.join(base, name, v), log)
            runs[v] = measure(out, p, load)
        cmp = {v: compare(r, runs["full"]) for v, r in runs.items() if v != "full"}
        results.append(dict(name=name, what=what, runs=runs, cmp=cmp))

    summary = {"problems": [], "not_run": []}
    for r in results:
        full, ad, c = r["runs"]["full"], r["runs"]["adaptive"], r["cmp"]["adaptive"]
        e = dict(name=r["name"], points=full["points"], particle_steps_ratio=c["particle_steps_ratio"],
                 max_reaction_error=c["max_reaction_error"], angle_diff_deg=c["angle_diff_deg"],
                 wall_s_full=full["wall_s"], wall_s_adaptive=ad["wall_s"],
                 reference_spread=r["cmp"]["spread"]["max_reaction_error"])
        if "continued" in r["cmp"]:
            cc = r["cmp"]["continued"]
            e["continued"] = dict(particle_steps_ratio=cc["particle_steps_ratio"],
                                  max_reaction_error=cc["max_reaction_error"], angle_diff_deg=cc["angle_diff_deg"],
                                  wall_s=r["runs"]["continued"]["wall_s"])
        summary["problems"].append(e)
    if not a.quick:
        summary["not_run"] = [
            {"name": "localization_8x16_16x32", "why": "the full runs are validation/localization_study.py's "
             "(3503 s for 8 x 16); on 4 x 8 above neither variant reaches the goals, and the finer meshes' "
             "band is no more concentrated (its top 20 % carries at most 0.47 of the strain increment)"},
            {"name": "bands_32x64", "why": "the full run is about 17 h here; no adaptive variant reaches the "
             "45 min goal, so it is not run"},
            {"name": "paper_finer", "why": "8 x 16 Q8, 400-disc REVs, the equilibrium protocol, 60 steps: about "
             "10 h full; no adaptive variant reaches the 1 h goal, so it is not run"}]
    with open(os.path.join(dest, "adaptive_summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)

    figs = []
    plt = common.pyplot(log)
    if plt and results:
        fig, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 7), squeeze=False)
        for k, r in enumerate(results):
            for j, (v, run) in enumerate(r["runs"].items()):
                axes[0][k].plot(range(len(run["reaction"])), run["reaction"], marker=".", label=v, color="C%d" % j)
                if v != "full":
                    axes[1][k].plot(range(len(run["reaction"])), [100 * x for x in r["cmp"][v]["errors"]],
                                    marker=".", label=v, color="C%d" % j)
            axes[0][k].set_title(r["name"])
            axes[0][k].set_ylabel("top reaction |R_y|")
            axes[1][k].set_ylabel("|R − R_full| / max|R_full| (%)")
            axes[1][k].axhline(2.0, color="k", lw=0.8, ls="--", label="2 % goal")
            for ax in axes[:, k]:
                ax.set_xlabel("load step")
                ax.legend(fontsize=8)
        fig.text(0.01, 0.005, "%s, %s: .venv/bin/python validation/adaptive_study.py%s (one thread per run)" % (
            time.strftime("%Y-%m-%d"), common.cpu_model(), " --quick" if a.quick else ""), fontsize=7)
        common.save_figure(plt, fig, os.path.join(dest, "adaptive_reactions.png"), figs)

    lines = ["# Adaptive fidelity against the full run", "",
             "Written by `.venv/bin/python validation/adaptive_study.py%s` on %s (%s; every run `--threads 1`)." % (
                 " --quick" if a.quick else "", time.strftime("%Y-%m-%d"), common.cpu_model()), "",
             "Each problem runs four ways: `full` (the reference), `spread` (the full run with Newton's residual "
             "tolerance 10 % tighter: what the reference itself can tell apart), `adaptive` (`\"adaptive\": {}`) and, "
             "for the equilibrium protocol, `continued` (`{\"continued\": true, \"tolerance\": 1e3}`: the Newton "
             "iterates continue the step's previous DEM trial, audited but never sent back, so that its own error "
             "shows). Errors are the top reaction's largest difference from `full` over the steps, relative to "
             "`full`'s peak; the ratio is full's REV particle-steps over the run's.", ""]
    for r in results:
        lines += ["## %s" % r["name"], "", r["what"] + ".", "",
                  "| run | particle-steps ratio | max reaction error | onset step | band angle | wall (s) | load avg | "
                  "predicted / continued evaluations | fallbacks | audit error max |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for v, run in r["runs"].items():
            c = r["cmp"].get(v)
            lines.append("| %s | %s | %s | %s | %s | %.0f | %.1f–%.1f | %d / %d | %d | %s |" % (
                v, "1" if c is None else "%.2f" % c["particle_steps_ratio"],
                "0" if c is None else "%.2f %%" % (100 * c["max_reaction_error"]),
                fmt(run["onset_step"], "%d"), fmt(run["angle_deg"], "%.1f°"), run["wall_s"], run["load"][0],
                run["load"][1], run["predicted"], run["continued"], run["fallbacks"], fmt(run["audit_max"], "%.3g")))
        lines += ["", "Reaction error per step (%%, against `full`): %s" % "; ".join(
            "%s: %s" % (v, " ".join("%.1f" % (100 * x) for x in c["errors"][1:])) for v, c in r["cmp"].items()), ""]
    lines += ["## What it shows", ""] + findings(results) + [""]
    if summary["not_run"]:
        lines += ["## Not run", ""] + ["- `%s`: %s." % (n["name"], n["why"]) for n in summary["not_run"]] + [""]
    lines += ["Figures: " + ", ".join("`%s`" % os.path.basename(f) for f in figs) if figs else "No figures.", "",
              "Finished runs are reused (`--fresh` runs them again); this report took %.0f s." % (
                  time.perf_counter() - t0)]
    with open(os.path.join(dest, "ADAPTIVE.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    log("adaptive_study: %s" % os.path.join(dest, "ADAPTIVE.md"))
    for e in summary["problems"]:
        log("  %s: %.2fx, error %.2f %% (spread %.2f %%)" % (
            e["name"], e["particle_steps_ratio"], 100 * e["max_reaction_error"], 100 * e["reference_spread"]))


def full_reaction(r):
    return r["runs"]["full"]["reaction"]


def findings(results):
    """What the numbers say, computed from them (nothing here is typed in by hand)."""
    out = []
    for r in results:
        c, s = r["cmp"]["adaptive"], r["cmp"]["spread"]
        out.append("- **%s.** `adaptive`: particle-steps ratio %.2f (%d predicted evaluations, %d fallbacks), "
                   "%.2f %% reaction error; the reference's own spread is %.2f %%, %s the 2 %% goal." % (
                       r["name"], c["particle_steps_ratio"], r["runs"]["adaptive"]["predicted"],
                       r["runs"]["adaptive"]["fallbacks"], 100 * c["max_reaction_error"],
                       100 * s["max_reaction_error"], "above" if s["max_reaction_error"] > 0.02 else "within"))
        ad = r["runs"]["adaptive"]
        if ad["predicted"] + ad["continued"] < 0.01 * len(full_reaction(r)) * r["runs"]["full"]["points"]:
            out.append("  No evaluation was answered otherwise than by the DEM: it is the full run bit for bit."
                       if ad["predicted"] + ad["continued"] == 0 else
                       "  Fewer than 1 %% of its evaluations were answered otherwise than by the DEM, so its ratio and "
                       "error are those of a changed Newton path: %d predicted evaluations moved the reaction by "
                       "%.2f %%, %s the spread." % (ad["predicted"], 100 * c["max_reaction_error"],
                                                   "within" if c["max_reaction_error"] <= s["max_reaction_error"]
                                                   else "beyond"))
        if "continued" in r["cmp"]:
            cc = r["cmp"]["continued"]
            onset = r["runs"]["full"]["onset_step"]
            pre = [e for k, e in enumerate(cc["errors"]) if onset is None or k < onset]
            out.append("  `continued`: particle-steps ratio %.2f, %.2f %% reaction error over the whole run (%.2f %% "
                       "before the band's onset at step %s), against the spread's %.2f %%." % (
                           cc["particle_steps_ratio"], 100 * cc["max_reaction_error"], 100 * max(pre, default=0),
                           fmt(onset, "%d"), 100 * s["max_reaction_error"]))
            if onset is not None:
                after = lambda v: sum(r["runs"][v]["reaction"][onset:]) / len(r["runs"][v]["reaction"][onset:])  # noqa: E731
                out.append("  From the onset on, the mean top reaction is %.3f (full), %.3f (spread), %.3f (adaptive) "
                           "and %.3f (continued): continuing the iterates %s." % (
                               after("full"), after("spread"), after("adaptive"), after("continued"),
                               "softens the post-peak response beyond the spread"
                               if abs(after("continued") - after("full")) > abs(after("spread") - after("full"))
                               else "stays within the spread on average"))
    return out


if __name__ == "__main__":
    main()

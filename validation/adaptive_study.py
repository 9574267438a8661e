#!/usr/bin/env python3
"""Adaptive fidelity against the full run, with the full run's own spread as the yardstick.

    .venv/bin/python validation/adaptive_study.py [--quick] [--fresh] [--only NAME,...]

Writes validation/ADAPTIVE.md, validation/adaptive_summary.json and validation/adaptive_reactions.png;
with --quick (each problem on 2 x 4 elements, a few steps: a check of the pipeline) everything goes to
validation/out/adaptive_quick/ instead, always run afresh.

For each problem, every run one `femxdem fe2 ... --threads 1` (`paper_finer`: 2 threads) into
validation/out/adaptive/<problem>/<run>/ (resumed where it stopped; --fresh deletes the folders first):
- `full`: every REV point runs the DEM at every Newton iterate (the reference);
- `spread`: the full run again with Newton's residual_rtol 10 % tighter (0.9 x). Both stop inside the
  same tolerance, so their difference is what the reference itself can say: an adaptive run that
  differs from `full` by less than `spread` does is as good as the reference can tell;
- `tight` (the equilibrium protocol only): Newton's residual_rtol at 0.3 of the problem's, its increment
  test (increment_rtol) a hundred times tighter, an absolute floor residual_atol = 3e-2 (Newton stalls on
  the REVs' equilibrium noise near 1e-2, which a cut-back step's relative tolerance would ask to beat), up
  to 40 iterations: how far the problem's own Newton tolerance leaves the reaction and the band from a
  better converged solution;
- `adaptive`: `"adaptive": {}` (the defaults: the elastic prediction, audited);
- `continued` (the equilibrium protocol only): `"adaptive": {"continued": true, "tolerance": 1e3}`, the
  Newton iterates continuing the step's previous DEM trial, audited but never sent back to the full DEM,
  so that its own error is measured.

Measured for each run against `full`: the REV particle-steps ratio (full / run), the largest reaction
error over the steps relative to the full run's peak |reaction|, the band's onset step and angle
(`femxdem bands`, as validation/localization_study.py measures them), the wall time (one thread, or two for
`paper_finer`, the paper's finer setting — 8 x 16 Q8, 400-disc REVs, 60 steps —, which runs only `full` and
`adaptive`; with the load average of the machine at the start and end).

Where the particle-steps go: validation/cost_replay.py replays the equilibrium-protocol full runs (this
study's, and validation/localization_study.py's 8 x 16 run when it has finished) point by point and
splits their particle-steps by what each evaluation was (unsettled, gas, unloading, elastic candidates),
with the ratio an oracle answering a class for free would give.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
import cost_replay  # noqa: E402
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


# The paper's finer setting: its runs are the goal's (wall time on both cores), and its full run alone
# takes most of an hour, so it runs `full` and `adaptive` only, each on 2 threads.
PAPER_FINER = dict(variants=("full", "adaptive"), threads=2)
OPTIONS = {"paper_finer": PAPER_FINER}


def paper_finer():
    """The paper's finer setting on the band study's problem: examples/fe2_localization.json on 8 x 16 Q8
    elements with 400-disc REVs (all copies of one packing, as the mesh study's 100-disc ones), its first 60
    load steps (6 % axial strain), the equilibrium protocol."""
    p, uy = shortened("fe2_localization.json", 8, 16, 60)
    p["material"]["rev"]["sample"]["n"] = 400
    what = ("examples/fe2_localization.json on 8 x 16 Q8 elements (512 Gauss points) with 400-disc REVs, 60 steps "
            "to %.1f %% axial strain, the equilibrium protocol: the paper's finer setting on the band study's "
            "problem, Newton on the contact-stiffness tangent and det Q from the condensed one (det Q from the "
            "paper's perturbation tangent, four more runs per point and step relaxed to 1e-4, is part of why "
            "examples/fe2_biaxial.json at this size took about ten hours: validation/PERFORMANCE.md); `full` and "
            "`adaptive` only, each on 2 threads (the goal is its wall time on both cores)"
            % (100 * -uy / 2))
    return p, what


def problems(quick):
    """name -> (problem dict, whether its protocol is the equilibrium one, what it is)."""
    nx, ny, steps = (2, 4, 8) if quick else (4, 8, 40)
    yade, uy = shortened("fe2_biaxial_yade.json", nx, ny, steps)
    yade["material"]["rev"]["weak_zones"] = [{"region": {"disc": {"center": [0.6, 1.2], "radius": 0.2}}, "mu": 0.3}]
    nx2, ny2, steps2 = (2, 4, 6) if quick else (4, 8, 24)
    locp, uy2 = shortened("fe2_localization.json", nx2, ny2, steps2)
    out = {
        "fe2_biaxial_yade": (yade, False, "examples/fe2_biaxial_yade.json on %d x %d Q8 elements, %d steps to %.1f %% "
                             "axial strain, a weak zone (mu = 0.3, radius 0.2) at (0.6, 1.2): 400-disc REVs, fixed "
                             "steps, the contact-stiffness tangent" % (nx, ny, steps, 100 * -uy / 2)),
        "localization_%dx%d" % (nx2, ny2): (locp, True, "examples/fe2_localization.json on %d x %d Q8 elements, %d "
                                            "steps to %.1f %% axial strain: 100-disc REVs, the equilibrium protocol, "
                                            "the band study's problem" % (nx2, ny2, steps2, 100 * -uy2 / 2)),
    }
    if not quick:
        pf, what = paper_finer()
        out["paper_finer"] = (pf, True, what)
    return out


def variants(base, equilibrium, only=None):
    """The runs of a problem (`only`: those named, in this order)."""
    out = all_variants(base, equilibrium)
    return out if only is None else {v: out[v] for v in only}


def all_variants(base, equilibrium):
    out = {"full": base}
    spread = json.loads(json.dumps(base))
    spread["newton"]["residual_rtol"] = 0.9 * base["newton"]["residual_rtol"]
    out["spread"] = spread
    if equilibrium:
        # Newton to 0.3 of the problem's relative residual tolerance, the increment test all but off, and
        # an absolute floor of 3e-2, above the residuals near 1e-2 where the REVs' equilibrium noise
        # stalls Newton (a cut-back step's tolerance would fall below it): what the problem's own
        # tolerance costs in accuracy.
        tight = json.loads(json.dumps(base))
        tight["newton"].update(residual_rtol=0.3 * base["newton"]["residual_rtol"], residual_atol=3e-2,
                               increment_rtol=0.01 * base["newton"]["increment_rtol"],
                               max_iterations=max(40, base["newton"]["max_iterations"]))
        out["tight"] = tight
    ad = json.loads(json.dumps(base))
    ad["material"]["rev"]["adaptive"] = {}
    out["adaptive"] = ad
    if equilibrium:
        c = json.loads(json.dumps(base))
        c["material"]["rev"]["adaptive"] = {"continued": True, "tolerance": 1e3}
        out["continued"] = c
    return out


def bands_32x64_cost(d):
    """The 32 x 64 mesh's full cost, from the band study's 16 x 32 run (a quarter of its points), and what the
    45 min goal asks of an adaptive run, in words."""
    f = os.path.join(d, "reaction.csv")
    if not os.path.isfile(os.path.join(d, "summary.json")):
        return "the full run is about 17 h here (an estimate), so the 45 min goal asks about 23× of an adaptive run"
    wall = 4 * sum(common.num(r, "wall_s") for r in common.read_csv(f) if r["tag"] == "top")
    return ("the full run is about %.0f h here (four times the band study's 16 x 32 run, at 2 threads), so the 45 min "
            "goal asks about %.0f× of an adaptive run" % (wall / 3600, wall / 2700))


def paper_finer_cost(d, measured):
    """What the band study's 8 x 16 run with 400-disc REVs (the paper's finer setting with a weak zone, 80
    steps) cost and what the 1 h goal asks of an adaptive run against the ratios `measured` on the
    localization problem, in words; None when that run has not finished."""
    f = os.path.join(d, "summary.json")
    if not os.path.isfile(f):
        return None
    s = json.load(open(f))
    steps = len(s["newton_iterations"])
    # The seconds of its steps over every chunk it ran in (reaction.csv's wall_s, one per step).
    wall = sum(common.num(r, "wall_s") for r in common.read_csv(os.path.join(d, "reaction.csv")) if r["tag"] == "top")
    return ("the band study's run of that setting (its problem with 400-disc REVs, %d steps) took %.0f s at 2 threads, "
            "other jobs sharing the machine at times (%.0f s per step; %d of its last chunk's %d evaluations "
            "unsettled), so 60 steps full take about %.1f h at 2 threads" % (
                steps, wall, wall / steps, s["unsettled_evaluations"], s["evaluations"], 60 * wall / steps / 3600)) + (
        "; the 1 h goal asks %.2f× of an adaptive run, against %s measured on the localization problem" % (
            60 * wall / steps / 3600, ", ".join(
                "%.2f× (adaptive%s)" % (e["particle_steps_ratio"], ", %s" % e["name"]) + (
                    ", %.2f× (continued, %.1f %% reaction error)" % (
                        e["continued"]["particle_steps_ratio"], 100 * e["continued"]["max_reaction_error"])
                    if "continued" in e else "") for e in measured) or "nothing")
        if 60 * wall / steps > 3600 else "; the full run already meets the 1 h goal")


class RunFailed(Exception):
    """A femxdem fe2 run that ended with a runtime failure: its stderr's last line."""


def failure_of(message):
    """The load step a failed run stopped at and the residuals of its last Newton solve, from femxdem's
    message "load step K of M failed ... cut to x (c of the nominal ...) ... (residuals r1, r2, ...; asked
    for t)": {step, steps, cut, residual_min, residual_max, asked}, None where the message lacks one."""
    m = re.search(r"load step (\d+) of (\d+) failed", message)
    r = re.search(r"residuals ([0-9eE.,+\- ]+); asked for ([0-9eE.+\-]+)", message)
    res = [float(x) for x in r.group(1).split(",") if x.strip()] if r else []
    c = re.search(r"\(([0-9.eE+\-]+) of the nominal", message)
    return dict(step=int(m.group(1)) if m else None, steps=int(m.group(2)) if m else None,
                cut=float(c.group(1)) if c else None,
                residual_min=min(res) if res else None, residual_max=max(res) if res else None,
                asked=float(r.group(2)) if r else None)


def run_fe2(problem, d, log, threads=1):
    os.makedirs(d, exist_ok=True)
    f = os.path.join(d, "problem.json")
    with open(f, "w") as fh:
        json.dump(problem, fh, indent=1)
    out = os.path.join(d, "out")
    # A finished run (its summary.json written) is not run again: its load average is the one recorded
    # when it ran.
    finished = os.path.isfile(os.path.join(out, "summary.json"))
    # A run that failed on this very problem fails again (the runs are deterministic): its recorded
    # failure stands until --fresh, as a finished run's results do.
    ff = os.path.join(d, "failed.json")
    if os.path.isfile(ff):
        rec = json.load(open(ff))
        if rec.get("problem") == problem:
            raise RunFailed(rec["message"])
        os.remove(ff)
    load0 = os.getloadavg()[0]
    p = subprocess.run([BIN, "fe2", f, "--out", out, "--resume", "--threads", str(threads)], capture_output=True,
                       text=True)
    if p.returncode == 1:
        message = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "exit code 1"
        with open(ff, "w") as fh:
            json.dump({"problem": problem, "message": message}, fh, indent=1)
        raise RunFailed(message)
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
    # A run resumed in chunks: its steps' seconds over every chunk (reaction.csv's wall_s, one per step).
    wall = s["wall_seconds"] if s.get("resumed_at_step") is None else sum(common.num(r, "wall_s") for r in react)
    return dict(reaction=[-common.num(r, "reaction_y") for r in react], particle_steps=s["rev_particle_steps"],
                wall_s=wall, load=load, onset_step=m["bands"]["onset_step"] if m else None,
                angle_deg=m["angle_deg"] if m else None, points=s["points"],
                predicted=s.get("predicted_evaluations", 0), continued=s.get("continued_evaluations", 0),
                fallbacks=sum(a["fallbacks"] for a in s.get("adaptive", [])),
                audit_max=max((a["error_max"] for a in s.get("adaptive", []) if a["audited"] > 0), default=None),
                refused=s.get("refused"), zigzag_median=m["zigzag_median"] if m else None,
                zigzag_max=m["zigzag_max"] if m else None, newton_single=m["newton_single"] if m else None,
                steps=len(s["newton_iterations"]),
                dir=out)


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
        runs, failed = {}, {}
        opt = OPTIONS.get(name, {})
        for v, p in variants(prob, equilibrium, opt.get("variants")).items():
            try:
                out, load = run_fe2(p, os.path.join(base, name, v), log, opt.get("threads", 1))
            except RunFailed as e:
                # Only `tight` may fail: that Newton cannot converge there is its finding.
                if v != "tight":
                    raise SystemExit("adaptive_study: %s/%s failed: %s" % (name, v, e))
                failed[v] = failure_of(str(e))
                log("  %s/%s: failed at load step %s" % (name, v, failed[v]["step"]))
                continue
            runs[v] = measure(out, p, load)
        cmp = {v: compare(r, runs["full"]) for v, r in runs.items() if v != "full"}
        results.append(dict(name=name, what=what, runs=runs, cmp=cmp, equilibrium=equilibrium, failed=failed))

    # Where the equilibrium protocol's particle-steps go: this study's full runs and the band study's 8 x 16.
    costs = []
    band = os.path.join(ROOT, "validation", "out", "localization", "mesh_8x16")
    for r in results:
        if r["equilibrium"]:
            costs.append(("%s full" % r["name"], os.path.join(base, r["name"], "full", "out")))
    if not a.quick and os.path.isfile(os.path.join(band, "summary.json")):
        costs.append(("localization_study 8x16", band))
    splits = []
    for label, d in costs:
        log("adaptive_study: cost split of %s" % label)
        c = cost_replay.measure(d, log=lambda s: None)
        splits.append(dict(name=label, **{k: v for k, v in c.items() if k not in ("key", "run", "format")}))

    summary = {"problems": [], "not_run": [], "cost_split": [
        {k: v for k, v in c.items() if k != "per_step"} for c in splits]}
    for r in results:
        full, ad, c = r["runs"]["full"], r["runs"]["adaptive"], r["cmp"]["adaptive"]
        e = dict(name=r["name"], points=full["points"], particle_steps_ratio=c["particle_steps_ratio"],
                 max_reaction_error=c["max_reaction_error"], angle_diff_deg=c["angle_diff_deg"],
                 wall_s_full=full["wall_s"], wall_s_adaptive=ad["wall_s"],
                 reference_spread=r["cmp"]["spread"]["max_reaction_error"] if "spread" in r["cmp"] else None,
                 threads=OPTIONS.get(r["name"], {}).get("threads", 1))
        if "tight" in r["failed"]:
            e["tight"] = dict(failed=r["failed"]["tight"])
        if "tight" in r["cmp"]:
            t = r["cmp"]["tight"]
            e["tight"] = dict(max_reaction_error=t["max_reaction_error"], angle_diff_deg=t["angle_diff_deg"],
                              onset_step=r["runs"]["tight"]["onset_step"], wall_s=r["runs"]["tight"]["wall_s"],
                              particle_steps_ratio=t["particle_steps_ratio"])
        if "continued" in r["cmp"]:
            cc = r["cmp"]["continued"]
            e["continued"] = dict(particle_steps_ratio=cc["particle_steps_ratio"],
                                  max_reaction_error=cc["max_reaction_error"], angle_diff_deg=cc["angle_diff_deg"],
                                  wall_s=r["runs"]["continued"]["wall_s"])
        summary["problems"].append(e)
    if not a.quick:
        band_split = next((c for c in splits if c["name"] == "localization_study 8x16"), None)
        summary["not_run"] = [
            {"name": "localization_8x16_16x32", "why": "the full runs are validation/localization_study.py's "
             "(3503 s for 8 x 16); on 4 x 8 above neither variant reaches the goals, and the finer meshes' "
             "band is no more concentrated (its top 20 % carries at most 0.47 of the strain increment)" + (
                 "; on 8 x 16 an oracle answering every elastic candidate for free would give %.2f× (the cost "
                 "split above)" % band_split["classes"]["elastic"]["oracle_ratio"] if band_split else "")},
            {"name": "bands_32x64", "why": bands_32x64_cost(os.path.join(ROOT, "validation", "out", "localization",
                                                                     "mesh_16x32")) + (
                ", where an oracle answering every elastic candidate of the 8 x 16 run for free gives %.2f×"
                % band_split["classes"]["elastic"]["oracle_ratio"] if band_split else "") + "; not run"},
            ] + ([] if any(r["name"] == "paper_finer" for r in results) else [
            {"name": "paper_finer", "why": "8 x 16 Q8, 400-disc REVs, the equilibrium protocol, 60 steps: " + (
                paper_finer_cost(os.path.join(ROOT, "validation", "out", "localization", "mesh_8x16_n400"),
                                 [e for e in summary["problems"] if e["name"].startswith("localization")])
                or "not measured for this problem") + "; not run (`--only paper_finer` runs it)"}])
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
        fig.text(0.01, 0.005, "%s, %s: .venv/bin/python validation/adaptive_study.py%s (one thread per run, paper_finer two)" % (
            time.strftime("%Y-%m-%d"), common.cpu_model(), " --quick" if a.quick else ""), fontsize=7)
        common.save_figure(plt, fig, os.path.join(dest, "adaptive_reactions.png"), figs)
    if plt and splits:
        fig, axes = plt.subplots(1, len(splits), figsize=(5.5 * len(splits), 3.8), squeeze=False)
        for ax, c in zip(axes[0], splits):
            ps = c["per_step"]
            k = range(1, len(ps["particle_steps"]) + 1)
            ax.plot(k, ps["particle_steps"], color="k", marker=".", label="all evaluations")
            ax.plot(k, ps["unsettled"], color="C3", marker=".", label="unsettled (ran to max_steps)")
            ax.plot(k, ps["elastic"], color="C0", marker=".", label="elastic candidates (q/p falls, settled)")
            ax.set_title("%s (%d points)" % (c["name"], c["points"]), fontsize=9)
            ax.set_xlabel("load step")
            ax.set_ylabel("particle-steps of the converged evaluations")
            ax.legend(fontsize=7)
        fig.text(0.01, 0.005, "%s, %s: .venv/bin/python validation/adaptive_study.py%s (validation/cost_replay.py)" % (
            time.strftime("%Y-%m-%d"), common.cpu_model(), " --quick" if a.quick else ""), fontsize=7)
        common.save_figure(plt, fig, os.path.join(dest, "adaptive_cost_split.png"), figs)

    lines = ["# Adaptive fidelity against the full run", "",
             "Written by `.venv/bin/python validation/adaptive_study.py%s` on %s (%s; every run `--threads 1`, `paper_finer`'s `--threads 2`)." % (
                 " --quick" if a.quick else "", time.strftime("%Y-%m-%d"), common.cpu_model()), "",
             "Each problem runs these ways: `full` (the reference), `spread` (the full run with Newton's residual "
             "tolerance 10 % tighter: what the reference itself can tell apart), `adaptive` (`\"adaptive\": {}`) and, "
             "for the equilibrium protocol, `tight` (Newton's relative residual tolerance at 0.3 of the problem's, its "
             "increment test a hundred times tighter, an absolute floor of 3e-2 above the residuals near 1e-2 where "
             "the REVs' equilibrium noise stalls Newton, up to 40 iterations: how far the problem's own tolerance is "
             "from a better converged solution) and `continued` (`{\"continued\": true, \"tolerance\": 1e3}`: the Newton "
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
        built = common.builds_text({v: run["dir"] for v, run in r["runs"].items()})
        lines += [built, ""] if built else []
    if splits:
        lines += cost_section(splits)
    lines += ["## What it shows", ""] + findings(results) + cost_findings(splits) + [""]
    if summary["not_run"]:
        lines += ["## Not run", ""] + ["- `%s`: %s." % (n["name"], n["why"]) for n in summary["not_run"]] + [""]
    lines += ["Figures: " + ", ".join("`%s`" % os.path.basename(f) for f in figs) if figs else "No figures.", "",
              "Finished runs are reused (`--fresh` runs them again); this report took %.0f s." % (
                  time.perf_counter() - t0)]
    with open(os.path.join(dest, "ADAPTIVE.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    log("adaptive_study: %s" % os.path.join(dest, "ADAPTIVE.md"))
    for e in summary["problems"]:
        log("  %s: %.2fx, error %.2f %% (spread %s)" % (
            e["name"], e["particle_steps_ratio"], 100 * e["max_reaction_error"],
            fmt(None if e["reference_spread"] is None else 100 * e["reference_spread"], "%.2f %%")))


CLASSES = [("settled", "settled within `max_steps`"), ("unsettled", "unsettled (ran to `max_steps`)"),
           ("gas", "gas (p = 0: no contact network)"), ("unloading", "unloading (q/p falls over the step)"),
           ("elastic", "elastic candidates (unloading and settled)"), ("loading", "loading (q/p does not fall)")]


def cost_section(splits):
    """The table of where the particle-steps go (validation/cost_replay.py)."""
    out = ["## Where the particle-steps go", "",
           "`validation/cost_replay.py` replays every Gauss point of a finished full run along its committed "
           "path (one evaluation per step at the converged F, from the committed state, each answer the run's P "
           "bit for bit) and records each evaluation's DEM steps. The oracle ratio is the particle-steps ratio of "
           "an oracle that answered every evaluation of the class for free: the most a predictor of that class "
           "could give. Newton's other iterates of a step evaluate the same committed states at nearby F.", ""]
    for c in splits:
        out += ["**%s**: %d points × %d steps, %d discs; %.0f DEM steps per evaluation on average, %.1f %% of them "
                "driving F at the inertial number, the rest relaxing (replay %.0f s)." % (
                    c["name"], c["points"], c["steps"], c["discs"], c["mean_steps"], 100 * c["drive_share"],
                    c["replay_s"]), "",
                "| evaluations | share of evaluations | share of particle-steps | DEM steps each | oracle ratio |",
                "|---|---|---|---|---|"]
        for k, what in CLASSES:
            e = c["classes"][k]
            out.append("| %s | %.1f %% | %.1f %% | %s | %s |" % (
                what, 100 * e["evaluations"], 100 * e["particle_steps"], fmt(e["mean_steps"], "%.0f"),
                fmt(e["oracle_ratio"], "%.2f×")))
        out.append("")
    return out


def cost_findings(splits):
    """What the cost split says, computed from it."""
    out = []
    for c in splits:
        cl = c["classes"]
        el = cl["elastic"]["oracle_ratio"] or float("inf")
        out.append("- **Where %s's particle-steps go.** %.1f %% of its evaluations ran to `max_steps` unsettled and "
                   "took %.1f %% of the particle-steps (%s steps each against %s for a settled one; the gas "
                   "evaluations, p = 0, %.1f %%). The elastic candidates (q/p falls and the REV settles: the band's "
                   "softening points among them) are %.1f %% of the evaluations and take %.1f %% of the "
                   "particle-steps: an oracle answering all of them for free gives %.2f×, one answering every "
                   "unloading evaluation %.2f× and one answering every unsettled one %.2f×; %s" % (
                       c["name"], 100 * cl["unsettled"]["evaluations"], 100 * cl["unsettled"]["particle_steps"],
                       fmt(cl["unsettled"]["mean_steps"], "%.0f"), fmt(cl["settled"]["mean_steps"], "%.0f"),
                       100 * cl["gas"]["particle_steps"], 100 * cl["elastic"]["evaluations"],
                       100 * cl["elastic"]["particle_steps"], el, cl["unloading"]["oracle_ratio"] or float("inf"),
                       cl["unsettled"]["oracle_ratio"] or float("inf"),
                       "no elastic predictor can reach the 5× goal on this run." if el < 5 else
                       "an elastic predictor could reach the 5× goal."))
    return out


def full_reaction(r):
    return r["runs"]["full"]["reaction"]


# summary.json's `refused` counts: why an adaptive point ran the DEM instead of its prediction.
REFUSALS = [("sliding", "had a contact reach its Coulomb limit"), ("contact_change", "had a contact open or form"),
            ("skin", "moved beyond the neighbour list's skin"),
            ("unrelaxed", "started from a state too far from equilibrium to condense")]


def findings(results):
    """What the numbers say, computed from them (nothing here is typed in by hand)."""
    out = []
    for r in results:
        c = r["cmp"]["adaptive"]
        s = r["cmp"].get("spread", {"max_reaction_error": float("nan")})
        wall = r["runs"]["full"]["wall_s"], r["runs"]["adaptive"]["wall_s"]
        out.append("- **%s.** `adaptive`: particle-steps ratio %.2f (%d predicted evaluations, %d fallbacks), "
                   "%.2f %% reaction error, %.0f s against full's %.0f s (load averages %.1f–%.1f and %.1f–%.1f); %s" % (
                       r["name"], c["particle_steps_ratio"], r["runs"]["adaptive"]["predicted"],
                       r["runs"]["adaptive"]["fallbacks"], 100 * c["max_reaction_error"], wall[1], wall[0],
                       *r["runs"]["adaptive"]["load"], *r["runs"]["full"]["load"],
                       "the reference's own spread is %.2f %%, %s the 2 %% goal." % (
                           100 * s["max_reaction_error"], "above" if s["max_reaction_error"] > 0.02 else "within")
                       if "spread" in r["cmp"] else "its spread was not run."))
        ad = r["runs"]["adaptive"]
        if ad["predicted"] + ad["continued"] < 0.01 * len(full_reaction(r)) * r["runs"]["full"]["points"]:
            out.append("  No evaluation was answered otherwise than by the DEM: it is the full run bit for bit."
                       if ad["predicted"] + ad["continued"] == 0 else
                       "  Fewer than 1 %% of its evaluations were answered otherwise than by the DEM, so its ratio and "
                       "error are those of a changed Newton path: %d predicted evaluations moved the reaction by "
                       "%.2f %%%s." % (ad["predicted"], 100 * c["max_reaction_error"],
                                       "" if "spread" not in r["cmp"] else ", within the spread"
                                       if c["max_reaction_error"] <= s["max_reaction_error"] else ", beyond the spread"))
        ref = ad.get("refused")
        if ref and sum(ref.values()):
            out.append("  Of its %d refused predictions, %s." % (sum(ref.values()), ", ".join(
                "%d (%.0f %%) %s" % (ref[k], 100 * ref[k] / sum(ref.values()), what) for k, what in REFUSALS if ref.get(k))))
        fu = r["runs"]["full"]
        if fu["zigzag_median"] is not None and fu["newton_single"] is not None:
            # localization_study.measure_mesh's measures of the full run.
            out.append("  The full run's top reaction zigzags from step to step by %.1f %% (median) and up to %.1f %% "
                       "(|R_k − (R_k−1 + R_k+1)/2| / |R_k|); its Newton accepted %d of its steps 2–%d after one "
                       "iteration%s." % (100 * fu["zigzag_median"], 100 * fu["zigzag_max"], fu["newton_single"],
                                         fu["steps"], " (the problem's tolerance is relative to a first residual that "
                                         "the prescribed increment dominates)" if fu["newton_single"] else ""))
        if r["name"] == "paper_finer":
            out.append("  The goal of this setting in at most 1 h (3600 s) on both cores: %.0f s full, %.0f s adaptive "
                       "(%s)." % (wall[0], wall[1], "both meet it" if max(wall) <= 3600 else
                                  "adaptive meets it" if wall[1] <= 3600 else "not met"))
        if "tight" in r["failed"]:
            x = r["failed"]["tight"]
            out.append("  `tight` (Newton to 0.3 of the problem's relative residual tolerance, an absolute floor of "
                       "%s) fails at load step %s of %s: cut back to %s of the nominal increment, its last Newton "
                       "solve's residuals stay between %s and %s. The REVs' answers are noisy at that level there, "
                       "so the problem's tolerance (1e-2 of the first residual, or up to 10 times that through the "
                       "increment test) is near what these REVs allow." % (
                           fmt(x["asked"], "%.0e"), fmt(x["step"], "%d"), fmt(x["steps"], "%d"),
                           fmt(x["cut"], "%.2g"), fmt(x["residual_min"], "%.2e"), fmt(x["residual_max"], "%.2e")))
        if "tight" in r["cmp"]:
            t, tr, fr = r["cmp"]["tight"], r["runs"]["tight"], r["runs"]["full"]
            out.append("  `tight` (Newton to 0.3 of the problem's residual tolerance): the problem's own tolerance "
                       "leaves the reaction up to %.2f %% (%.2f %% on average) from it; its onset is step %s against "
                       "%s and its band %s; it costs %.2f× the particle-steps." % (
                           100 * t["max_reaction_error"], 100 * sum(t["errors"]) / len(t["errors"]),
                           fmt(tr["onset_step"], "%d"), fmt(fr["onset_step"], "%d"),
                           "—" if t["angle_diff_deg"] is None else "%.1f° from full's" % t["angle_diff_deg"],
                           1 / t["particle_steps_ratio"]))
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

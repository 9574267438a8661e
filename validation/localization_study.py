#!/usr/bin/env python3
"""Shear bands in FE²: the band of examples/fe2_localization.json measured on refined meshes, against
the classical angles of the same REV's drained biaxial test and Rice's prediction from det Q.

    .venv/bin/python validation/localization_study.py [--quick] [--meshes 8x16,16x32,32x64]
                                                      [--max-steps K] [--seeds 10] [--report-only] [--bin FEMXDEM]

Writes validation/LOCALIZATION.md, its figures (validation/localization_*.png) and
validation/localization_summary.json; with --quick (a 2 x 4 Q8 mesh to 3 % axial strain and three
REV seeds, a check of the pipeline) everything goes to validation/out/localization_quick/ instead.

- Meshes: NXxNY (structured Q8), NXxNY@N (the same with N-disc REVs: 8x16@400 shows whether the angle
  depends on the REV's size), NXxNY:rR (the weak zone's radius R: 8x16:r0.1 shows whether the width
  follows the imperfection) or gmsh (examples/meshes/fe2_localization_unstructured.msh, 510 Q8, 2040 Gauss
  points); each is a `femxdem fe2` run into validation/out/localization/mesh_<label>, resumed where it
  stopped (`--resume`); `--max-steps K` runs at most K more load steps of each and reports what is
  done so far, so that the finest mesh runs in chunks. `femxdem bands` measures each run: the onset
  (the first localized step) and the band: the strongest band of each step from the onset on, its
  most frequent orientation, and the medians over those steps of its angle, width (in length and
  in elements) and centre, over the band's life (the steps where that band carries at least half the
  largest share it reaches: the weak fits of a field that has spread out again are not the band).
  `--report-only` runs nothing and reports each mesh as its folder holds it
  (a run still going is reported as in progress, with the seconds of its steps so far). `--bin` runs
  another femxdem than target/release/femxdem: a copy of the build that began a run of many hours, so that
  its chunks stay one build's while the code changes (run.json's `builds` records which built them, and
  the report says so).
- Classical angles: the same REV (size, law, preparation) in the drained biaxial test at sigma0
  (examples/biaxial_drained_400.json with its sample size), one run per seed: the peak mobilised
  friction angle phi = max asin((s1 - s3)/(s1 + s3)) and the peak dilatancy angle
  psi = max asin(-d(eps_v)/d(gamma)) (compression positive, eps_v = eps1 + eps3, gamma = eps1 - eps3,
  logarithmic strains), with their standard errors; Mohr-Coulomb 45 + phi/2, Roscoe 45 + psi/2 and
  Arthur 45 + (phi + psi)/4, as band angles from the x axis (the minor principal stress direction).
- Rice: theta* of det Q (the run's det Q tangent; with --rice-tangents also others, each from the first
  mesh's run again to its onset with that `detq_tangent`) at the band's Gauss points at the onset, as a band
  angle (the band's line is perpendicular to the critical normal: the median over the points that
  lost ellipticity, det Q below zero by more than round-off, 1e-6 of the points' median |det Q|). The
  summary's `rice` gives it per tangent on the first mesh only when most of the band's points lost
  ellipticity (`rice_lost_share`); a loss at a minority is a sign pattern, reported in the text with the
  smallest det Q and det Q along the band (localization_rice_detq.png).
"""
import argparse
import functools
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
PROBLEM = os.path.join(ROOT, "examples", "fe2_localization.json")
GMSH = os.path.join(ROOT, "examples", "meshes", "fe2_localization_unstructured.msh")
SCENE = os.path.join(ROOT, "examples", "biaxial_drained_400.json")
THRESHOLD = 0.3  # femxdem bands' default share_top20 of a localized step
LIFE = 0.5  # a step belongs to the band's life when its band carries >= LIFE x the band's largest share
RICE_ROUNDOFF = 1e-6  # det Q counts as lost below -1e-6 x the band points' median |det Q|


def run(cmd, **kw):
    """Runs a command, raising with its stderr's tail when it fails (exit 1 after --max-steps is a stop)."""
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    return p


def gmsh_cells(path):
    """The 8-node quadrilaterals (Gmsh element type 16) of an MSH 4.1 ASCII file."""
    lines = open(path).read().split("$Elements")[1].split("$EndElements")[0].split("\n")[2:]
    n, i = 0, 0
    while i < len(lines) and lines[i].strip():
        _, _, kind, count = (int(v) for v in lines[i].split())
        n += count if kind == 16 else 0
        i += 1 + count
    return n


def parse_mesh(token, base):
    """A mesh of the study: "NXxNY" (structured Q8), "NXxNY@N" (the same with N-disc REVs) or "gmsh"
    (examples/meshes/fe2_localization_unstructured.msh): its label, cells ([nx, ny], or [elements]
    unstructured), Gauss points and element size."""
    lx, ly = base["mesh"]["rectangle"]["size"]
    if token == "gmsh":
        n = gmsh_cells(GMSH)
        return dict(label="gmsh", name="unstructured, %d Q8" % n, cells=[n], points=4 * n, h=math.sqrt(lx * ly / n))
    token, _, radius = token.partition(":r")
    cells, _, n = token.partition("@")
    nx, ny = (int(v) for v in cells.split("x"))
    m = dict(label=cells, name="%d x %d" % (nx, ny), cells=[nx, ny], points=4 * nx * ny, h=lx / nx)
    if n:
        m |= dict(label="%s_n%s" % (cells, n), name="%d x %d, %s-disc REVs" % (nx, ny, n), discs=int(n))
    if radius:
        m |= dict(label="%s_r%s" % (m["label"], radius), name="%s, weak zone radius %s" % (m["name"], radius),
                  weak_radius=float(radius))
    return m


def mesh_problem(base, mesh, out, quick):
    """The study's problem on a mesh (examples/fe2_localization.json itself at 8 x 16)."""
    if mesh["label"] == "x".join(map(str, base["mesh"]["rectangle"]["cells"])) and not quick:
        return PROBLEM
    p = json.loads(json.dumps(base))
    if "discs" in mesh:
        p["material"]["rev"]["sample"]["n"] = mesh["discs"]
    if "weak_radius" in mesh:
        p["material"]["rev"]["weak_zones"][0]["region"]["disc"]["radius"] = mesh["weak_radius"]
    if mesh["label"] == "gmsh":
        # Relative to the problem's folder, so that the run's key does not depend on where the checkout is.
        p["mesh"] = {"gmsh": os.path.relpath(GMSH, out)}
    else:
        p["mesh"]["rectangle"]["cells"] = mesh["cells"]
    if quick:
        p["steps"] = 10
        p["dirichlet"][-1]["uy"] = -0.06
        p["output_every"] = 2
    os.makedirs(out, exist_ok=True)
    f = os.path.join(out, "problem_%s.json" % mesh["label"])
    with open(f, "w") as fh:
        json.dump(p, fh, indent=1)
    return f


def steps_done(d):
    """The last load step in D's reaction table (0 for a fresh folder)."""
    return max((int(r["step"]) for r in table(d, "reaction.csv")), default=0)


def run_mesh(problem, d, max_steps):
    """`femxdem fe2 PROBLEM --out D --resume [--max-steps K']`, K' = the steps done + max_steps
    (femxdem's --max-steps counts the run's steps, this study's the steps of this call):
    (finished, wall seconds of this call)."""
    t0 = time.perf_counter()
    cmd = [BIN, "fe2", problem, "--out", d, "--resume"]
    if max_steps:
        cmd += ["--max-steps", str(steps_done(d) + max_steps)]
    p = run(cmd)
    wall = time.perf_counter() - t0
    if p.returncode == 0:
        return True, wall
    if p.returncode == 1 and "stopped" in p.stderr:
        return False, wall
    raise SystemExit(f"localization_study: femxdem fe2 {problem} failed ({p.returncode}): {p.stderr[-1500:]}")


def table(d, name):
    for f in (os.path.join(d, name), os.path.join(d, name + ".part")):
        if os.path.isfile(f):
            return common.read_csv(f)
    return []


def variant(m):
    """Which of the problem's settings a mesh of the study changes: None, "discs" or "weak_radius"."""
    return next((k for k in ("discs", "weak_radius") if k in m), None)


def gauss_steps(d):
    """D's gauss.csv (or .part) as {step: rows sorted by point}, read once per version of the file."""
    f = next((x for x in (os.path.join(d, "gauss.csv"), os.path.join(d, "gauss.csv.part")) if os.path.isfile(x)), None)
    return _gauss_steps(f, os.path.getmtime(f)) if f else {}


@functools.lru_cache(maxsize=4)
def _gauss_steps(path, _mtime):
    by = {}
    for r in common.read_csv(path):
        by.setdefault(int(r["step"]), []).append(r)
    return {k: sorted(v, key=lambda r: int(r["point"])) for k, v in by.items()}


def adaptive_summary():
    """validation/adaptive_summary.json (the adaptive study's), or {}."""
    f = os.path.join(ROOT, "validation", "adaptive_summary.json")
    return json.load(open(f)) if os.path.isfile(f) else {}


def band_words(m):
    """A run's band in words: onset, angle, width and life."""
    if m["onset_strain"] is None:
        return "no band (onset none)"
    if m["angle_deg"] is None:
        return "the onset (top 20 %% share above the threshold) at %.2f %% axial strain but no straight band" % (
            100 * m["onset_strain"])
    return "the onset at %.2f %% axial strain, a band at %.1f°%s, %s wide%s" % (
        100 * m["onset_strain"], m["angle_deg"], "" if not m["orientation"] else " " + m["orientation"],
        "—" if m["width"] is None else "%.3f" % m["width"],
        " over steps %d–%d" % tuple(m["life"]) if m["life"] else "")


def measure_mesh(d, mesh, height, top):
    """The run's curve, onset and band at its last step."""
    p = run([BIN, "bands", d, "--json"])
    if p.returncode != 0:
        return None
    b = json.loads(p.stdout)
    react = [r for r in table(d, "reaction.csv") if r["tag"] == "top"]
    strain = [-common.num(r, "load") * top / height for r in react]
    curve = [(e, -common.num(r, "reaction_y")) for e, r in zip(strain, react)]
    steps = b["steps"]
    # The band: the strongest one of each step with bands from the onset on, over the band's life (the
    # steps where it carries at least half the largest share it reaches: later, weaker fits of a field
    # that has spread out again are not the band); its orientation the most frequent, its angle, width
    # and centre the medians over the steps of that orientation.
    strongest = [dict(max(s["bands"], key=lambda x: x["share"]), step=s["step"]) for s in steps
                 if s["bands"] and b["onset_step"] is not None and s["step"] >= b["onset_step"]]
    peak = max((x["share"] for x in strongest), default=0.0)
    strongest = [x for x in strongest if x["share"] >= LIFE * peak]
    band = None
    if strongest:
        orient = max(("rising", "falling"), key=lambda o: sum(x["orientation"] == o for x in strongest))
        same = [x for x in strongest if x["orientation"] == orient]
        med = lambda k: float(np.median([x[k] for x in same]))  # noqa: E731
        band = dict(angle_deg=med("angle_deg"), orientation=orient, width=med("width"), steps=len(same),
                    life=[min(x["step"] for x in same), max(x["step"] for x in same)],
                    center=[float(np.median([x["center"][c] for x in same])) for c in (0, 1)])
    onset = b["onset_load"]
    extra = {k: mesh[k] for k in ("discs", "weak_radius") if k in mesh}
    # The reaction's step-to-step zigzag, |R_k − (R_k−1 + R_k+1)/2| / |R_k|, and the steps Newton accepted
    # after one iteration (from step 2 on): the marks of a tolerance looser than the response's increments.
    r_ = [c[1] for c in curve]
    zig = [abs(r_[k] - 0.5 * (r_[k - 1] + r_[k + 1])) / abs(r_[k]) for k in range(1, len(r_) - 1) if r_[k]]
    sf = os.path.join(d, "summary.json")
    iters = json.load(open(sf))["newton_iterations"] if os.path.isfile(sf) else None
    return dict(cells=mesh["cells"], name=mesh["name"], label=mesh["label"], points=mesh["points"], h=mesh["h"],
                curve=curve, bands=b,
                **extra,
                onset_strain=None if onset is None else -onset * top / height,
                angle_deg=band["angle_deg"] if band else None, orientation=band["orientation"] if band else None,
                width=band["width"] if band else None, width_elements=band["width"] / mesh["h"] if band else None,
                center=band["center"] if band else None, band_steps=band["steps"] if band else 0,
                life=band["life"] if band else None,
                share_top20=[s["share_top20"] for s in steps],
                zigzag_median=float(np.median(zig)) if zig else None, zigzag_max=max(zig) if zig else None,
                newton_single=None if iters is None else sum(1 for i in iters[1:] if i == 1))


def rice(d, m):
    """theta* at the onset on the band's Gauss points, as a band angle; or the smallest det Q there."""
    if m is None or m["center"] is None or m["bands"]["onset_step"] is None:
        return dict(angle_deg=None, detq_min=None, points=0)
    k = m["bands"]["onset_step"]
    a = math.radians(m["angle_deg"])
    t = np.array([math.cos(a), math.sin(a) if m["orientation"] == "rising" else -math.sin(a)])
    n = np.array([-t[1], t[0]])
    rows = gauss_steps(d).get(k, [])
    near = [r for r in rows
            if abs((common.num(r, "x") - m["center"][0]) * n[0] + (common.num(r, "y") - m["center"][1]) * n[1])
            <= 0.5 * m["width"]]
    dq = np.array([common.num(r, "detq_min") for r in near])
    th = np.array([common.num(r, "theta_crit") for r in near])
    # A loss of ellipticity is det Q below zero by more than round-off: a value within 1e-6 of the
    # points' median |det Q| of zero (a tangent that degenerated at one point) is not one.
    scale = float(np.nanmedian(np.abs(dq))) if len(dq) and np.isfinite(dq).any() else 0.0
    lost = np.isfinite(dq) & (dq < -RICE_ROUNDOFF * scale) & np.isfinite(th)
    out = dict(points=len(near), detq_min=float(np.nanmin(dq)) if len(dq) and np.isfinite(dq).any() else None,
               lost=int(lost.sum()))
    # det Q along the band (position on its centre line from the centre), for the figure.
    out["along"] = [((common.num(r, "x") - m["center"][0]) * t[0] + (common.num(r, "y") - m["center"][1]) * t[1], q)
                    for r, q in zip(near, dq)]
    out["scale"] = scale
    if not lost.any():
        out["angle_deg"] = None
        return out
    # theta* is the critical normal's angle (N = (cos θ*, sin θ*)); the band's line is perpendicular
    # to it. The acute angle of that line with the x axis (Rice's two conjugate solutions share it).
    lines = [(math.degrees(x) + 90.0) % 180.0 for x in th[lost]]
    folded = [x if x <= 90.0 else 180.0 - x for x in lines]
    out["angle_deg"] = float(np.median(folded))
    # Their spread: a tangent whose noise decides the sign scatters θ* as well.
    out["angle_iqr"] = [float(v) for v in np.percentile(folded, [25, 75])]
    return out


def lost_share(r):
    """The share of the band's points at the onset where det Q is lost (None without points)."""
    return r.get("lost", 0) / r["points"] if r and r.get("points") else None


def rice_angle(r):
    """Rice's band angle when most of the band's points lost ellipticity, else None."""
    return r["angle_deg"] if r and r.get("angle_deg") is not None and lost_share(r) > 0.5 else None


def rice_conclusion(results, rice_others):
    """What Rice's criterion says of the band, over the meshes (the run's det Q tangent) and the other
    tangents: the share of the band's points that lost ellipticity at the onset, and where a share is
    a small minority, that it is a sign pattern, not a prediction."""
    runs = [(m["name"], m["rice"]) for m in results if m and m["rice"].get("points")]
    if not runs:
        return "No mesh has a band with Gauss points at its onset yet."
    share = lambda r: "%d of %d" % (r.get("lost", 0), r["points"])  # noqa: E731
    text = "At the onset, the band's points where the run's det Q tangent has lost ellipticity: %s." % "; ".join(
        "%s: %s" % (n, share(r)) for n, r in runs)
    most = [n for n, r in runs if rice_angle(r) is not None]
    if not most:
        text += (" On no mesh has most of the band lost ellipticity when the band forms: the band nucleates at the "
                 "weak zone while the tangent stays elliptic along it (det Q along the band, over its median, for each "
                 "tangent: `localization_rice_detq.png`), so Rice's criterion with this tangent does not predict the "
                 "band here; a loss at a few isolated points is a sign pattern, not a band.")
    others = [(k, v) for k, v in rice_others.items() if v and v.get("points")]
    if others:
        text += " With the other tangents on %s: %s." % (results[0]["name"], "; ".join(
            "%s %s lost%s" % (k, share(v), "" if v.get("angle_deg") is None else
                              ", θ* giving %.1f°, %.1f° off the band" % (v["angle_deg"], abs(v["angle_deg"] - results[0]["angle_deg"])))
            for k, v in others))
    return text


def tangent_spec(name):
    """A det Q tangent by name: "KIND" or "KIND:SLIDING" (e.g. contact_stiffness, perturbation,
    condensed:drop_kt), as the problem's `detq_tangent`."""
    kind, _, sliding = name.partition(":")
    return {"kind": kind} | ({"sliding": sliding} if sliding else {})


def rice_other(prob, d, m, name, report_only):
    """Rice with another det Q tangent: the mesh's run again up to its onset step with `detq_tangent`
    that tangent (det Q does not change Newton's path: the states are the run's, which the reactions at
    the onset confirm), det Q at the band's points there. None before the run has an onset."""
    if m is None or m["bands"]["onset_step"] is None or m["center"] is None:
        return None
    k = m["bands"]["onset_step"]
    with open(prob) as fh:
        p = json.load(fh)
    # The same problem stopped at the onset (--max-steps): the same load factors to the last bit, which
    # the REVs need to follow the same path (a problem of k steps to k/n of the displacement differs
    # from the run by round-off in λ, and the DEM does not keep such a difference small).
    p["material"]["rev"]["detq_tangent"] = tangent_spec(name)
    rd = d + "_rice_" + name.replace(":", "_")
    os.makedirs(rd, exist_ok=True)
    if "gmsh" in p["mesh"]:
        p["mesh"]["gmsh"] = os.path.relpath(os.path.join(os.path.dirname(prob), p["mesh"]["gmsh"]), rd)
    f = os.path.join(rd, "problem.json")
    with open(f, "w") as fh:
        json.dump(p, fh, indent=1)
    out = os.path.join(rd, "out")
    if not report_only and steps_done(out) < k:
        run_mesh(f, out, k - steps_done(out))
    if steps_done(out) < k:
        return dict(angle_deg=None, detq_min=None, points=0, in_progress=True)
    react = lambda dd: [common.num(r, "reaction_y") for r in table(dd, "reaction.csv")  # noqa: E731
                        if r["tag"] == "top" and int(r["step"]) == k]
    r = rice(out, m)
    r["same_states"] = react(out) == react(d)
    return r


def classical(out, n, seeds, quick):
    """phi, psi (with SE) from the drained biaxial of the REV, one run per seed, and the three angles."""
    with open(SCENE) as fh:
        sc = json.load(fh)
    sc["sample"]["n"] = n
    if quick:
        sc["loading"]["alpha_end"] = 0.25
    phis, psis = [], []
    for s in range(1, seeds + 1):
        sc["sample"]["seed"] = s
        d = os.path.join(out, f"drained_N{n}_s{s}")
        os.makedirs(d, exist_ok=True)
        f = os.path.join(d, "scene.json")
        with open(f, "w") as fh:
            json.dump(sc, fh, indent=1)
        p = run([BIN, "rev", f, "--out", d, "--resume"])
        if p.returncode != 0:
            raise SystemExit(f"localization_study: femxdem rev {f} failed: {p.stderr[-1500:]}")
        rows = common.read_csv(os.path.join(d, "path.csv"))
        sxx = np.array([common.num(r, "sxx") for r in rows])
        syy = np.array([common.num(r, "syy") for r in rows])
        sxy = np.array([common.num(r, "sxy") for r in rows])
        # Principal stresses, compression positive.
        c, rad = -(sxx + syy) / 2, np.hypot((sxx - syy) / 2, sxy)
        s1, s3 = c + rad, c - rad
        phis.append(math.degrees(math.asin(np.max((s1 - s3) / (s1 + s3)))))
        e1 = -np.log([common.num(r, "F22") for r in rows])
        e3 = -np.log([common.num(r, "F11") for r in rows])
        ev, g = e1 + e3, e1 - e3
        # Dilatancy over windows of 5 % of the path (the REV's volume is noisy step to step).
        w = max(2, len(rows) // 20)
        rate = [-(ev[i + w] - ev[i]) / (g[i + w] - g[i]) for i in range(len(rows) - w) if g[i + w] > g[i]]
        psis.append(math.degrees(math.asin(max(-1.0, min(1.0, max(rate)))))) if rate else psis.append(float("nan"))
    phi, psi = float(np.mean(phis)), float(np.nanmean(psis))
    se = lambda v: float(np.nanstd(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")  # noqa: E731
    return dict(phi_deg=phi, psi_deg=psi, phi_se=se(phis), psi_se=se(psis), seeds=seeds, n=n,
                mohr_coulomb=45 + phi / 2, roscoe=45 + psi / 2, arthur=45 + (phi + psi) / 4)


def strain_increments(d):
    """femxdem bands' measure from the run's gauss.csv: {step: (xy, gamma)}, gamma the incremental
    deviatoric strain sqrt(2 e:e) of each Gauss point from the step before (e the deviator of the
    symmetric part of (F1 - F0) F0^-1)."""
    by = gauss_steps(d)
    out, prev = {}, None
    for k in sorted(by):
        rows = by[k]
        f = np.array([[common.num(r, c) for c in ("F11", "F12", "F21", "F22")] for r in rows]).reshape(-1, 2, 2)
        if prev is not None and len(prev) == len(f):
            dl = (f - prev) @ np.linalg.inv(prev)
            eps = 0.5 * (dl + dl.transpose(0, 2, 1))
            half = 0.5 * (eps[:, 0, 0] + eps[:, 1, 1])
            e11, e22, e12 = eps[:, 0, 0] - half, eps[:, 1, 1] - half, eps[:, 0, 1]
            xy = np.array([[common.num(r, "x"), common.num(r, "y")] for r in rows])
            out[k] = (xy, np.sqrt(2.0 * (e11 ** 2 + e22 ** 2 + 2.0 * e12 ** 2)))
        prev = f
    return out


def loose_points(d, m):
    """The Gauss points whose REV carries no stress (p <= 0: no contact force left; a periodic REV
    dilated by the macro F beyond its contacts): the first step with one, how many there are at the
    last step, and how many of those lie within half a width of the band's line."""
    by = gauss_steps(d)
    if not by:
        return None
    first = next((k for k in sorted(by) if any(common.num(r, "p") <= 0.0 for r in by[k])), None)
    last = [r for r in by[max(by)] if common.num(r, "p") <= 0.0]
    near = None
    if m["center"] is not None:
        a = math.radians(m["angle_deg"])
        n = np.array([-math.sin(a) if m["orientation"] == "rising" else math.sin(a), math.cos(a)])
        near = sum(abs((common.num(r, "x") - m["center"][0]) * n[0] + (common.num(r, "y") - m["center"][1]) * n[1])
                   <= 0.5 * m["width"] for r in last)
    jac = lambda r: common.num(r, "F11") * common.num(r, "F22") - common.num(r, "F12") * common.num(r, "F21")  # noqa: E731
    others = [jac(r) for r in by[max(by)] if common.num(r, "p") > 0.0]
    return dict(first_step=first, last=len(last), points=len(by[max(by)]), in_band=near,
                j_loose=float(np.median([jac(r) for r in last])) if last else None,
                j_others=float(np.median(others)) if others else None)


def stages(m):
    """Three steps to map: the onset, the step where the band (the mesh's orientation) carries the
    largest share, and the last step (without a band: a third, two thirds and the end of the run)."""
    last = len(m["share_top20"])
    k0 = m["bands"]["onset_step"]
    strong = [(max(b["share"] for b in s["bands"] if b["orientation"] == m["orientation"]), s["step"])
              for s in m["bands"]["steps"] if any(b["orientation"] == m["orientation"] for b in s["bands"])]
    if k0 is not None and strong:
        ks = [k0, max(strong)[1], last]
    else:
        ks = [max(1, last // 3), max(1, 2 * last // 3), last]
    return sorted(set(k for k in ks if k >= 1))


def maps_figure(plt, m, d, path, files):
    """The incremental strain map of a mesh at three stages, with the bands found there."""
    from plot_fe2 import draw_band
    import matplotlib.tri as mtri
    inc = strain_increments(d)
    ks = [k for k in stages(m) if k in inc]
    if not ks:
        return
    bands = {s["step"]: s for s in m["bands"]["steps"]}
    fig, axes = plt.subplots(1, len(ks), figsize=(3.2 * len(ks), 5), squeeze=False)
    for ax, k in zip(axes[0], ks):
        xy, g = inc[k]
        tri = mtri.Triangulation(xy[:, 0], xy[:, 1])
        pc = ax.tripcolor(tri, g / max(float(np.mean(g)), 1e-300), shading="gouraud", cmap="magma")
        fig.colorbar(pc, ax=ax, shrink=0.6, label="gamma / its mean")
        box = (xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max())
        for b in bands.get(k, {}).get("bands", []):
            draw_band(ax, b, box)
        ax.set_aspect("equal")
        ax.set_title("step %d: share_top20 %.2f" % (k, bands.get(k, {}).get("share_top20", float("nan"))), fontsize=8)
    fig.suptitle("%s: incremental deviatoric strain" % m["name"], fontsize=9)
    common.save_figure(plt, fig, path, files)


def rice_figure(plt, first, rice_others, path, files):
    """det Q (over its median |det Q|) at the band's Gauss points at the onset, along the band, for
    each tangent: where it stays positive, no tangent predicts the band there."""
    curves = [("the run's detq_tangent", first["rice"])] + [(k, v) for k, v in rice_others.items() if v and "along" in v]
    curves = [(k, v) for k, v in curves if v.get("along")]
    if not curves:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for (name, r), mk in zip(curves, "os^vd"):
        s, q = zip(*sorted(r["along"]))
        ax.plot(s, np.array(q) / max(r["scale"], 1e-300), mk, ms=3, label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.set_xlabel("position along the band's centre line")
    ax.set_ylabel("det Q / median |det Q|")
    ax.set_title("%s, step %s (onset): det Q at the band's points" % (first["name"], first["bands"]["onset_step"]), fontsize=9)
    ax.legend(fontsize=7)
    common.save_figure(plt, fig, path, files)


def figures(results, out, prefix, dirs, rice_others):
    plt = common.pyplot(print)
    files = []
    if plt is None:
        return files
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for m in results:
        if m and m["curve"]:
            e, q = zip(*m["curve"])
            ax.plot(np.array(e) * 100, q, "-", label=m["name"])
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("top reaction / (sigma0 L)")
    ax.legend(fontsize=8)
    common.save_figure(plt, fig, os.path.join(out, prefix + "curves.png"), files, dpi=130)
    for m in (m for m in results if m):
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot(range(1, len(m["share_top20"]) + 1), m["share_top20"], "-o", ms=2)
        ax.axhline(THRESHOLD, color="k", ls=":", lw=0.8)  # femxdem bands' default
        ax.set_xlabel("load step")
        ax.set_ylabel("share_top20")
        ax.set_title(m["name"])
        common.save_figure(plt, fig, os.path.join(out, prefix + "share_%s.png" % m["label"]), files)
        maps_figure(plt, m, dirs[m["label"]], os.path.join(out, prefix + "maps_%s.png" % m["label"]), files)
    if results and results[0] is not None:
        rice_figure(plt, results[0], rice_others, os.path.join(out, prefix + "rice_detq.png"), files)
    return files


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--meshes", default=None, help="e.g. 8x16,16x32,32x64,gmsh,8x16@400")
    ap.add_argument("--max-steps", type=int, default=None, help="at most this many more load steps per mesh")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--rice-tangents", default=None,
                    help="det Q tangents besides the run's for Rice, e.g. contact_stiffness,perturbation "
                         "(each reruns the first mesh to its onset; quick: contact_stiffness)")
    ap.add_argument("--bin", default=None, help="the femxdem executable (default target/release/femxdem)")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: report the meshes as their folders hold them (a run in progress elsewhere included)")
    a = ap.parse_args()
    if a.bin:
        global BIN
        BIN = os.path.abspath(a.bin)
        if not os.access(BIN, os.X_OK):
            raise SystemExit("localization_study: --bin %s is not an executable" % a.bin)
    meshes = a.meshes or ("2x4" if a.quick else "8x16,16x32,32x64")
    with open(PROBLEM) as fh:
        base = json.load(fh)
    meshes = [parse_mesh(m, base) for m in meshes.split(",")]
    seeds = a.seeds or (3 if a.quick else 10)
    out = os.path.join(ROOT, "validation", "out", "localization_quick" if a.quick else "localization")
    dest = out if a.quick else os.path.join(ROOT, "validation")
    os.makedirs(out, exist_ok=True)
    height = base["mesh"]["rectangle"]["size"][1]
    results, walls, done = [], {}, {}
    t0 = time.perf_counter()
    for mesh in meshes:
        key = mesh["label"]
        d = os.path.join(out, "mesh_%s" % key)
        prob = mesh_problem(base, mesh, out, a.quick)
        with open(prob) as fh:
            top = json.load(fh)["dirichlet"][-1]["uy"]
        if a.report_only:
            done[key] = os.path.isfile(os.path.join(d, "summary.json"))
        else:
            done[key], _ = run_mesh(prob, d, a.max_steps)
        # The seconds of its steps (reaction.csv's wall_s, one per step) over every chunk it ran in: a
        # resumed run's summary.json counts its last chunk only.
        walls[key] = sum(common.num(r, "wall_s") for r in table(d, "reaction.csv") if r["tag"] == "top") or None
        results.append(measure_mesh(d, mesh, height, top))
        if results[-1] is not None:
            results[-1]["wall_s"] = walls[key]
            results[-1]["finished"] = done[key]
            results[-1]["rice"] = rice(d, results[-1])
            results[-1]["loose"] = loose_points(d, results[-1])
    # Rice with the other tangents, on the first mesh (the cheapest to run again to its onset).
    others = (a.rice_tangents or ("contact_stiffness" if a.quick else "")).split(",")
    rice_others = {}
    if results and results[0] is not None:
        first = meshes[0]
        for name in filter(None, others):
            rice_others[name] = rice_other(mesh_problem(base, first, out, a.quick), os.path.join(out, "mesh_%s" % first["label"]),
                                           results[0], name, a.report_only)
    n = base["material"]["rev"]["sample"]["n"]
    cl = classical(out, n, seeds, a.quick)
    run_kind = (base["material"]["rev"].get("detq_tangent") or base["material"]["rev"].get("tangent") or {}).get("kind", "condensed")
    row = lambda m: {k: m[k] for k in ("cells", "points", "onset_strain", "angle_deg", "width", "wall_s")} | {  # noqa: E731
        "orientation": m["orientation"], "width_elements": m["width_elements"], "finished": m["finished"]}
    summary = {
        # Finished runs only: a run in progress (the finest, in chunks) has no band yet, or one it may lose.
        "meshes": [row(m) for m in results if m and variant(m) is None and m["finished"]],
        "in_progress": [row(m) | {"steps_done": len(m["share_top20"])} for m in results
                        if m and variant(m) is None and not m["finished"]],
        # Runs with another REV size than the problem's (NXxNY@N): the angle against the REV's size.
        "rev_size": [row(m) | {"discs": m["discs"]} for m in results if m and variant(m) == "discs"],
        # Runs with another weak zone radius (NXxNY:rR): what sets the band's width.
        "weak_zone": [row(m) | {"radius": m["weak_radius"]} for m in results if m and variant(m) == "weak_radius"],
        "classical": {"phi_deg": cl["phi_deg"], "psi_deg": cl["psi_deg"], "phi_se": cl["phi_se"], "psi_se": cl["psi_se"],
                      "mohr_coulomb": cl["mohr_coulomb"], "roscoe": cl["roscoe"], "arthur": cl["arthur"]},
        # Rice's angle per det Q tangent on the first mesh (where each tangent ran), null unless most of the
        # band's points lost ellipticity at the onset: a loss at a minority of them is a sign pattern.
        "rice": {run_kind: rice_angle((results[0] or {}).get("rice") if results else None)}
        | {k: rice_angle(v) for k, v in rice_others.items()},
        "rice_lost_share": {run_kind: lost_share((results[0] or {}).get("rice") if results else None)}
        | {k: lost_share(v) for k, v in rice_others.items()},
    }
    with open(os.path.join(dest, "localization_summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    prefix = "localization_"
    figs = figures(results, dest, prefix, {m["label"]: os.path.join(out, "mesh_%s" % m["label"]) for m in meshes},
                   rice_others)
    lines = ["# Shear bands in FE²: mesh study, classical angles and Rice", "",
             "Generated by `validation/localization_study.py%s` on %s (%s). Problem: `examples/fe2_localization.json` "
             "(its description gives the setting); each mesh is a `femxdem fe2` run measured by `femxdem bands` "
             "(threshold %g)." % (" --quick" if a.quick else "", time.strftime("%Y-%m-%d"), common.cpu_model(), THRESHOLD), "",
             "| mesh | points | finished | onset axial strain | band angle | orientation | width | width (elements) | steps with the band (its life) | wall |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v, f="%.3g": "—" if v is None else f % v  # noqa: E731
    for m in results:
        if m:
            lines.append("| %s | %d | %s | %s | %s | %s | %s | %s | %d of %d%s | %s |" % (
                m["name"], m["points"], "yes" if m["finished"] else "in progress",
                fmt(m["onset_strain"], "%.4f"), fmt(m["angle_deg"], "%.1f°"), m["orientation"] or "—",
                fmt(m["width"], "%.3f"), fmt(m["width_elements"], "%.2f"), m["band_steps"],
                len(m["share_top20"]), " (%d–%d)" % tuple(m["life"]) if m["life"] else "", fmt(m["wall_s"], "%.0f s") + ("" if m["finished"] else " so far")))
    built = common.builds_text({m["name"]: os.path.join(out, "mesh_%s" % m["label"]) for m, r in zip(meshes, results) if r})
    lines += ["", built] if built else []
    # The width against the element size, over the structured meshes of the problem's REV with a band,
    # coarsest first: a width set by the mesh shrinks with h, one set by the material stays.
    graded = sorted((m for m in results if m and m["width"] is not None and len(m["cells"]) == 2 and variant(m) is None),
                    key=lambda m: -m["h"])
    if len(graded) >= 2:
        lines += ["", "Width against element size: " + "; ".join(
            "from %s to %s the element size goes ×%.2f and the width ×%.2f (%.3f to %.3f, %.2f to %.2f elements%s)" % (
                a_["name"], b_["name"], b_["h"] / a_["h"], b_["width"] / a_["width"], a_["width"], b_["width"],
                a_["width_elements"], b_["width_elements"],
                "" if a_["finished"] and b_["finished"] else "; a run in progress") for a_, b_ in zip(graded, graded[1:])) +
            ". A width that follows the mesh goes as the element size (h¹); one set by the material stays (h⁰): "
            "here it goes as h^%.2f%s." % (
                math.log(graded[-1]["width"] / graded[0]["width"]) / math.log(graded[-1]["h"] / graded[0]["h"]),
                " (it does not follow the mesh: the band is %.1f to %.1f elements wide on these meshes)" % (
                    min(m["width_elements"] for m in graded), max(m["width_elements"] for m in graded)) if
                abs(math.log(graded[-1]["width"] / graded[0]["width"])) < 0.5 * abs(math.log(graded[-1]["h"] / graded[0]["h"]))
                else " (it follows the mesh)") + "".join(
                " The weak zone that nucleates the band is a disc of diameter %.3f." % (2 * z["region"]["disc"]["radius"])
                for z in base["material"]["rev"].get("weak_zones", [])[:1] if "disc" in z["region"])]
    loose = [(m["name"], m["loose"]) for m in results if m and m.get("loose")]
    if loose:
        lines += ["", "REVs without a contact network (p = 0: no contact force left, the point carries no stress; "
                  "J = det F their median against the other points' at the last step): " + "; ".join(
                      "%s: %s" % (n, "none" if x["first_step"] is None else
                                  "first at step %d, %d of %d points at the last step%s" % (
                                      x["first_step"], x["last"], x["points"],
                                      "" if x["in_band"] is None else ", %d of them within half a width of the band's line"
                                      % x["in_band"]) + ("" if x["j_loose"] is None or x["j_others"] is None else
                                                         ", J %.3f against %.3f" % (x["j_loose"], x["j_others"])))
                      for n, x in loose) + "." + (" Such cells have dilated past their packing's contacts: a periodic "
                                                  "REV under a prescribed F cannot close them again until the macro "
                                                  "strain does." if any(x["last"] for _, x in loose) else "")]
    # The width against the weak zone's size on the same mesh: a width set by the imperfection follows it.
    lx = base["mesh"]["rectangle"]["size"][0]
    zone = base["material"]["rev"].get("weak_zones", [{}])[0].get("region", {}).get("disc", {}).get("radius")
    for m in results:
        ref = next((x for x in results if x and m and variant(m) == "weak_radius" and variant(x) is None
                    and x["cells"] == m["cells"] and x["width"] is not None), None)
        if ref and m["width"] is not None and zone:
            lines += ["", "Width against the weak zone: on %s, a weak zone of diameter %.3f gives a width of %.3f "
                      "(%.2f elements%s), against %.3f (%.2f elements) with the problem's diameter %.3f: the zone "
                      "goes ×%.2f and the width ×%.2f, as the zone's size to the power %.2f." % (
                          ref["name"], 2 * m["weak_radius"], m["width"], m["width_elements"],
                          "" if m["finished"] else ", a run in progress", ref["width"], ref["width_elements"],
                          2 * zone, m["weak_radius"] / zone, m["width"] / ref["width"],
                          math.log(m["width"] / ref["width"]) / math.log(m["weak_radius"] / zone))]
            widths = [x["width"] for x in results if x and x["width"] is not None]
            lines[-1] += (" Every band of this report is %.2f to %.2f wide, %.0f to %.0f %% of the specimen's width "
                          "%.3g: a zone of concentrated strain at the specimen's scale, which neither the mesh nor the "
                          "imperfection sets in proportion on these meshes." % (
                              min(widths), max(widths), 100 * min(widths) / lx, 100 * max(widths) / lx, lx))
    # The band against the REV's size on the same mesh: an angle set by the material does not depend on it.
    n0 = base["material"]["rev"]["sample"]["n"]
    for m in results:
        ref = next((x for x in results if x and m and variant(m) == "discs" and variant(x) is None
                    and x["cells"] == m["cells"]), None)
        if ref:
            lines += ["", "Band against the REV's size: on %s, %d-disc REVs%s give %s, against %s with the problem's "
                      "%d discs%s." % (
                          ref["name"], m["discs"], "" if m["finished"] else " (a run in progress)",
                          band_words(m), band_words(ref), n0,
                          "" if m["angle_deg"] is None or ref["angle_deg"] is None else
                          ": the angle differs by %.1f°" % (m["angle_deg"] - ref["angle_deg"]))]
    zz = [m for m in results if m and m["zigzag_median"] is not None]
    if zz:
        lines += ["", "Newton's tolerance (the problem's: 1e-2 of the first residual, which the prescribed increment "
                  "dominates, or an increment test that accepts up to 10 times that residual): the top reaction's "
                  "step-to-step zigzag |R_k − (R_k−1 + R_k+1)/2| / |R_k| is, median and largest: " + "; ".join(
                      "%s%s %.1f %% and %.1f %%%s" % (
                          m["name"], "" if m["finished"] else " (in progress, its first %d steps)" % len(m["share_top20"]),
                          100 * m["zigzag_median"], 100 * m["zigzag_max"],
                          "" if m["newton_single"] is None else
                          " (%d steps from step 2 on accepted after a single iteration)" % m["newton_single"])
                      for m in zz) + "."]
        tight = next((e.get("tight") for e in adaptive_summary().get("problems", []) if e.get("tight")), None)
        if tight and tight.get("failed"):
            x = tight["failed"]
            lines[-1] += (" On 4 × 8 ([ADAPTIVE.md](ADAPTIVE.md), `tight`), a Newton to 0.3 of that relative "
                          "tolerance with an absolute floor of %s fails at load step %s of %s: cut back to %s of its "
                          "increment, its residuals stay at %s–%s. The REVs' equilibrium noise sets that floor: the "
                          "problem's tolerance cannot be tightened much, and the reaction carries its zigzag." % (
                              fmt(x["asked"], "%.0e"), fmt(x["step"], "%d"), fmt(x["steps"], "%d"),
                              fmt(x["cut"], "%.2g"), fmt(x["residual_min"], "%.2e"), fmt(x["residual_max"], "%.2e")))
        elif tight:
            lines[-1] += (" On 4 × 8 ([ADAPTIVE.md](ADAPTIVE.md), `tight`), a Newton to 0.3 of that relative "
                          "tolerance moves the reaction by up to %.1f %%, the onset to step %s and the band's angle "
                          "by %s." % (100 * tight["max_reaction_error"], fmt(tight["onset_step"], "%d"),
                                      fmt(tight["angle_diff_deg"], "%.1f°")))
    pending = [m for m in ("8x16", "16x32", "32x64", "gmsh", "8x16@400")
               if not a.quick and parse_mesh(m, base)["label"] not in [x["label"] for x in meshes]]
    if pending:
        lines += ["", "Not run in this report: %s (each a resumable run: `--meshes %s [--max-steps K]`)." % (
            ", ".join(pending), ",".join(pending))]
    lines += ["", "## Classical angles (drained biaxial of the same REV at sigma0, %d seeds, N = %d)" % (seeds, n), "",
              "phi = %.2f ± %.2f°, psi = %.2f ± %.2f° (mean ± SE over seeds)." % (
                  cl["phi_deg"], cl["phi_se"], cl["psi_deg"], cl["psi_se"]), "",
              "| Mohr–Coulomb 45 + φ/2 | Arthur 45 + (φ + ψ)/4 | Roscoe 45 + ψ/2 |", "|---|---|---|",
              "| %.1f° | %.1f° | %.1f° |" % (cl["mohr_coulomb"], cl["arthur"], cl["roscoe"]), ""]
    measured = [m["angle_deg"] for m in results if m and m["angle_deg"] is not None and variant(m) is None]
    if measured:
        lo_, hi_ = min(measured), max(measured)
        dist = lambda c: "%.1f° to %.1f°" % (lo_ - c, hi_ - c)  # noqa: E731
        lines += ["The measured band angles (%.1f° to %.1f° over %d meshes, a spread of %.1f°) against them: %s from "
                  "Roscoe's %.1f ± %.1f°, %s from Arthur's %.1f ± %.1f° and %s from Mohr–Coulomb's %.1f ± %.1f° "
                  "(the SE from φ's and ψ's)." % (
                      lo_, hi_, len(measured), hi_ - lo_, dist(cl["roscoe"]), cl["roscoe"], cl["psi_se"] / 2,
                      dist(cl["arthur"]), cl["arthur"], math.hypot(cl["phi_se"], cl["psi_se"]) / 4,
                      dist(cl["mohr_coulomb"]), cl["mohr_coulomb"], cl["phi_se"] / 2), ""]
    lines += [
              "## Rice (det Q of the run's tangent at the band's Gauss points at the onset)", "",
              "A det Q sign is a measurement only as far as its tangent predicts the REV: how well each kind does, at "
              "which strain scale, is in [TANGENT_CONSISTENCY.md](TANGENT_CONSISTENCY.md) (the condensed tangent "
              "with its geometric terms best; the paper's perturbation tangent with the finite differences' noise; "
              "the contact-stiffness operator, the network before its discs follow, stiffest).", ""]
    for m in results:
        if m and m["onset_strain"] is None and not m["finished"]:
            lines.append("- %s: in progress, no onset in its first %d steps" % (m["name"], len(m["share_top20"])))
        elif m:
            r = m["rice"]
            lines.append("- %s, det Q from the run's `detq_tangent` (`%s`): %s (%d points within half a width of the "
                         "band; smallest det Q %s; det Q counts as lost below −%g of the points' median |det Q|)" % (
                m["name"], json.dumps(base["material"]["rev"].get("detq_tangent")),
                "no point has lost ellipticity" if r.get("angle_deg") is None else
                "θ* of the %d points that lost ellipticity gives a band at %.1f°" % (r["lost"], r["angle_deg"]),
                r.get("points", 0), fmt(r.get("detq_min"), "%.3g"), RICE_ROUNDOFF))
    for name, r in rice_others.items():
        if r is None:
            continue
        lines.append("- %s, det Q from `%s` (the run again to its onset%s): %s (%d points; smallest det Q %s)" % (
            meshes[0]["name"], json.dumps(tangent_spec(name)),
            "" if r.get("in_progress") else (", the same states: the reactions there identical" if r.get("same_states")
                                             else ", **the reactions at the onset differ from the run's**"),
            "in progress" if r.get("in_progress") else "no point has lost ellipticity" if r.get("angle_deg") is None
            else "θ* of the %d points that lost ellipticity gives a band at %.1f° (median; quartiles %.1f° and %.1f°), "
            "%.1f° from the measured %.1f°" % (
                r["lost"], r["angle_deg"], r["angle_iqr"][0], r["angle_iqr"][1], r["angle_deg"] - results[0]["angle_deg"],
                results[0]["angle_deg"]),
            r.get("points", 0), fmt(r.get("detq_min"), "%.3g")))
    lines += ["", rice_conclusion(results, rice_others)]
    lines += ["", "Figures: " + ", ".join("`%s`" % os.path.basename(f) for f in figs),
              "", "Wall times are each mesh's whole run (the sum of its steps' seconds in `reaction.csv`, over every "
              "chunk it ran in) on this 2-core machine, whatever else ran beside it; finished runs are reused, and this report took %.0f s." % (time.perf_counter() - t0)]
    with open(os.path.join(dest, "LOCALIZATION.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("localization_study: %s" % os.path.join(dest, "LOCALIZATION.md"))
    for m in summary["meshes"]:
        print("  %s: onset %s, angle %s, width %s" % (m["cells"], m["onset_strain"], m["angle_deg"], m["width"]))
    print("  classical: phi %.1f psi %.1f; MC %.1f Roscoe %.1f Arthur %.1f" % (
        cl["phi_deg"], cl["psi_deg"], cl["mohr_coulomb"], cl["roscoe"], cl["arthur"]))


if __name__ == "__main__":
    main()

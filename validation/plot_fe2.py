#!/usr/bin/env python3
"""Plots of a `femxdem fe2` run: the load–displacement curve of each Dirichlet tag, and maps on the
deformed mesh of det Q (its sign), q/p and the deviatoric strain, at the last VTU step, with the first
Gauss point where det Q < 0 (beyond round-off) marked; and, on the reference mesh, the step's incremental deviatoric
strain with the bands `femxdem bands` found at that step drawn as lines with their angles.

    python3 validation/plot_fe2.py DIR [OUT_DIR]

Reads DIR/reaction.csv, DIR/gauss.csv, DIR/summary.json and the last DIR/step_<k>.vtu (meshio);
writes OUT_DIR/fe2_load.png and OUT_DIR/fe2_maps.png (OUT_DIR defaults to DIR). The bands come from
DIR/bands.json, which is made (with target/release/femxdem bands DIR) when it is missing or older than
gauss.csv. A run still in
progress (or stopped with --max-steps) has reaction.csv.part and gauss.csv.part: those are read
instead, and the plots say "in progress".
"""
import glob
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
import meshio  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402


def deviatoric_strain(f):
    """sqrt(2 e':e') of the Green-Lagrange strain E = (F^T F - I)/2, e' its deviator (2D)."""
    F = np.array(f).reshape(2, 2)
    E = 0.5 * (F.T @ F - np.eye(2))
    d = E - 0.5 * np.trace(E) * np.eye(2)
    return math.sqrt(2.0 * np.sum(d * d))


def bands_of(d, step):
    """The bands `femxdem bands` found at `step` (bands.json made when missing or stale)."""
    f, g = os.path.join(d, "bands.json"), os.path.join(d, "gauss.csv")
    exe = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "target", "release", "femxdem")
    if os.path.isfile(g) and (not os.path.isfile(f) or os.path.getmtime(f) < os.path.getmtime(g)) and os.path.isfile(exe):
        import subprocess
        subprocess.run([exe, "bands", d], check=False, capture_output=True)
    if not os.path.isfile(f):
        return []
    steps = {s["step"]: s for s in json.load(open(f))["steps"]}
    return steps.get(step, {}).get("bands", [])


def draw_band(ax, b, box):
    """A band's centre line across the box (xmin, xmax, ymin, ymax), labelled with its angle."""
    a = math.radians(b["angle_deg"])
    t = np.array([math.cos(a), math.sin(a) if b["orientation"] == "rising" else -math.sin(a)])
    c = np.array(b["center"])
    s = np.linspace(-3.0, 3.0, 200)
    line = c[None, :] + s[:, None] * t[None, :]
    keep = (line[:, 0] >= box[0]) & (line[:, 0] <= box[1]) & (line[:, 1] >= box[2]) & (line[:, 1] <= box[3])
    ax.plot(line[keep, 0], line[keep, 1], "c-", lw=1.5)
    ax.text(c[0], c[1], "%.1f° %s" % (b["angle_deg"], b["orientation"]), color="c", fontsize=7)


def corners(cells):
    """The corner nodes of each cell (the first 3 of a triangle, 4 of a quadrilateral)."""
    return [c[:3] if len(c) in (3, 6) else c[:4] for c in cells]


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        sys.exit(2)
    d = sys.argv[1]
    out = sys.argv[2] if len(sys.argv) > 2 else d
    os.makedirs(out, exist_ok=True)
    def table(name):
        f = os.path.join(d, name)
        if os.path.isfile(f):
            return common.read_csv(f), False
        if os.path.isfile(f + ".part"):
            return common.read_csv(f + ".part"), True
        print("plot_fe2: no %s in %s (is it the folder of a `femxdem fe2` run?)" % (name, d))
        sys.exit(1)

    react, partial = table("reaction.csv")
    gauss, _ = table("gauss.csv")
    summary = json.load(open(os.path.join(d, "summary.json"))) if os.path.isfile(os.path.join(d, "summary.json")) else {}
    vtus = sorted(glob.glob(os.path.join(d, "step_*.vtu")))
    if not vtus:
        print("plot_fe2: no step_*.vtu in %s" % d)
        sys.exit(1)
    # Load-displacement: each tag's reaction against the load factor.
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for tag in sorted({r["tag"] for r in react}):
        rows = [r for r in react if r["tag"] == tag]
        lam = [common.num(r, "load") for r in rows]
        ax.plot(lam, [common.num(r, "reaction_y") for r in rows], "-o", ms=3, label="%s: reaction y" % tag)
        ax.plot(lam, [common.num(r, "reaction_x") for r in rows], "--", lw=1, label="%s: reaction x" % tag)
    fl = summary.get("first_loss")
    if fl:
        ax.axvline(fl["load"], color="k", lw=0.8, ls=":", label="det Q < 0 first (step %d)" % fl["step"])
    ax.set_xlabel("load factor lambda")
    ax.set_ylabel("reaction (force per unit thickness)")
    ax.legend(fontsize=7)
    ax.set_title(os.path.basename(os.path.normpath(d)) + (" (in progress)" if partial else ""))
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fe2_load.png"), dpi=130)
    plt.close(fig)
    # Maps at the last VTU step, on the deformed mesh.
    m = meshio.read(vtus[-1])
    step = int(os.path.basename(vtus[-1])[5:9])
    pts = m.points[:, :2] + m.point_data["displacement"][:, :2]
    cells = [c for block in m.cells for c in block.data.tolist()]
    cd = {k: np.concatenate([np.asarray(b).reshape(len(b), -1) for b in v]) for k, v in m.cell_data.items()}
    cd = {k: (v[:, 0] if v.shape[1] == 1 else v) for k, v in cd.items()}
    rows = [r for r in gauss if int(r["step"]) == step]
    per_cell = max(1, len(rows) // max(1, len(cells)))
    shear = [deviatoric_strain([common.num(r, c) for c in ("F11", "F12", "F21", "F22")]) for r in rows]
    dev = [np.mean(shear[k * per_cell:(k + 1) * per_cell]) for k in range(len(cells))]
    tris, owner = [], []
    for k, c in enumerate(corners(cells)):
        for j in range(1, len(c) - 1):
            tris.append([c[0], c[j], c[j + 1]])
            owner.append(k)
    tri = mtri.Triangulation(pts[:, 0], pts[:, 1], tris)
    fields = [("det Q sign (-1 lost, 0 round-off)", cd.get("detq_sign"), "coolwarm"),
              ("q/p", cd.get("q_over_p"), "viridis"), ("deviatoric strain", np.array(dev), "magma")]
    fig, axes = plt.subplots(1, 4, figsize=(14.5, 5))
    # The step's incremental deviatoric strain on the reference mesh (where the bands are measured).
    ax = axes[3]
    inc = cd.get("eps_dev_increment")
    if inc is None:
        ax.set_axis_off()
    else:
        ref = mtri.Triangulation(m.points[:, 0], m.points[:, 1], tris)
        pc = ax.tripcolor(ref, facecolors=np.array([inc[k] for k in owner], dtype=float), cmap="magma", edgecolors="none")
        fig.colorbar(pc, ax=ax, shrink=0.7)
        box = (m.points[:, 0].min(), m.points[:, 0].max(), m.points[:, 1].min(), m.points[:, 1].max())
        for b in bands_of(d, step):
            draw_band(ax, b, box)
        ax.set_aspect("equal")
        ax.set_title("strain increment and bands, step %d" % step, fontsize=9)
    for ax, (name, val, cmap) in zip(axes, fields):
        if val is None:
            ax.set_axis_off()
            continue
        v = np.array([val[k] for k in owner], dtype=float)
        lim = dict(vmin=-1.0, vmax=1.0) if name.startswith("det Q") else {}
        pc = ax.tripcolor(tri, facecolors=np.nan_to_num(v, nan=0.0), cmap=cmap, edgecolors="none", **lim)
        fig.colorbar(pc, ax=ax, shrink=0.7)
        ax.set_aspect("equal")
        ax.set_title("%s, step %d" % (name, step), fontsize=9)
        if fl:
            ax.plot([fl["x"]], [fl["y"]], "k*", ms=12, label="first det Q < 0 (step %d)" % fl["step"])
            ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fe2_maps.png"), dpi=130)
    plt.close(fig)
    print("wrote %s and %s" % (os.path.join(out, "fe2_load.png"), os.path.join(out, "fe2_maps.png")))


if __name__ == "__main__":
    main()

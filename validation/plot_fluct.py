#!/usr/bin/env python3
"""Fluctuation maps (paper Fig. 10): the main-step displacement fluctuations of a tangent
evaluation, read from the VTU files that `femxdem rev` writes at tangent rows.

Usage: plot_fluct.py RUN_DIR [OUT_DIR]   (RUN_DIR holds fluct_*.vtu and path.csv)
"""
import glob
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import meshio  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import num, read_csv  # noqa: E402


def main():
    run = sys.argv[1]
    out = sys.argv[2] if len(sys.argv) > 2 else run
    os.makedirs(out, exist_ok=True)
    rows = read_csv(f"{run}/path.csv")
    for f in sorted(glob.glob(f"{run}/fluct_*.vtu")):
        row = int(os.path.basename(f)[6:10])
        m = meshio.read(f)
        x, d, r = m.points[:, :2], m.point_data["delta"][:, :2], m.point_data["radius"]
        fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=110)
        ax.scatter(x[:, 0], x[:, 1], s=(72 * 5.5 * r / (np.ptp(x[:, 0]) + 2 * r.max())) ** 2 * 3.0, c="0.85", lw=0)
        mag = np.linalg.norm(d, axis=1)
        q = ax.quiver(x[:, 0], x[:, 1], d[:, 0], d[:, 1], mag, cmap="viridis", angles="xy")
        fig.colorbar(q, ax=ax, shrink=0.7, label=r"$|\delta|$")
        a = rows[row]
        ax.set_title(f"main-step fluctuations, alpha = {num(a, 'alpha'):.3f}, det Q = {num(a, 'detq_min'):.3g}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.tight_layout()
        name = f"{out}/fluct_{row:04d}.png"
        fig.savefig(name)
        plt.close(fig)
        print("wrote", name)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Figures of the REV study (paper Figs. 3-5): mean q/p with a +-std band against strain.

Usage: plot_rev.py STUDY_DIR FIG_DIR
STUDY_DIR holds the ensemble folders written by validation/rev_study.sh: plc/, wlc/,
inertial/ and constant_area/, each with an ensemble.csv (femxdem ensemble).
"""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import column, read_csv  # noqa: E402

# The paper's path F = I + alpha*diag(0.2, -0.2): the axial strain is 0.2*alpha.
STRAIN_PER_ALPHA = 0.2


def groups(rows, key):
    out = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    return out


def band(ax, rows, label, color):
    x = [STRAIN_PER_ALPHA * a for a in column(rows, "alpha")]
    m = column(rows, "qp_mean")
    s = column(rows, "qp_std")
    ax.plot(x, m, color=color, label=label, lw=1.5)
    ax.fill_between(x, [a - b for a, b in zip(m, s)], [a + b for a, b in zip(m, s)], color=color, alpha=0.2, lw=0)


def figure(rows, key, title, fname, label_of):
    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=110)
    colors = plt.cm.viridis([0.0, 0.3, 0.55, 0.8, 0.95])
    for c, (k, g) in zip(colors, sorted(groups(rows, key).items(), key=lambda kv: float(kv[0]))):
        band(ax, g, label_of(k, g), c)
    ax.set_xlabel(r"axial strain $|\varepsilon_{yy}| = 0.2\,\alpha$")
    ax.set_ylabel(r"$q/p$  (mean $\pm$ std)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(fname)
    plt.close(fig)
    print("wrote", fname)


def main():
    study, figdir = sys.argv[1], sys.argv[2]
    os.makedirs(figdir, exist_ok=True)
    samples = lambda g: g[0]["samples"]  # noqa: E731
    if os.path.exists(f"{study}/plc/ensemble.csv"):
        figure(read_csv(f"{study}/plc/ensemble.csv"), "n", "Fig. 3: periodic cells (PLC), F = I + a diag(0.2,-0.2), I = 1e-3",
               f"{figdir}/fig3_plc_sizes.png", lambda k, g: f"N = {k} ({samples(g)} samples)")
    if os.path.exists(f"{study}/wlc/ensemble.csv"):
        figure(read_csv(f"{study}/wlc/ensemble.csv"), "n", "Fig. 4: rigid walls (WLC), F = I + a diag(0.2,-0.2), I = 1e-3",
               f"{figdir}/fig4_wlc_sizes.png", lambda k, g: f"N = {k} ({samples(g)} samples)")
    if os.path.exists(f"{study}/inertial/ensemble.csv"):
        rows = read_csv(f"{study}/inertial/ensemble.csv")
        n = rows[0]["n"]
        figure(rows, "inertial", f"Fig. 5: inertial number, N = {n}, PLC, F = I + a diag(0.2,-0.2)",
               f"{figdir}/fig5_inertial.png", lambda k, g: f"I = {float(k):.1e} ({samples(g)} samples)")
    # The paper's path against the truly constant-area one, same samples' sizes.
    if os.path.exists(f"{study}/constant_area/ensemble.csv") and os.path.exists(f"{study}/plc/ensemble.csv"):
        fig, ax = plt.subplots(figsize=(6, 4.2), dpi=110)
        ca = groups(read_csv(f"{study}/constant_area/ensemble.csv"), "n")
        pl = groups(read_csv(f"{study}/plc/ensemble.csv"), "n")
        for c, n in zip(["tab:blue", "tab:orange"], sorted(ca, key=float)[:2]):
            if n in pl:
                band(ax, pl[n], f"N = {n}: F = I + a diag(0.2,-0.2) (J = 1 - 0.04a^2)", c)
            x = [STRAIN_PER_ALPHA * a for a in column(ca[n], "alpha")]
            ax.plot(x, column(ca[n], "qp_mean"), "--", color=c, label=f"N = {n}: F = diag(l, 1/l) (J = 1)")
        ax.set_xlabel(r"$0.2\,\alpha$ ($\lambda = 1 + 0.2\alpha$)")
        ax.set_ylabel(r"$q/p$")
        ax.set_title("The paper's biaxial path against the constant-area one (PLC)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(f"{figdir}/paths_paper_vs_constant_area.png")
        plt.close(fig)
        print("wrote", f"{figdir}/paths_paper_vs_constant_area.png")


if __name__ == "__main__":
    main()

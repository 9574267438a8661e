#!/usr/bin/env python3
"""Helpers shared by the validation scripts: CSV reading, ensemble statistics, scene patching, timing.

A script in validation/ imports them, whatever the working directory, with

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import common  # noqa: E402

The study scripts (rev_study.sh, stability_study.sh) call two of them from the shell:

    python3 validation/common.py scene SRC.json OUT.json KEY=VALUE ...
        SRC with each KEY (a dotted path such as loading.alpha_end) set to VALUE, read as JSON
        (a string is quoted: 'tangent.kind="perturbation"'), written to OUT.
    python3 validation/common.py timed TIMINGS.csv NAME CMD [ARG ...]
        runs CMD; when it succeeds, appends "NAME,SECONDS" (wall clock, to the millisecond, commas in
        NAME made spaces) to TIMINGS.csv. Exits with CMD's exit code.
"""
import csv
import glob
import json
import math
import os
import subprocess
import sys
import time

NAN = float("nan")


# ---------------------------------------------------------------------------------------------- CSV
def read_csv(path):
    """The rows of a CSV with a header line (path.csv, ensemble.csv, ensemble_summary.csv, timings.csv)
    as dicts of strings, one per row."""
    with open(path) as f:
        return list(csv.DictReader(f))


def read_header(path):
    """The header line of a CSV, without its line ending."""
    with open(path) as f:
        return f.readline().strip()


def num(row, col):
    """row[col] as a float; an empty or missing field (path.csv leaves the tangent columns empty off the
    tangent rows, the wall stress in periodic cells) is NaN."""
    v = row.get(col, "")
    return float(v) if v not in ("", None) else NAN


def column(rows, col):
    """One column of `rows` as floats (empty fields NaN)."""
    return [num(r, col) for r in rows]


def onset_alpha(rows):
    """alpha of the first row of a path.csv with det Q <= 0 (min over N), NaN when there is none."""
    for r in rows:
        d = num(r, "detq_min")
        if d <= 0.0:
            return num(r, "alpha")
    return NAN


# ---------------------------------------------------------------------------------------------- ensembles
def size_of(path):
    """N of a file below an ensemble folder's N<n>/ (femxdem ensemble: DIR/N<n>/s<k>/...)."""
    return int(path.split("/N")[-1].split("/")[0])


def per_sample(d, name):
    """{N: [paths of the file `name` in each sample folder d/N<n>/s<k>/]}, in sorted order."""
    out = {}
    for f in sorted(glob.glob(f"{d}/N*/s*/{name}")):
        out.setdefault(size_of(f), []).append(f)
    return out


def sample_paths(d):
    """{N: [rows of each sample's path.csv]} for an ensemble folder."""
    return {n: [read_csv(f) for f in fs] for n, fs in per_sample(d, "path.csv").items()}


# ---------------------------------------------------------------------------------------------- statistics
def mean(xs):
    return sum(xs) / len(xs)


def mean_std(xs):
    """(mean, sample std with n - 1, n) over the values that are not NaN; (NaN, NaN, 0) for none, std 0 for one."""
    xs = [x for x in xs if x == x]
    n = len(xs)
    if n == 0:
        return NAN, NAN, 0
    m = sum(xs) / n
    s = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
    return m, s, n


def combined_se(a, b):
    """Standard error of the difference of two means, sqrt(s_a^2/n_a + s_b^2/n_b), from two mean_std results."""
    _, sa, na = a
    _, sb, nb = b
    return math.sqrt(sa * sa / na + sb * sb / nb)


# ---------------------------------------------------------------------------------------------- scenes
def load_scene(path):
    with open(path) as f:
        return json.load(f)


REMOVE = object()


def set_fields(d, fields):
    """Sets each dotted key of `fields` ({"loading.alpha_end": 0.1, ...}, in order) in the scene dict d;
    a missing last key is added at the end of its section; the value REMOVE deletes the key."""
    for key, value in fields.items():
        *sections, last = key.split(".")
        node = d
        for s in sections:
            node = node[s]
        if value is REMOVE:
            node.pop(last, None)
        else:
            node[last] = value
    return d


def write_scene(d, path):
    with open(path, "w") as f:
        json.dump(d, f, indent=1)
    return path


def patch_scene(src, out, fields):
    """The scene file `src` with `fields` set (see set_fields), written to `out`; returns out."""
    return write_scene(set_fields(load_scene(src), fields), out)


# ---------------------------------------------------------------------------------------------- timing
def cpu_model():
    """The CPU's model name (/proc/cpuinfo), for the line of a report that says where it was measured."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform
    return platform.machine()


def builds_of(d):
    """The femxdem builds that computed the run in folder d, in order (its run.json's `builds`;
    `(not recorded)` for a run whose manifest predates the record), or None without a run.json."""
    try:
        with open(os.path.join(d, "run.json")) as fh:
            return json.load(fh).get("builds") or ["(not recorded)"]
    except (OSError, ValueError):
        return None


def builds_text(named):
    """One sentence saying which femxdem builds computed the runs of {name: folder}, grouped by
    build, a run that more than one build computed named as such: a report made of runs reused
    from earlier builds says so."""
    groups = {}
    for name, d in named.items():
        b = builds_of(d)
        if b is not None:
            groups.setdefault(", then ".join(b), []).append(name)
    if not groups:
        return ""
    said = lambda b: b.replace("(not recorded)", "a build older than the record of builds")  # noqa: E731
    return "Builds that computed these runs (run.json `builds`, `femxdem --version`): " + "; ".join(
        "%s for %s" % (said(b), ", ".join(names)) for b, names in groups.items()) + "."


def run_timed(cmd, **kwargs):
    """Runs cmd (subprocess.call with kwargs); returns (exit code, wall seconds)."""
    t0 = time.time()
    rc = subprocess.call(cmd, **kwargs)
    return rc, time.time() - t0


def read_seconds(path):
    """The wall seconds a sample took (its seconds.txt, written by femxdem ensemble)."""
    with open(path) as f:
        return float(f.read())


def sample_seconds(d):
    """{N: [wall seconds of each sample]} for an ensemble folder."""
    return {n: [read_seconds(f) for f in fs] for n, fs in per_sample(d, "seconds.txt").items()}


def seconds_under(d):
    """Wall seconds of every sample anywhere below d (an --inertial ensemble nests them under I<I>/).
    Linked folders are not followed: a sample linked into another study's layout counts where it ran."""
    out = []
    for root, _, files in os.walk(d):
        if "seconds.txt" in files:
            out.append(read_seconds(os.path.join(root, "seconds.txt")))
    return out


def pyplot(log):
    """matplotlib's pyplot on the Agg backend, or None (after saying so through log) when
    matplotlib is missing: the studies then write their reports without figures."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log("matplotlib missing: no figures")
        return None
    return plt


def save_figure(plt, fig, path, files, dpi=110):
    """Lays out, writes and closes a figure; appends its path to files."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    files.append(path)


# ---------------------------------------------------------------------------------------------- shell entry
def _cli(argv):
    usage = ("usage: common.py scene SRC.json OUT.json KEY=JSON|-KEY ...\n"
             "       common.py timed TIMINGS.csv NAME CMD [ARG ...]")
    if len(argv) >= 3 and argv[0] == "scene":
        fields = {}
        for a in argv[3:]:
            if a.startswith("-") and "=" not in a:
                fields[a[1:]] = REMOVE
                continue
            key, sep, value = a.partition("=")
            if not sep:
                print("common.py scene: %r is not KEY=VALUE\n%s" % (a, usage), file=sys.stderr)
                return 2
            try:
                fields[key] = json.loads(value)
            except ValueError:
                print("common.py scene: the value of %s is not JSON: %r (quote a string)" % (key, value),
                      file=sys.stderr)
                return 2
        patch_scene(argv[1], argv[2], fields)
        return 0
    if len(argv) >= 4 and argv[0] == "timed":
        rc, secs = run_timed(argv[3:])
        if rc == 0:
            ms = int(secs * 1000)
            with open(argv[1], "a") as f:
                f.write("%s,%d.%03d\n" % (argv[2].replace(",", " "), ms // 1000, ms % 1000))
        return rc
    print(usage, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_cli(sys.argv[1:]))

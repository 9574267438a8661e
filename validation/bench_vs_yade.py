#!/usr/bin/env python3
"""femxdem against YADE per particle-step, on the same REVs, in one run.

    python validation/bench_vs_yade.py [--quick] [--reps R]

For each size (N = 400, 1024, 3025, 10000; --quick: 400 only) femxdem prepares one periodic packing
(seed 1, the default scene's law and preparation; cached in validation/out/bench_vs_yade/packings,
an input, not a result). Then, one thread each, alternately R times (default 2) so that the machine's
drift hits both codes alike:
  - YADE runs the paper's biaxial path from that packing with velGrad held and no Python per step
    (`yade_scripts/rev_periodic.py --bench`, the engines alone);
  - femxdem runs the same path from the same packing (`femxdem bench --packing`, the strain-controlled
    stage: the whole step, timed in-process).
The minimum of the R timings of each code is compared. Finally femxdem's ensemble throughput on 2
threads against 1 (4 samples of N = 400, the same scene).

Prints a table and, as its last line, `speedup_vs_yade_N3025=<x>` (`speedup_vs_yade_N400=<x>` with
--quick). These are benchmark figures, not tests: the machine is shared and noisy, which is why the
two codes alternate and the ratio is taken in the same run.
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
OUT = os.path.join(ROOT, "validation", "out", "bench_vs_yade")
# Steps timed per size: each timing lasts seconds, not milliseconds, for both codes.
STEPS = {400: 6000, 1024: 4000, 3025: 3000, 10000: 1500}
ONE = dict(os.environ, RAYON_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def log(msg):
    print("bench_vs_yade: " + msg, file=sys.stderr, flush=True)


def packing(n):
    """femxdem's packing of n discs (seed 1), prepared once."""
    path = os.path.join(OUT, "packings", "periodic_N%d_s1.json" % n)
    if not os.path.isfile(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
        log("preparing N = %d" % n)
        tmp = path + ".part"
        r = subprocess.run([BIN, "prepare", "--n", str(n), "--seed", "1", "--out", tmp], env=ONE,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError("femxdem prepare N=%d failed: %s" % (n, r.stderr.strip()[-300:]))
        os.replace(tmp, path)
    return path


def scene(n, pk):
    """The default biaxial scene on packing pk (YADE reads the path, law and rate from it)."""
    s = common.load_scene(os.path.join(ROOT, "examples", "biaxial_isochoric_400.json"))
    s["sample"]["n"] = n
    s["packing"] = os.path.abspath(pk)
    return common.write_scene(s, os.path.join(OUT, "scene_N%d.json" % n))


def yade_ns(scene_path, steps):
    r = subprocess.run([shutil.which("yade"), "-n", "-j1", "-x", os.path.join(ROOT, "yade_scripts", "rev_periodic.py"),
                        "--bench", scene_path, str(steps)], cwd=ROOT, env=ONE, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL)
    rows = [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not rows:
        raise RuntimeError("YADE bench failed (exit %d): %s" % (r.returncode, r.stderr.strip()[-300:]))
    return rows[0]["ns_per_particle_step"]


def femxdem_ns(pk, steps):
    r = subprocess.run([BIN, "bench", "--packing", pk, "--steps", str(steps), "--json"], env=ONE,
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError("femxdem bench failed (exit %d): %s" % (r.returncode, r.stderr.strip()[-300:]))
    row = [x for x in json.loads(r.stdout) if x["stage"] == "strain"][0]
    return row["ns_per_particle_step"], row


def ensemble_throughput():
    """Wall time of a 4-sample N = 400 ensemble (preparation and a 5 % path) on 1 and 2 threads."""
    s = common.load_scene(os.path.join(ROOT, "examples", "biaxial_isochoric_400.json"))
    s["loading"]["alpha_end"] = 0.05
    sc = common.write_scene(s, os.path.join(OUT, "ensemble_scene.json"))
    res = {}
    for threads in (1, 2):
        d = os.path.join(OUT, "ensemble_t%d" % threads)
        shutil.rmtree(d, ignore_errors=True)
        t0 = time.time()
        r = subprocess.run([BIN, "ensemble", sc, "--sizes", "400", "--samples", "4", "--out", d],
                           env=dict(ONE, RAYON_NUM_THREADS=str(threads)), capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError("femxdem ensemble failed: %s" % r.stderr.strip()[-300:])
        res[threads] = time.time() - t0
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 400 only")
    ap.add_argument("--reps", type=int, default=4, help="alternating timings per code and size (min taken: these machines are noisy)")
    args = ap.parse_args()
    if args.reps < 1:
        print("bench_vs_yade: --reps must be >= 1 (got %d)" % args.reps, file=sys.stderr)
        return 2
    if not os.path.isfile(BIN):
        print("bench_vs_yade: no %s (cargo build --release)" % BIN, file=sys.stderr)
        return 1
    if not shutil.which("yade"):
        print("bench_vs_yade: yade is not installed (scripts/install_deps.sh)", file=sys.stderr)
        return 1
    os.makedirs(OUT, exist_ok=True)
    sizes = [400] if args.quick else [400, 1024, 3025, 10000]
    rows = []
    t_start = time.time()
    for n in sizes:
        pk = packing(n)
        sc = scene(n, pk)
        y, f, extra = [], [], None
        for rep in range(args.reps):
            y.append(yade_ns(sc, STEPS[n]))
            fx, extra = femxdem_ns(pk, STEPS[n])
            f.append(fx)
            log("N = %d, rep %d: YADE %.1f, femxdem %.1f ns/particle-step" % (n, rep + 1, y[-1], f[-1]))
        rows.append((n, min(y), min(f), extra))
    ens = ensemble_throughput()
    print("one thread each, the same packing and path; min of %d alternating timings; %d steps per timing"
          % (args.reps, STEPS[sizes[0]]) if args.quick else
          "one thread each, the same packing and path; min of %d alternating timings; steps per timing %s"
          % (args.reps, {n: STEPS[n] for n in sizes}))
    print("%7s %12s %12s %8s %10s %8s  %s" % ("N", "YADE ns/ps", "femxdem", "ratio", "contacts", "B/disc",
                                            "femxdem predict/neigh/forces/correct+predict/control"))
    for n, y, f, e in rows:
        share = "/".join("%.0f%%" % (100 * x) for x in e["stage_share"])
        print("%7d %12.1f %12.1f %8.1f %10.0f %8.0f  %s" % (n, y, f, y / f, e["mean_contacts"],
                                                          e["state_bytes_per_disc"], share))
    print("femxdem ensemble (4 samples of N = 400, preparation + 5 %% path): 1 thread %.1f s, 2 threads %.1f s, "
          "speedup %.2f" % (ens[1], ens[2], ens[1] / ens[2]))
    print("bench_vs_yade: %.0f s in all" % (time.time() - t_start))
    key = 3025 if not args.quick else 400
    r = [y / f for n, y, f, _ in rows if n == key][0]
    print("speedup_vs_yade_N%d=%.2f" % (key, r))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except RuntimeError as e:
        print("bench_vs_yade: %s" % e, file=sys.stderr)
        sys.exit(1)

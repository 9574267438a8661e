"""A Python-driven dolfinx FE² run that saves its batch: killed at any instant —
by SIGKILL between steps, during femxdem's save of the REV batch, during the driver's own
state and index writes — and resumed with ``--resume``, it writes the files of an uninterrupted
run, bit for bit (wall times aside); also under ``mpirun -n 2``. The faults are injected at an
exact write with ``FEMXDEM_FAULT=kill:FILE[:N]``."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "fenics", "shear_fe2.py")
PROBLEM = os.path.join(ROOT, "validation", "problems", "fe2_shear_small.json")


def command(out, cache, resume=False, ranks=1):
    cmd = [sys.executable, SCRIPT, PROBLEM, "--out", str(out), "--cache", str(cache)]
    if resume:
        cmd.append("--resume")
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
    return cmd


def env(fault=None):
    # mpirun runs as root in the CI container only with these.
    e = dict(os.environ, OMP_NUM_THREADS="1", RAYON_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
             OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    e.pop("FEMXDEM_FAULT", None)
    if fault:
        e["FEMXDEM_FAULT"] = fault
    return e


def results(out):
    with open(os.path.join(out, "reaction.csv")) as fh:
        reaction = [line.rsplit(",", 1)[0] for line in fh.read().splitlines()]
    with open(os.path.join(out, "gauss.csv")) as fh:
        return reaction, fh.read()


def reference(tmp, ranks):
    out = tmp / f"ref{ranks}"
    r = subprocess.run(command(out, tmp / "packings", ranks=ranks), env=env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not os.path.exists(out / "checkpoint"), "a finished run removes its checkpoint"
    return results(out)


def resume_and_compare(out, tmp, want, ranks=1):
    assert os.path.isfile(out / "checkpoint" / "checkpoint.json"), "the killed run left no checkpoint"
    r = subprocess.run(command(out, tmp / "packings", resume=True, ranks=ranks), env=env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resumed after load step" in r.stderr
    assert results(out) == want


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    return tmp_path_factory.mktemp("dolfinx_resume")


@pytest.mark.parametrize("fault", ["kill:step2.rank0.batch", "kill:step1.rank0.npz", "kill:checkpoint.json:3"])
def test_killed_in_a_checkpoint_write_resumes_to_the_same_files(tmp, fault):
    want = reference(tmp, 1)
    out = tmp / fault.replace(":", "_")
    r = subprocess.run(command(out, tmp / "packings"), env=env(fault), capture_output=True, text=True, timeout=600)
    assert r.returncode < 0, f"{fault}: the process must have been killed: {r.returncode} {r.stderr[-1000:]}"
    resume_and_compare(out, tmp, want)


def test_sigkill_between_steps_resumes_to_the_same_files(tmp):
    want = reference(tmp, 1)
    out = tmp / "sigkill"
    child = subprocess.Popen(command(out, tmp / "packings"), env=env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    rows = lambda: open(out / "reaction.csv").read().count("\n") if os.path.isfile(out / "reaction.csv") else 0
    t0 = time.time()
    # Killed once step 2's reaction rows are written (header, step 0, 1 and 2: 3 tags each).
    while rows() < 7 and time.time() - t0 < 300 and child.poll() is None:
        time.sleep(0.002)
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert child.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    resume_and_compare(out, tmp, want)


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="no mpirun")
def test_two_ranks_one_killed_in_its_batch_save_resume_to_the_same_files(tmp):
    want = reference(tmp, 2)
    out = tmp / "mpi"
    r = subprocess.run(command(out, tmp / "packings", ranks=2), env=env("kill:step2.rank1.batch"),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode != 0
    resume_and_compare(out, tmp, want, ranks=2)


def test_a_checkpoint_of_another_problem_is_refused(tmp):
    reference(tmp, 1)
    out = tmp / "other"
    r = subprocess.run(command(out, tmp / "packings"), env=env("kill:checkpoint.json:2"), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode < 0
    import json
    with open(out / "checkpoint" / "checkpoint.json") as fh:
        doc = json.load(fh)
    doc["key"] = "0" * 64
    with open(out / "checkpoint" / "checkpoint.json", "w") as fh:
        json.dump(doc, fh)
    r = subprocess.run(command(out, tmp / "packings", resume=True), env=env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode != 0 and "another problem" in r.stderr, r.stderr[-1000:]
    assert "Traceback" not in r.stderr or "InputError" in r.stderr

"""validation/adaptive_study.py reads a failed run's message into the step it stopped at and the residuals
its Newton stalled at (the `tight` run's finding)."""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "validation"))
import adaptive_study  # noqa: E402


def test_failure_of_reads_femxdem_message():
    msg = ("femxdem: runtime failure: load step 7 of 24 failed from λ = 0.279622 (towards λ = 0.291667): the "
           "increment was cut to 0.000041 (0.0009765625 of the nominal 0.041667) and still failed: not settled: "
           "Newton at λ = 0.279663: no convergence in 3 iteration(s) (residuals 3.223e-2, 2.542e-1, 4.761e-2; "
           "asked for 3.000e-2); the last good checkpoint, after load step 6, is kept in out/checkpoint.bin")
    f = adaptive_study.failure_of(msg)
    assert f == dict(step=7, steps=24, cut=0.0009765625, residual_min=0.03223, residual_max=0.2542, asked=0.03)
    assert adaptive_study.failure_of("femxdem: runtime failure: a full disk") == dict(
        step=None, steps=None, cut=None, residual_min=None, residual_max=None, asked=None)


def test_builds_text_groups_runs_by_the_builds_that_computed_them(tmp_path):
    """The reports' line on provenance: runs grouped by their run.json `builds`, a run continued by a
    second build named with both, one whose manifest predates the record said to be, a folder without
    a run left out."""
    import json
    import common
    for name, builds in (("a", ["0.1.0 (aaa)"]), ("b", ["0.1.0 (aaa)"]), ("c", ["0.1.0 (aaa)", "0.1.0 (bbb)"]),
                         ("d", None)):
        os.makedirs(tmp_path / name)
        run = {"format": "femxdem-run-1"} | ({"builds": builds} if builds else {})
        (tmp_path / name / "run.json").write_text(json.dumps(run))
    os.makedirs(tmp_path / "e")
    text = common.builds_text({n: str(tmp_path / n) for n in "abcde"})
    assert text == ("Builds that computed these runs (run.json `builds`, `femxdem --version`): 0.1.0 (aaa) for a, b; "
                    "0.1.0 (aaa), then 0.1.0 (bbb) for c; a build older than the record of builds for d.")
    assert common.builds_text({"e": str(tmp_path / "e")}) == ""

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


def test_paper_finer_is_the_band_problem_at_8x16_with_400_disc_revs_and_60_steps():
    """The full study runs the paper's finer setting: the band study's problem on 8 x 16 Q8 elements with
    400-disc REVs and 60 of its load steps (the same increment), `full` and `adaptive` only, on 2 threads;
    the quick study does not."""
    import json
    full = adaptive_study.problems(False)
    assert "paper_finer" not in adaptive_study.problems(True)
    p, equilibrium, what = full["paper_finer"]
    band = json.load(open(os.path.join(ROOT, "examples", "fe2_localization.json")))
    assert equilibrium and "400-disc" in what
    assert p["mesh"]["rectangle"]["cells"] == [8, 16] and p["material"]["rev"]["sample"]["n"] == 400
    top = lambda q: [d for d in q["dirichlet"] if d.get("on") == "top"][0]["uy"]  # noqa: E731
    assert p["steps"] == 60 and abs(top(p) / 60 - top(band) / band["steps"]) < 1e-15
    assert p["material"]["rev"]["protocol"] == "equilibrium" and "adaptive" not in p["material"]["rev"]
    runs = adaptive_study.variants(p, True, adaptive_study.OPTIONS["paper_finer"]["variants"])
    assert list(runs) == ["full", "adaptive"] and runs["adaptive"]["material"]["rev"]["adaptive"] == {}
    assert adaptive_study.OPTIONS["paper_finer"]["threads"] == 2

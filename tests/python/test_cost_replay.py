"""validation/cost_replay.py: its classes and oracle ratios on exact synthetic paths, and a replay of a
small FE² run that reproduces the run's P bit for bit, is reused only while the run is unchanged, and
refuses a run it does not reproduce."""

import json
import os
import sys

import numpy as np
import pytest

import femxdem

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "validation"))
import cost_replay  # noqa: E402


def test_classes_and_oracle_ratios():
    # Three points over four steps: one loads steadily, one unloads at step 2 and reloads at step 3, one
    # loses its contact network at step 3.
    p = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 0.0]])
    q = np.array([[0.0, 0.0, 0.0], [0.2, 0.3, 0.2], [0.3, 0.1, 0.3], [0.4, 0.2, 0.0]])
    gas, unloading = cost_replay.classify(p, q)
    assert gas.tolist() == [[False] * 3, [False] * 3, [False, False, True]]
    assert unloading.tolist() == [[False] * 3, [False, True, False], [False] * 3]
    cost = np.array([[100, 100, 100], [100, 40, 100], [100, 60, 300]]) * 10
    unsettled = cost == 3000
    s = cost_replay.split(cost, unsettled, np.zeros((3, 3)), p, q, 10)
    total = cost.sum()
    assert s["particle_steps"] == total and s["evaluations"] == 9
    c = s["classes"]
    assert c["elastic"]["particle_steps"] == pytest.approx(400 / total)
    assert c["elastic"]["oracle_ratio"] == pytest.approx(total / (total - 400))
    assert c["loading"]["evaluations"] == pytest.approx(7 / 9)
    assert c["unloading"]["mean_steps"] == pytest.approx(40.0)
    assert c["unsettled"]["evaluations"] == pytest.approx(1 / 9) and c["gas"]["particle_steps"] == pytest.approx(3000 / total)
    assert c["settled"]["oracle_ratio"] == pytest.approx(total / 3000)
    assert s["drive_share"] == 0.0


def test_replay_reproduces_and_refuses_a_changed_run(tmp_path):
    prob = json.load(open(os.path.join(ROOT, "examples", "fe2_localization.json")))
    prob["mesh"]["rectangle"]["cells"] = [1, 2]
    prob["material"]["rev"]["sample"]["n"] = 40
    prob["material"]["rev"].pop("weak_zones")
    prob["steps"], prob["output_every"] = 3, 0
    prob["dirichlet"][2]["uy"] = -0.006
    run = str(tmp_path / "run")
    femxdem.run_fe2(prob, run, threads=1)
    r = cost_replay.measure(run, log=lambda s: None)
    assert r["points"] == 8 and r["steps"] == 3 and r["evaluations"] == 24
    shares = sum(r["classes"][k]["particle_steps"] for k in ("settled", "unsettled"))
    assert shares == pytest.approx(1.0) and 0.0 < r["drive_share"] < 1.0
    assert cost_replay.measure(run, log=lambda s: None)["replay_s"] == r["replay_s"]  # reused
    # One P changed in gauss.csv: the key no longer holds, and the replay refuses a run it is not.
    g = os.path.join(run, "gauss.csv")
    rows = open(g).read().splitlines()
    head = rows[0].split(",")
    last = rows[-1].split(",")
    last[head.index("P11")] = repr(float(last[head.index("P11")]) * (1 + 1e-9))
    rows[-1] = ",".join(last)
    open(g, "w").write("\n".join(rows) + "\n")
    with pytest.raises(SystemExit, match="the replay is not that run"):
        cost_replay.measure(run, log=lambda s: None)

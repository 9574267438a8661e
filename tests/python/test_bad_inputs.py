"""The bad-input corpus (examples/bad, one case a file) through the Python API:
every scene raises femxdem.InputError (a ValueError) from ``run_rev``, every FE² problem from
``gauss_points`` (which checks a problem as ``femxdem fe2`` does before any work), naming the
field the CLI names; no panic crosses into Python."""

import glob
import json
import os
import re

import pytest

import femxdem

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FILES = sorted(glob.glob(os.path.join(ROOT, "examples", "bad", "*.json")))


def cli_names():
    """The field each bad scene must name, from the CLI test's table (one source for both)."""
    with open(os.path.join(ROOT, "tests", "cli.rs")) as fh:
        text = fh.read()
    return dict(re.findall(r'\(\s*"([\w\-./]+\.json)",\s*"([^"]+)"\s*\)', text))


NAMES = cli_names()


def test_the_corpus_is_large():
    assert len(FILES) >= 60


@pytest.mark.parametrize("path", FILES, ids=[os.path.basename(f) for f in FILES])
def test_each_bad_input_raises_an_input_error_naming_the_field(path, tmp_path):
    with open(path, encoding="utf-8", errors="replace") as fh:
        text = fh.read()
    problem = '"mesh"' in text
    with pytest.raises(femxdem.InputError) as err:
        if problem:
            femxdem.gauss_points(path)
        else:
            femxdem.run_rev(path, str(tmp_path / "out"))
    assert isinstance(err.value, ValueError)
    msg = str(err.value)
    assert "panicked" not in msg
    if problem:
        try:
            names = json.loads(text)["description"].split("names: ")[1].rstrip(".")
        except (ValueError, KeyError, IndexError):
            names = None
    else:
        names = NAMES.get(os.path.basename(path))
    if names:
        assert names in msg, f"{os.path.basename(path)}: must name `{names}`: {msg}"

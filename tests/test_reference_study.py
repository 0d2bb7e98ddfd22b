"""A stored reference study: a refactor of the pipeline or the kernels must leave its results as
they were.

tests/data/reference_study/summaries.json holds every summary of a run of reference.toml
(12 runs: two speeds, two ballast stiffness ratios, three realisations per cell, so the batched
path runs them), written by make_reference.py with the code of 2026-12-15 (main after the
kernel's per-step work was cut, every record bit-identical to before). This is a regression
contract like the definition-hash one (test_study_contract.py), not a physics check: the
physics is checked against closed forms and the reference solver elsewhere. A deliberate change
of the numbers rewrites summaries.json with make_reference.py and says so in its commit.

The tolerance is 1e-9 of each variable's largest value: the same machine gives the same bits,
but another CPU may order floating-point sums differently (SIMD width, FMA).
"""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

REFERENCE = Path(__file__).resolve().parent / "data" / "reference_study"
TOLERANCE = 1e-9


def _make_reference():
    spec = importlib.util.spec_from_file_location("make_reference", REFERENCE / "make_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fresh_and_stored(tmp_path_factory):
    make = _make_reference()
    fresh = make.summaries(make.run_reference(tmp_path_factory.mktemp("reference_study")))
    stored = json.loads((REFERENCE / "summaries.json").read_text())
    return fresh, stored


def test_reference_study__has_every_stored_variable_on_the_same_grid(fresh_and_stored):
    fresh, stored = fresh_and_stored
    assert fresh["_coords"] == stored["_coords"]
    missing = sorted(set(stored) - set(fresh))
    assert missing == []
    for name in stored:
        if name != "_coords":
            assert fresh[name]["dims"] == stored[name]["dims"], name


def test_reference_study__reproduces_every_stored_summary(fresh_and_stored):
    fresh, stored = fresh_and_stored
    checked = 0
    for name, reference in stored.items():
        if name == "_coords":
            continue
        old = np.asarray(reference["values"], float)
        new = np.asarray(fresh[name]["values"], float)
        assert new.shape == old.shape, name
        assert np.array_equal(np.isnan(new), np.isnan(old)), name
        scale = np.nanmax(np.abs(old)) if np.isfinite(old).any() else 0.0
        deviation = np.nanmax(np.abs(new - old)) if np.isfinite(old).any() else 0.0
        assert deviation <= TOLERANCE * max(scale, 1e-300), (name, deviation, scale)
        checked += 1
    assert checked >= 15                    # forces, DAF, displacements, accelerations, status


def test_reference_study__the_check_fails_on_a_changed_value(fresh_and_stored):
    """The comparison itself: a DAF changed in its 8th digit is caught."""
    fresh, stored = fresh_and_stored
    changed = np.asarray(stored["dynamic_amplification"]["values"], float)
    changed.flat[0] *= 1 + 1e-8
    new = np.asarray(fresh["dynamic_amplification"]["values"], float)
    assert np.nanmax(np.abs(new - changed)) > TOLERANCE * np.nanmax(np.abs(changed))

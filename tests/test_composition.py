"""Every combination composes or is refused for a stated reason (issue 29 item 6): a
small subset of experiments/composition.py's cells, every value of every axis at least
once, each run as a user runs it (`python -m jaxvcs ...` in a fresh process). A cell
valid by physics and scope runs (exit 0, no NaN); a cell invalid by them (a pose task on
the 2-joint arm, the adaptive Jacobian law off the SCARA's position task) is refused in
one `error:` line that says why; none is broken (traceback, exit 1, NaN)."""

from __future__ import annotations

import os

import pytest

from experiments import composition

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CELLS = [
    # robot, space, controller, loop, drive, command; the words a refusal must name
    (("scara", "position", "legendre", "sampled", "friction", "montecarlo"), None),
    (("planar2", "planar", "plugin", "continuous", "current_limit", "montecarlo"), None),
    (("planar2", "pose", "conventional", "continuous", "none", "bound"), ("pose", "joints")),
    (("ur5e", "position", "adaptive_jacobian", "continuous", "friction", "tune"),
     ("adaptive_jacobian", "SCARA")),
    (("panda", "planar", "adaptive_jacobian", "sampled", "none", "montecarlo"),
     ("adaptive_jacobian", "SCARA")),
]


def test_the_subset_covers_every_value_of_every_axis():
    for i, axis in enumerate(composition.AXES):
        assert {c[i] for c, _ in CELLS} == set(composition.AXES[axis]), axis


def test_the_pairwise_set_covers_every_pair():
    cells = composition.pairwise_cells()
    names = list(composition.AXES)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            got = {(c[names[a]], c[names[b]]) for c in cells}
            assert len(got) == len(composition.AXES[names[a]]) * len(
                composition.AXES[names[b]]), (names[a], names[b])


@pytest.mark.parametrize("values, words", CELLS, ids=["-".join(c) for c, _ in CELLS])
@pytest.mark.slow
def test_a_cell_runs_or_is_refused_in_one_line(values, words, tmp_path):
    cell = dict(zip(composition.AXES, values))
    assert bool(composition.expected_refusal(cell)) == (words is not None)
    r = composition.run_cell(cell, ROOT, str(tmp_path), timeout=900)
    assert r["cls"] != "broken", r
    if words is None:
        assert r["cls"] == "ok", r
    else:
        assert r["cls"] == "refused", r
        assert "\n" not in r["line"]
        for w in words:
            assert w.lower() in r["line"].lower(), r["line"]

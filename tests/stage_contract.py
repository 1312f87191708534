"""Reusable contract checks every streaming stage must pass (design.md §3).

Use :func:`check_stage_contract` from a hypothesis test: any split of the input into chunks
gives exactly the whole-input output; ``reset()`` restores the initial behaviour; ``clone()``
and ``repr()`` work; ``snapshot()``/``restore()`` resume exactly.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np
from hypothesis import strategies as st

from maglev_spd.stage import Outputs, Stage, concat_outputs


@st.composite
def split_points(draw: st.DrawFn, n: int, max_splits: int = 8) -> list[int]:
    """Sorted split indices in [0, n] (empty chunks allowed)."""
    k = draw(st.integers(0, max_splits))
    pts = draw(st.lists(st.integers(0, n), min_size=k, max_size=k))
    return sorted(pts)


def run_chunked(stage: Stage, inputs: Sequence[np.ndarray], splits: Sequence[int]) -> Outputs:
    """Feed ``inputs`` to ``stage`` in chunks cut at ``splits``."""
    n = len(inputs[0])
    edges = [0, *splits, n]
    parts = [stage.process(*[a[lo:hi] for a in inputs]) for lo, hi in itertools.pairwise(edges)]
    return concat_outputs(parts)


def assert_outputs_equal(a: Outputs, b: Outputs) -> None:
    assert a.keys() == b.keys(), (a.keys(), b.keys())
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"output {key!r}")


def check_stage_contract(
    make: Callable[[], Stage], inputs: Sequence[np.ndarray], splits: Sequence[int]
) -> None:
    """Assert the streaming contract for the stage built by ``make`` on ``inputs``."""
    whole = make().process(*inputs)
    stage = make()
    chunked = run_chunked(stage, inputs, splits)
    assert_outputs_equal(whole, chunked)
    # reset() restores the initial behaviour
    stage.reset()
    assert_outputs_equal(whole, stage.process(*inputs))
    # clone() gives a fresh stage with the same parameters; repr names the class
    clone = stage.clone()
    assert repr(clone) == repr(stage)
    assert_outputs_equal(whole, clone.process(*inputs))
    # snapshot()/restore() resume exactly from the middle
    n = len(inputs[0])
    mid = splits[len(splits) // 2] if splits else n // 2
    s2 = make()
    first = s2.process(*[a[:mid] for a in inputs])
    snap = s2.snapshot()
    s2.process(*[a[mid:] for a in inputs])  # advance, then rewind
    s2.restore(snap)
    rest = s2.process(*[a[mid:] for a in inputs])
    assert_outputs_equal(whole, concat_outputs([first, rest]))

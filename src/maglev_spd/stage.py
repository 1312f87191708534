"""The streaming-stage contract (design.md §3).

A stage turns blocks of samples into blocks of outputs, carrying its state explicitly
between calls, so that batch processing is one block and a live system feeds 10–20 ms
blocks through the very same code. Every stage:

- stores its constructor arguments under their own names (so :meth:`Stage.clone` works);
- keeps all running state as numpy arrays in ``self._state`` (so :meth:`Stage.snapshot`
  and :meth:`Stage.restore` are exact and cheap);
- returns a ``dict`` of 1-D arrays from :meth:`Stage.process`: per-sample outputs have the
  block's length, event outputs any length, and concatenating the outputs of consecutive
  blocks equals the output of one call on the concatenated input;
- documents its latency in samples (:attr:`Stage.latency_samples`): the output at input
  sample ``n`` depends on inputs up to ``n`` and describes input sample ``n - latency``.

Examples
--------
>>> import numpy as np
>>> class Sum(Stage):
...     def _reset(self):
...         self._state = {"total": np.zeros(1)}
...     def process(self, x):
...         y = self._state["total"][0] + np.cumsum(x)
...         self._state["total"][0] = y[-1] if len(y) else self._state["total"][0]
...         return {"y": y}
>>> s = Sum()
>>> s.process(np.ones(3))["y"].tolist(), s.process(np.ones(2))["y"].tolist()
([1.0, 2.0, 3.0], [4.0, 5.0])
"""

from __future__ import annotations

import copy
import inspect
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from maglev_spd.errors import InputError

__all__ = ["Outputs", "Stage", "concat_outputs"]

Outputs = dict[str, np.ndarray]


class Stage(ABC):
    """Base class of every streaming stage."""

    #: Latency in samples between an input and the output that describes it.
    latency_samples: int = 0

    _state: dict[str, np.ndarray]

    def __init__(self) -> None:
        self._reset()

    @abstractmethod
    def _reset(self) -> None:
        """Create the initial ``self._state``."""

    @abstractmethod
    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block; returns per-sample and event outputs."""

    def _substages(self) -> dict[str, Stage]:
        """The stages this one is built from, by name; their state is part of its
        snapshot and they are reset with it. Composite stages override this."""
        return {}

    def reset(self) -> None:
        """Forget all history: the next block is processed as if it were the first."""
        for sub in self._substages().values():
            sub.reset()
        self._reset()

    def snapshot(self) -> dict[str, np.ndarray]:
        """A copy of the running state, sub-stages' under ``name.`` (see :meth:`restore`)."""
        snap = {k: np.array(v, copy=True) for k, v in self._state.items()}
        for name, sub in self._substages().items():
            snap.update({f"{name}.{k}": v for k, v in sub.snapshot().items()})
        return snap

    def restore(self, snapshot: dict[str, np.ndarray]) -> None:
        """Continue from a state taken with :meth:`snapshot`.

        Every state array the snapshot shares with the stage must have the stage's own
        shape and dtype (a snapshot from another version of a stage whose compiled kernel
        indexes its state arrays would run past their ends): otherwise
        :class:`~maglev_spd.errors.InputError` names the key.
        """
        subs = self._substages()
        own = {k: v for k, v in snapshot.items() if k.split(".", 1)[0] not in subs}
        for k, v in own.items():
            want = self._state.get(k)  # a stage may add keys as it runs: only shared ones
            got = np.asarray(v)
            if isinstance(want, np.ndarray) and (
                got.shape != want.shape or got.dtype != want.dtype
            ):
                raise InputError(
                    f"{type(self).__name__}.restore: state {k!r} has shape {got.shape} "
                    f"{got.dtype}, expected {want.shape} {want.dtype} (a snapshot of "
                    "another version?)"
                )
        self._state = {k: np.array(v, copy=True) for k, v in own.items()}
        for name, sub in subs.items():
            pre = name + "."
            sub.restore({k[len(pre) :]: v for k, v in snapshot.items() if k.startswith(pre)})

    def _get_params(self) -> dict[str, Any]:
        sig = inspect.signature(type(self).__init__)
        return {
            name: getattr(self, name)
            for name in sig.parameters
            if name != "self" and hasattr(self, name)
        }

    def clone(self) -> Stage:
        """A new stage with the same parameters and a fresh state."""
        return type(self)(**copy.deepcopy(self._get_params()))

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self._get_params().items())
        return f"{type(self).__name__}({params})"


def concat_outputs(parts: list[Outputs]) -> Outputs:
    """Concatenate the outputs of consecutive blocks, key by key."""
    if not parts:
        return {}
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

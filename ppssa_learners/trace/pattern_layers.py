"""Every ordering arbitrated in every activation pattern seen, kept once per process and ``(n, m)``
for the trace learners (``trace`` and ``trace-eb`` read the same store)."""

from __future__ import annotations

import numpy as np

from ppssa_envs.core.orderings import all_orderings
from ppssa_envs.core.ppssa import arbitrate_patterns

__all__ = ["PatternLayers"]


class PatternLayers:
    """Every ordering of ``m`` out of ``n`` (``all_orderings(n, m)``, (K, m)) arbitrated in every
    activation pattern seen, by pattern key: the controlling layer ``ctrl``, the controlling
    behaviour ``top`` (-1: none) and the FO cell ``entry`` a record credits by (23)/(24) (-1: none),
    as (K, U) int32 columns. A pattern is arbitrated once, when first seen by any learner of this
    ``(n, m)`` in the process (a pure function of the pattern; arbitration is column by column, so
    the columns are what arbitrating all patterns at once gives). At most ``2^n`` columns."""

    _shared: dict[tuple[int, int], "PatternLayers"] = {}

    @classmethod
    def of(cls, n: int, m: int) -> "PatternLayers":
        if (n, m) not in cls._shared:
            cls._shared[(n, m)] = cls(all_orderings(n, m), n)
        return cls._shared[(n, m)]

    def __init__(self, orderings: np.ndarray, n: int) -> None:
        self.orderings, self.n = orderings, n
        self.column: dict[int, int] = {}  # pattern key -> its column
        empty = np.zeros((orderings.shape[0], 0), dtype=np.int32)  # int32: every index fits
        self.ctrl, self.top, self.entry = empty, empty, empty

    def at(self, keys: np.ndarray) -> np.ndarray:
        """The columns of pattern ``keys`` (arbitrating those not seen before)."""
        keys = np.asarray(keys).tolist()
        new = list(dict.fromkeys(k for k in keys if k not in self.column))
        if new:
            bits = ((np.array(new, dtype=np.int64)[:, None] >> np.arange(self.n)) & 1).astype(bool)
            ctrl, nxt = arbitrate_patterns(self.orderings, bits)
            top = np.where(ctrl >= 0, np.take_along_axis(self.orderings, np.maximum(ctrl, 0), axis=1), -1)
            below = np.where(nxt >= 0, np.take_along_axis(self.orderings, np.maximum(nxt, 0), axis=1) + 1, 0)
            entry = np.where(ctrl >= 0, top * (self.n + 1) + below, -1)
            self.column.update((k, self.ctrl.shape[1] + i) for i, k in enumerate(new))
            self.ctrl = np.concatenate([self.ctrl, ctrl.astype(np.int32)], axis=1)
            self.top = np.concatenate([self.top, top.astype(np.int32)], axis=1)
            self.entry = np.concatenate([self.entry, entry.astype(np.int32)], axis=1)
        return np.array([self.column[k] for k in keys], dtype=np.int64)

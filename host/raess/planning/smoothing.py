"""Path smoothing with a Savitzky-Golay filter (paper 2, III.B.4, eqs. 8-14: window 2N+1 = 5, order k = 3),
then the collision check again: a smoothed stretch that cannot be proven clear of the tissue is replaced by
the (clear) raw A* path there, so a colliding smoothed segment is repaired, never output."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.signal import savgol_filter

WINDOW = 5
ORDER = 3


def savgol_path(points_mm: np.ndarray, window: int = WINDOW, order: int = ORDER) -> np.ndarray:
    """Eq. 14 per coordinate (scipy's savgol_filter, polynomial fit at the ends); start and target kept."""
    p = np.asarray(points_mm, float)
    if len(p) < window:
        return p.copy()
    s = savgol_filter(p, window, order, axis=0, mode="interp")
    s[0], s[-1] = p[0], p[-1]
    return s


def smooth_and_repair(
    raw_mm: np.ndarray,
    segments_clear: Callable[[np.ndarray], np.ndarray],
    window: int = WINDOW,
    order: int = ORDER,
) -> tuple[np.ndarray, int]:
    """Smooth, then revert to the raw points around every segment ``segments_clear`` rejects, widening the
    reverted stretch until the whole path is clear. Returns (path, number of raw points restored).

    ``raw_mm`` itself must be clear (the A* path with the edge check is); the smoothed path keeps one point
    per raw point, so stretches can be swapped index for index."""
    raw = np.asarray(raw_mm, float)
    path = savgol_path(raw, window, order)
    reverted = np.zeros(len(raw), bool)
    half = window // 2
    for _ in range(len(raw) + 1):
        ok = segments_clear(path)
        if ok.all():
            return path, int(reverted.sum())
        for i in np.nonzero(~ok)[0]:
            lo, hi = max(0, i - half), min(len(raw), i + half + 2)
            # each failure widens the raw stretch around it by one point on each side
            while lo > 0 and reverted[lo]:
                lo -= 1
            while hi < len(raw) and reverted[hi - 1]:
                hi += 1
            path[lo:hi] = raw[lo:hi]
            reverted[lo:hi] = True
        if reverted.all():
            break
    if not segments_clear(path).all():
        raise RuntimeError("the raw path does not pass the collision check; it should by construction")
    return path, int(reverted.sum())

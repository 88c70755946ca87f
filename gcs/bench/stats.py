"""The one summary of a benchmark's samples: named quantiles (median, p99, ...), min/max, count.

Every ``gcs bench`` module reports its timings through :func:`percentiles`, so the quantile
computation (NumPy's default linear interpolation, ``np.percentile``; ``np.median`` for
:data:`MEDIAN`) lives here. The caller names each output key, so the JSON keys the benches
print (``p50``, ``median_s``, ``p99_us``, ...) stay the caller's choice.

Units: the samples' unit times ``scale`` (e.g. seconds with ``scale=1e3`` give milliseconds).
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike

MEDIAN: Final = "median"
"""``np.median`` of the samples (bit-for-bit what the benches used; ``50`` is ``np.percentile``)."""
MIN: Final = "min"
MAX: Final = "max"

Statistic = float | Literal["median", "min", "max"]
"""A percentile in [0, 100] (``np.percentile``, linear interpolation), or MEDIAN / MIN / MAX."""

P50_P99: Final[Mapping[str, Statistic]] = {"p50": 50, "p99": 99}


class OnEmpty(Enum):
    """What :func:`percentiles` returns for no samples."""

    RAISE = "raise"            # ValueError
    NONE = "none"              # every statistic key -> None, the count key (if any) -> 0
    COUNT_ONLY = "count_only"  # only the count key -> 0 (requires count_key)


def _check(key: str, stat: Statistic) -> None:
    if stat in (MEDIAN, MIN, MAX):
        return
    if isinstance(stat, str) or not 0.0 <= stat <= 100.0:
        raise ValueError(f"percentiles: statistic for {key!r} must be a percentile in "
                         f"[0, 100], 'median', 'min' or 'max', got {stat!r}")


def _statistic(a: np.ndarray, stat: Statistic) -> float:
    if stat == MEDIAN:
        return float(np.median(a))
    if stat == MIN:
        return float(a.min())
    if stat == MAX:
        return float(a.max())
    return float(np.percentile(a, stat))


def percentiles(values: ArrayLike, keys: Mapping[str, Statistic] = P50_P99, *,
                scale: float = 1.0, ndigits: int | None = None, count_key: str | None = None,
                on_empty: OnEmpty = OnEmpty.RAISE) -> dict[str, float | int | None]:
    """Summarise 1-D samples as ``{key: statistic}`` in the order of ``keys``.

    Each statistic is computed on the samples as given, then multiplied by ``scale`` (the unit
    conversion, e.g. ``1e3`` for seconds -> milliseconds; to scale the samples before the
    quantiles, pass scaled samples), then rounded with Python's ``round(x, ndigits)`` when
    ``ndigits`` is not None. ``count_key`` adds ``{count_key: number of samples}`` (an int,
    never scaled or rounded). ``on_empty`` says what no samples give (see :class:`OnEmpty`).

    Raises ValueError for samples that are not 1-D, for an unknown statistic, for no samples
    with ``OnEmpty.RAISE``, and for ``OnEmpty.COUNT_ONLY`` without a ``count_key``.
    """
    if not keys:
        raise ValueError("percentiles: no statistics asked for (keys is empty)")
    for key, stat in keys.items():
        _check(key, stat)
    if on_empty is OnEmpty.COUNT_ONLY and count_key is None:
        raise ValueError("percentiles: OnEmpty.COUNT_ONLY needs a count_key")
    a = np.asarray(values, float)
    if a.ndim != 1:
        raise ValueError(f"percentiles: samples must be 1-D, got shape {a.shape}")
    if a.size == 0:
        if on_empty is OnEmpty.RAISE:
            raise ValueError(f"percentiles: no samples for {', '.join(keys)}")
        out: dict[str, float | int | None] = (
            {} if on_empty is OnEmpty.COUNT_ONLY else dict.fromkeys(keys))
    else:
        out = {}
        for key, stat in keys.items():
            v = _statistic(a, stat) * scale
            out[key] = v if ndigits is None else round(v, ndigits)
    if count_key is not None:
        out[count_key] = int(a.size)
    return out

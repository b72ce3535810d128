"""Figures of a running control loop, as the plant sees it.

Pure functions over the plant's per-sample records: the state-to-command
latency (from the publication of a state to the arrival of the next command)
and the share of plant steps that had no fresh command (the held command was
reused).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["loop_summary", "format_summary"]


def loop_summary(latencies: Sequence[float], fresh: Sequence[bool], rate: float) -> dict[str, float]:
    """Summarize a loop.

    Parameters
    ----------
    latencies : sequence of float
        Seconds from publishing a state to the first command after it, one
        per answered state.
    fresh : sequence of bool
        For each plant step after the first command: whether a command had
        arrived since the previous step.
    rate : float
        Sample rate of the plant (Hz).

    Returns
    -------
    dict
        ``rate`` (Hz), ``samples``, ``answered``, ``latency_median``,
        ``latency_p99``, ``latency_max`` (s, NaN if none), ``stale_steps`` and
        ``stale_share`` (0..1).
    """
    lat = np.asarray(latencies, dtype=float)
    fr = np.asarray(fresh, dtype=bool)
    stale = int(np.count_nonzero(~fr))

    def q(v: float) -> float:
        return float(np.quantile(lat, v)) if lat.size else float("nan")

    return {
        "rate": float(rate),
        "samples": int(fr.size),
        "answered": int(lat.size),
        "latency_median": q(0.5),
        "latency_p99": q(0.99),
        "latency_max": float(lat.max()) if lat.size else float("nan"),
        "stale_steps": stale,
        "stale_share": stale / fr.size if fr.size else float("nan"),
    }


def format_summary(s: dict[str, float]) -> str:
    """One line of the figures of :func:`loop_summary` (latencies in ms, share in %)."""
    return (
        f"{s['rate']:.0f} Hz: {s['samples']} steps, latency median {1e3 * s['latency_median']:.3f} ms, "
        f"p99 {1e3 * s['latency_p99']:.3f} ms, max {1e3 * s['latency_max']:.3f} ms; "
        f"steps without a fresh command {s['stale_steps']} ({100 * s['stale_share']:.3f} %)"
    )

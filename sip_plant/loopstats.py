"""Figures of a running control loop, as the plant sees it.

The state-to-command latency (from the publication of a state to the
arrival of the next command) and the share of plant steps that had no fresh
command (the held command was reused). :class:`LoopRecord` keeps them in
bounded memory for runs of any length: a histogram of 1 us bins instead of
every latency, counters instead of every step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["LoopRecord", "loop_summary", "format_summary"]


class LoopRecord:
    """Running loop figures in constant memory.

    Parameters
    ----------
    resolution : float
        Width of a latency bin (s); quantiles are exact to it.
    span : float
        Latencies up to this (s) are binned; longer ones go into the last bin
        (the maximum is kept exactly).
    """

    def __init__(self, resolution: float = 1e-6, span: float = 0.1) -> None:
        self.resolution = resolution
        self.bins = np.zeros(int(round(span / resolution)) + 1, dtype=np.int64)
        self.answered = 0
        self.latency_max = math.nan
        self.samples = 0
        self.stale = 0
        self.longest = 0  # the most periods integrated in one step (1: never late)

    def latency(self, seconds: float) -> None:
        """Record one state-to-command latency (s)."""
        i = min(max(int(seconds / self.resolution), 0), len(self.bins) - 1)
        self.bins[i] += 1
        self.answered += 1
        if not seconds <= self.latency_max:
            self.latency_max = float(seconds)

    def steps(self, fresh: bool, periods: int = 1) -> None:
        """Record ``periods`` plant steps, the first with or without a fresh command, the others without."""
        self.samples += periods
        self.stale += (not fresh) + periods - 1
        self.longest = max(self.longest, periods)

    def quantile(self, q: float) -> float:
        """The ``q`` quantile of the latencies (s, bin centre; NaN if none)."""
        if not self.answered:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self.bins), max(1, math.ceil(q * self.answered))))
        return min((i + 0.5) * self.resolution, self.latency_max)

    def summary(self, rate: float) -> dict[str, float]:
        """The figures of :func:`loop_summary`."""
        return {
            "rate": float(rate),
            "samples": self.samples,
            "answered": self.answered,
            "latency_median": self.quantile(0.5),
            "latency_p99": self.quantile(0.99),
            "latency_max": self.latency_max,
            "stale_steps": self.stale,
            "stale_share": self.stale / self.samples if self.samples else math.nan,
            "longest_gap": self.longest / rate if self.samples else math.nan,
        }


def loop_summary(latencies: Sequence[float] | Iterable[float], fresh: Sequence[bool], rate: float) -> dict[str, float]:
    """Summarize a loop from its records.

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
        ``latency_p99``, ``latency_max`` (s, NaN if none; quantiles to 1 us),
        ``stale_steps`` and ``stale_share`` (0..1), ``longest_gap``: the
        longest time between two published states (s; a late tick publishes
        once for all the periods it integrates).
    """
    rec = LoopRecord()
    for v in latencies:
        rec.latency(float(v))
    for f in fresh:
        rec.steps(bool(f))
    return rec.summary(rate)


def format_summary(s: dict[str, float]) -> str:
    """One line of the figures of :func:`loop_summary` (latencies in ms, share in %)."""
    return (
        f"{s['rate']:.0f} Hz: {s['samples']} steps, latency median {1e3 * s['latency_median']:.3f} ms, "
        f"p99 {1e3 * s['latency_p99']:.3f} ms, max {1e3 * s['latency_max']:.3f} ms; "
        f"steps without a fresh command {s['stale_steps']} ({100 * s['stale_share']:.3f} %)"
        + (f"; longest gap between states {1e3 * s['longest_gap']:.1f} ms" if "longest_gap" in s else "")
    )

"""The loop figures: histogram quantiles against numpy's, stale counts, bounded memory."""

from __future__ import annotations

import math

import numpy as np

from sip_plant.loopstats import LoopRecord, format_summary, loop_summary


def test_quantiles_match_numpy_to_the_bin_width():
    rng = np.random.default_rng(3)
    lat = rng.lognormal(math.log(6e-4), 0.4, 20_000)
    lat[:5] = [0.2, 0.5, 1e-7, 0.0, 0.15]  # beyond the span, and at the bottom
    s = loop_summary(lat, [True] * 10, 500.0)
    for key, q in (("latency_median", 0.5), ("latency_p99", 0.99)):
        ref = float(np.quantile(lat, q, method="inverted_cdf"))
        assert abs(s[key] - ref) <= 1e-6, (key, s[key], ref)
    assert s["latency_max"] == 0.5 and s["answered"] == 20_000


def test_stale_steps_and_late_periods():
    rec = LoopRecord()
    rec.steps(True)
    rec.steps(False)
    rec.steps(True, periods=3)  # a late tick: two periods without a sample of their own
    s = rec.summary(1000.0)
    assert (s["samples"], s["stale_steps"]) == (5, 3)
    assert s["stale_share"] == 0.6
    assert s["longest_gap"] == 0.003  # the late tick: three periods of 1 ms between two states
    assert math.isnan(s["latency_median"]) and "5 steps" in format_summary(s)
    assert "longest gap between states 3.0 ms" in format_summary(s)


def test_memory_does_not_grow_with_the_run():
    rec = LoopRecord()
    size = rec.bins.nbytes
    for v in np.linspace(0, 0.3, 200_000):
        rec.latency(v)
    rec.steps(True, periods=1_000_000)
    assert rec.bins.nbytes == size and rec.answered == 200_000

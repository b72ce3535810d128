"""The certified catch: the region, its cache, the supervisor's hand-over, and the recommended law.

The region used here is the supervisor's default (``sip catch-region``; built on first use, about two
minutes on two cores, then cached). ``pytest -s`` prints the random seeds and the times.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sip_control.catch import (
    WINDOW,
    CatchRegion,
    VerifySettings,
    _settings_dict,
    catch_region,
    default_catch_region,
    lyapunov_matrix,
    region_stamp,
)
from sip_control.catch_verify import verify_chunk
from sip_control.supervisor import BALANCE, SWING_UP, Supervisor, SupervisorConfig
from sip_plant.params import Limits, PlantParams, load_limits, load_params


@pytest.fixture(scope="module")
def region() -> CatchRegion:
    return default_catch_region()


def test_the_window_is_the_supervisors_default():
    c = SupervisorConfig()
    assert WINDOW == (c.catch_angle, c.catch_rate)
    assert VerifySettings().soft_limit == c.soft_limit and VerifySettings().release == c.release_angle


def test_P_is_the_lqr_riccati_solution_and_its_gain_the_stabilizers():
    from sip_control.defaults import Q_DEFAULT, R_DEFAULT
    from sip_control.stabilizers import make_stabilizer

    p = PlantParams()
    P, K = lyapunov_matrix(p)
    stab = make_stabilizer("lqr", p, list(Q_DEFAULT), R_DEFAULT)
    X = np.random.default_rng(3).normal(size=(20, 4)) * 0.1
    assert np.allclose(stab(X), -(X @ K))
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)


def test_region_is_stamped_and_read_back_from_the_cache(tmp_path, monkeypatch, region):
    p, limits = load_params(), load_limits()
    assert region.stamp == region_stamp(p, limits, VerifySettings())
    # a changed setting is another region
    assert region_stamp(p, limits, VerifySettings(spread=0.1)) != region.stamp
    assert region_stamp(p, Limits(voltage=9.0), VerifySettings()) != region.stamp
    # a cached file with the right stamp is used as it is (no verification run: returns at once)
    monkeypatch.setenv("SIP_CACHE_DIR", str(tmp_path))
    fake = CatchRegion(region.P, 0.123, region.window, region.stamp, {"note": "planted"})
    (tmp_path / f"catch-region-{region.stamp}.json").write_text(fake.to_json())
    got = catch_region(p, limits)
    assert got.c == 0.123 and got.info == {"note": "planted"}
    # round trip, and a damaged document is refused
    assert CatchRegion.from_json(region.to_json()).c == region.c
    bad = json.loads(region.to_json())
    bad["c"] = -1
    with pytest.raises(ValueError):
        CatchRegion.from_json(json.dumps(bad))


def test_region_value_wraps_the_angle(region):
    X = np.array([0.01, 0.05, 0.0, 0.1])
    Xw = X + [0, 2 * math.pi, 0, 0]
    assert region.value(Xw) == pytest.approx(region.value(X))
    assert region.contains(np.array([0.0, 0.0, 0.0, 0.0]))
    assert not region.contains(np.array([0.0, math.nan, 0.0, 0.0]))


def _states_near_the_level(region: CatchRegion, g: np.ndarray) -> np.ndarray:
    """Map points ``g`` of the 4-D ball of radius 1.3 onto states with ``X' P X = c |g|^2``."""
    L = np.linalg.cholesky(region.P)
    return np.linalg.solve(L.T, (np.sqrt(region.c) * g).T).T


_point = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(4)])


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(points=st.lists(_point, min_size=40, max_size=40), factors=st.lists(st.floats(0.85, 1.15), min_size=5,
                                                                              max_size=5))
def test_a_state_handed_over_is_held_and_a_state_outside_is_not_handed_over(region, points, factors):
    """Property: the supervisor (certified rule) hands over => the LQR holds that state on the track,
    on a plant off by up to 15 % (within the 20 % the region was verified for); outside the region no
    hand-over."""
    g = np.array(points)
    g = 1.3 * g / np.maximum(1.0, np.linalg.norm(g, axis=1, keepdims=True))  # in the ball of radius 1.3
    X = _states_near_the_level(region, g)
    handed = []
    for x in X:
        s = Supervisor(SupervisorConfig(), region)
        s.observe(0.0, [0.0, math.pi, 0.0, 0.0])
        s.start()
        assert s.mode == SWING_UP
        _, mode, _ = s.step(0.002, x, 0.0, 0.0)
        handed.append(mode == BALANCE)
    handed = np.array(handed)
    inside = np.array([region.value(x) <= region.c for x in X])
    in_window = (np.abs(X[:, 1]) < region.window[0]) & (np.abs(X[:, 3]) < region.window[1])
    assert not (handed & ~(inside & in_window)).any(), "handed over outside the region"
    assert (handed == (inside & in_window)).all()
    if not handed.any():
        return
    p = load_params()
    plant = {k: np.full(int(handed.sum()), v) for k, v in p.as_dict().items()}
    for k, f in zip(("M", "Mp", "lp", "Beq", "Bp"), factors, strict=True):
        plant[k] = plant[k] * f
    job = {"X0": X[handed], "plant": plant, "p": p.as_dict(), "settings": _settings_dict(VerifySettings()),
           "voltage": load_limits().voltage}
    ok = verify_chunk(job)
    assert ok.all(), X[handed][~ok]


#: The seed of the 100 trials below: fixed, so that a run of the suite is repeatable; ``SIP_TEST_SEED=random``
#: draws a new one (printed with ``-s``), ``SIP_TEST_SEED=N`` repeats one.
TRIALS_SEED = 0


def _trials(region, seed: int, only: list[int] | None = None):
    """The randomized trials of the recommended law (``approach``) at +-10 % from ``seed`` (100 of them, or the
    ``only`` ones among them): their failures, ``[(index, why)]``."""
    from dataclasses import asdict

    from sip_control.batch import map_jobs, split
    from sip_control.swingup.trials import Run, perturbed_params, trial_chunk

    rng = np.random.default_rng(seed)
    p, limits = load_params(), load_limits()
    N = 100
    pp, _ = perturbed_params(p, rng, N, 0.10)
    X0 = np.zeros((N, 4))
    X0[:, 0] = rng.uniform(-0.1, 0.1, N)
    X0[:, 1] = math.pi + rng.uniform(-0.2, 0.2, N)
    idx = np.arange(N) if only is None else np.asarray(only)
    plant = {k: np.broadcast_to(v, (N,))[idx] for k, v in vars(pp).items()}
    base = {"p": p.as_dict(), "limits": asdict(limits), "stabilizer": "lqr",
            "supervisor": asdict(SupervisorConfig(voltage_limit=limits.voltage)), "region": region.to_json(),
            "encoders": True}
    jobs = [dict(base, X0=X0[idx][sl], plant={k: v[sl] for k, v in plant.items()}, laws=["approach"],
                 counts=[sl.stop - sl.start]) for sl in split(len(idx), 2)]
    r = Run.concat(map_jobs(trial_chunk, jobs))
    return [(int(i), f) for i, f in zip(idx, r.failures(math.radians(1.0), 0.4, 30.0), strict=True) if f is not None]


@pytest.mark.slow
def test_the_recommended_law_always_catches_at_10_percent(region):
    """100 randomized trials of the recommended law (``approach``) at +-10 %: zero failures.

    About 40-60 s on two idle cores (printed with ``-s``).
    """
    env = os.environ.get("SIP_TEST_SEED", str(TRIALS_SEED))
    seed = int(np.random.SeedSequence().entropy % 2**32) if env == "random" else int(env)
    print(f"\nseed {seed} (SIP_TEST_SEED={seed} repeats it)")
    t0 = time.perf_counter()
    fails = _trials(region, seed)
    print(f"100 trials in {time.perf_counter() - t0:.1f} s")
    assert fails == [], f"seed {seed}: {fails}"


@pytest.mark.slow
def test_a_trial_that_catches_late(region):
    """A counterexample a random seed once found: with ``approach.eta`` 0.6 and ``approach.band`` 0.5 this plant
    was caught only at 36.79 s in its batch of 100 (never alone); with the gains of docs/swingup.md, within 30 s."""
    assert _trials(region, 2483930768, only=[43]) == []


def test_the_shipped_region_is_that_of_the_current_source():
    """config/ ships the region of the shipped configuration, so that a supervisor on a fresh machine does not
    build it (two minutes) at its start; after a change of the model, plant, sensing or catch source, rebuild
    it with ``sip catch-region --ship``."""
    from sip_control.catch import VerifySettings, region_stamp, shipped_region
    from sip_plant.params import config_path, load_limits, load_params

    stamp = region_stamp(load_params(), load_limits(), VerifySettings())
    r = shipped_region(stamp)
    assert r is not None, f"no config/catch-region-{stamp}.json: run sip catch-region --ship"
    assert r.c > 0
    assert [f.name for f in config_path().parent.glob("catch-region-*.json")] == [f"catch-region-{stamp}.json"]

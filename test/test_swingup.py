"""The swing-up laws of Chapter 4 (pure core): gains, derivations, and swing-up with catch in-process.

The closed-loop runs use the plant of :mod:`sip_plant.integrate` (RK4 at
1 ms, end stops, +-10 V), control at 500 Hz and the supervisor core of
:mod:`sip_control.supervisor` for the hand-over to an LQR stabilizer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sip_control.stabilizers import make_stabilizer
from sip_control.supervisor import SupervisorConfig
from sip_control.swingup import (
    DEFAULT_GAINS,
    SWINGUP_LAWS,
    check_gains,
    make_swingup,
    outer_zone,
    sg,
    voltage_for_acceleration,
)
from sip_control.swingup.trials import Encoders, perturbed_params, swing_and_catch
from sip_plant.model import accelerations, pendulum_energy
from sip_plant.params import Limits, load_params

P = load_params()
HANGING = np.array([0.0, math.pi, 0.0, 0.0])


@pytest.fixture(scope="module")
def stab():
    return make_stabilizer("lqr", P, [800.0, 150.0, 1.0, 1.0], 0.1)


def _random_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.3, -math.pi, -1.2, -10.0], [0.3, math.pi, 1.2, 10.0], (n, 4))


# -- construction and validation ------------------------------------------------


def test_laws_and_defaults():
    assert SWINGUP_LAWS == ("energy", "robust", "damped", "approach")
    assert DEFAULT_GAINS["energy"]["mu"] == 4.0 and DEFAULT_GAINS["energy"]["eta"] == 0.9
    d = DEFAULT_GAINS["damped"]
    assert (d["mu1"], d["mu2"], d["eta"]) == (4.8, 0.6, 0.6)  # the dissertation's; mu3 0.5 instead of 0.0115
    assert d["mu3"] == 0.5
    assert DEFAULT_GAINS["energy"]["track"] == SupervisorConfig().soft_limit


@pytest.mark.parametrize("law,gains,words", [
    ("pid", {}, "unknown swing-up law"),
    ("energy", {"mu": -1.0}, "mu: must be > 0"),
    ("energy", {"mu": 0.0}, "mu: must be > 0"),
    ("energy", {"mu": math.nan}, "mu: must be finite"),
    ("energy", {"mu": math.inf}, "mu: must be finite"),
    ("energy", {"mu": "4"}, "mu: expected a number"),
    ("energy", {"mu": True}, "mu: expected a number"),
    ("energy", {"eta": 1.0}, "eta: must be < 1"),
    ("energy", {"eta": 0.0}, "eta: must be > 0"),
    ("energy", {"mu1": 4.8}, "unknown gain(s) mu1"),
    ("energy", {"track": -0.3}, "track: must be > 0"),
    ("robust", {"rho": 1.0}, "rho: must be < 1"),
    ("robust", {"kappa": 0.0}, "kappa: must be > 0"),
    ("damped", {"mu2": -0.1}, "mu2: must be >= 0"),
    ("damped", {"c_min": 0.0}, "c_min: must be > 0"),
    ("damped", {"c_min": 1.5}, "c_min: must be <= 1"),
    ("damped", {"E_ref": 2.0}, "E_ref: must be < 1"),
])
def test_bad_gains_raise_with_reason(law, gains, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        make_swingup(law, P, **gains)
    with pytest.raises(ValueError):
        check_gains(law, gains)


def test_gains_are_used():
    a = make_swingup("damped", P)
    b = make_swingup("damped", P, mu2=5.0)
    X = np.array([0.0, 2.0, 0.5, 1.0])
    assert b.gains["mu2"] == 5.0 and a.gains["mu2"] == 0.6
    assert a(X) != b(X)
    assert check_gains("energy", {"mu": 2})["mu"] == 2.0


@pytest.mark.parametrize("law", SWINGUP_LAWS)
def test_batch_equals_single(law):
    X = _random_states(64)
    batch = make_swingup(law, P)(X)
    assert batch.shape == (64,)
    # the adaptive energy target keeps state per trajectory: one fresh law per single state
    assert np.allclose(batch, [make_swingup(law, P)(Xi) for Xi in X], rtol=0, atol=1e-12)
    u = make_swingup(law, P)
    assert isinstance(u(X[0]), float)
    with pytest.raises(ValueError):
        u(np.zeros(3))


@pytest.mark.parametrize("law", SWINGUP_LAWS)
def test_pushes_from_hanging_at_rest(law):
    """sign(0) = +1: the laws do not sit at the hanging equilibrium."""
    assert abs(make_swingup(law, P)(HANGING)) > 0.5


# -- the derivations ------------------------------------------------------------


def test_voltage_for_acceleration_inverts_the_model():
    X = _random_states(100, 1)
    a = np.random.default_rng(2).uniform(-5, 5, 100)
    Vm = voltage_for_acceleration(X, a, P)
    xdd, _ = accelerations(X[:, 1], X[:, 2], X[:, 3], Vm, P)
    assert np.allclose(xdd, a, atol=1e-10)


def test_energy_rate_along_the_model():
    """dEp/dt = Mp lp cos(alpha) alphadot xddot - Bp alphadot^2, the basis of every law."""
    X = _random_states(200, 3)
    Vm = np.random.default_rng(4).uniform(-10, 10, 200)
    xdd, add = accelerations(X[:, 1], X[:, 2], X[:, 3], Vm, P)
    dEp = P.Jp * X[:, 3] * add - P.Mp * P.lp * P.g * np.sin(X[:, 1]) * X[:, 3]
    claimed = P.Mp * P.lp * np.cos(X[:, 1]) * X[:, 3] * xdd - P.Bp * X[:, 3] ** 2
    assert np.allclose(dEp, claimed, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("law", ["energy", "damped"])
def test_lyapunov_non_increasing_on_the_free_track(law):
    """V = 1/2 (Ep - E_ref)^2: dV/dt <= 0 wherever sg is the pumping sign and nothing saturates.

    For "energy" only up to the loss Bp alphadot^2 (taken out of the model
    here), for "damped" with the model's Bp where |cos alpha| >= c_min.
    """
    p = P if law == "damped" else P.replace(Bp=0.0)
    u = make_swingup(law, p, mu2=0.0, mu3=0.0) if law == "damped" else make_swingup(law, p)
    X = _random_states(4000, 5)
    X[:, 0] *= 0.3  # stay on the free part of the track
    X[:, 2] *= 0.3
    free = ~outer_zone(X, u.track, u.eta, u.rho * u.a_max)
    if law == "damped":
        free &= np.abs(np.cos(X[:, 1])) >= u.c_min
    Vm = u(X)
    xdd, add = accelerations(X[:, 1], X[:, 2], X[:, 3], Vm, p)
    Ep = pendulum_energy(X, p) - u.E_ref
    dEp = P.Jp * X[:, 3] * add - p.Mp * p.lp * p.g * np.sin(X[:, 1]) * X[:, 3]
    dV = Ep * dEp
    assert free.sum() > 2000
    assert np.all(dV[free] <= 1e-9), dV[free].max()
    # and the law is not idle: energy moves where the pendulum moves
    assert np.mean(dV[free] < -1e-3) > 0.5


def test_robust_lyapunov_decreases_in_the_penalty_zone():
    """V of (4.28) decreases where the track penalty dominates (the cart heads for the end)."""
    u = make_swingup("robust", P.replace(Bp=0.0))
    p = P.replace(Bp=0.0)
    rng = np.random.default_rng(6)
    n = 2000
    X = np.column_stack([rng.uniform(0.2, 0.33, n), rng.uniform(-math.pi, math.pi, n),
                         rng.uniform(0.3, 1.2, n), rng.uniform(-1.0, 1.0, n)])
    Vm = u(X)
    dt = 1e-5
    xdd, add = accelerations(X[:, 1], X[:, 2], X[:, 3], Vm, p)
    Xn = X + dt * np.column_stack([X[:, 2], X[:, 3], xdd, add])
    e, z, sigma, brake = u._terms(X)
    # the condition of docs/swingup.md: (1 - rho) kappa z |xdot| / brake > |e cos(alpha) alphadot|
    penalty = (1 - u.rho) * u.kappa * z * np.abs(X[:, 2]) / brake > np.abs(e * np.cos(X[:, 1]) * X[:, 3])
    dV = (u.lyapunov(Xn) - u.lyapunov(X)) / dt
    assert penalty.sum() > 300
    assert np.all(dV[penalty] < 0)


def test_sg_brakes_near_the_ends():
    Ep = np.full(4, -1.0)
    X = np.array([[0.30, 2.0, 0.5, 1.0],    # outward near the +end: brake (push to -x)
                  [-0.30, 2.0, -0.5, 1.0],  # outward near the -end: push to +x
                  [0.30, 2.0, -0.5, 1.0],   # inward: pump
                  [0.0, 2.0, 0.5, 1.0]])    # centre: pump
    s = sg(X, Ep, 0.35, 0.9, 1.5)
    pump = np.where(-Ep * np.cos(X[:, 1]) * X[:, 3] >= 0, 1.0, -1.0)
    assert s[0] == -1.0 and s[1] == 1.0
    assert s[2] == pump[2] and s[3] == pump[3]


# -- swing-up and catch in-process ----------------------------------------------


@pytest.mark.slow
def test_each_law_swings_up_and_holds(stab):
    """From hanging at rest: catch, |x| < 0.4 m and |Vm| <= 10 V throughout, then |alpha| <= 1 deg for 30 s."""
    limits = Limits()
    laws = [make_swingup(name, P) for name in SWINGUP_LAWS]

    def all_laws(X):
        return np.array([float(law(X[i])) for i, law in enumerate(laws)])

    X0 = np.tile(HANGING, (len(laws), 1))
    r = swing_and_catch(all_laws, stab, X0, P, SupervisorConfig(catch_rule="voltage"), swing_time=20.0,
                        settle=5.0, hold=30.0, limits=limits, catch_voltage=20.0)
    for i, name in enumerate(SWINGUP_LAWS):
        assert np.isfinite(r.t_catch[i]), f"{name}: never caught"
        assert r.t_catch[i] < 15.0, (name, r.t_catch[i])
        assert r.x_max[i] < 0.4 and not r.end_stop[i], (name, r.x_max[i])
        assert r.V_max[i] <= limits.voltage + 1e-12
        assert math.degrees(r.alpha_hold[i]) <= 1.0, (name, math.degrees(r.alpha_hold[i]))
        assert abs(r.E_catch[i]) < 0.1, (name, r.E_catch[i])
        # one catch, no release
        assert [to for (_, _, to, _) in r.modes[i]] == ["swing_up", "balance"], r.modes[i]


def test_swing_up_without_pumping_never_catches(stab):
    """The harness can fail: with a tiny energy gain the pendulum never comes up."""
    law = make_swingup("energy", P, mu=1e-4, a_max=1e-3)
    r = swing_and_catch(law, stab, HANGING[None], P, swing_time=3.0, settle=1.0, hold=1.0)
    assert not np.isfinite(r.t_catch[0])
    assert r.failures(math.radians(1.0), 0.4)[0] == "never caught"


def test_encoders_quantize_and_differentiate():
    enc = Encoders(2e-3)
    X = np.array([[0.1234567, 1.0000123, 0.0, 0.0]])
    Y = enc(X)
    assert Y[0, 0] == pytest.approx(round(0.1234567 / 2.275e-5) * 2.275e-5)
    assert Y[0, 1] == pytest.approx(round(1.0000123 / (2 * math.pi / 4096)) * (2 * math.pi / 4096))
    assert Y[0, 2] == 0.0
    # a steady ramp is differentiated to its slope (after the filter settles)
    for k in range(1, 400):
        Y = enc(X + np.array([[0.5 * k * 2e-3, 0.0, 0.0, 0.0]]))
    assert Y[0, 2] == pytest.approx(0.5, rel=0.02)


def test_energy_target_adapts_to_a_short_swing():
    """A turning point short of upright after a bottom passage at the target raises the target."""
    u = make_swingup("damped", P, adapt=0.5, E_ref=0.05)
    a = 0.5  # rad from upright
    deficit = P.Mp * P.lp * P.g * (1 - math.cos(a))
    w_bottom = math.sqrt(2 * (0.05 + 2 * P.Mp * P.lp * P.g) / P.Jp)  # Ep = E_ref at the bottom
    bottom = np.array([0.0, math.pi, 0.0, w_bottom])
    rising = np.array([0.0, a, 0.0, 0.01])
    turned = np.array([0.0, a, 0.0, -0.01])
    assert u.target(bottom) == pytest.approx(0.05)
    assert u.target(rising) == pytest.approx(0.05)
    assert u.target(turned) == pytest.approx(0.05 + 0.5 * deficit)
    # no second correction before the pendulum has passed the bottom again
    assert u.target(rising) == pytest.approx(0.05 + 0.5 * deficit)
    # without the bottom passage at the target energy, no correction
    v = make_swingup("damped", P, adapt=0.5, E_ref=0.05)
    for X in (np.array([0.0, math.pi, 0.0, 0.0]), rising, turned):
        assert v.target(X) == pytest.approx(0.05)
    assert make_swingup("energy", P).target(turned) == 0.0


def test_perturbed_params_within_spread():
    ns, fac = perturbed_params(P, np.random.default_rng(0), 200, 0.1)
    for k in ("M", "Mp", "lp", "Beq", "Bp"):
        assert np.all(np.abs(fac[k] - 1) <= 0.1) and np.ptp(fac[k]) > 0.1
    assert ns.Kg == P.Kg and np.allclose(ns.Jp, 4 * ns.Mp * ns.lp**2 / 3)


@pytest.mark.parametrize("argv", [["--stabilizer", "foo"], ["--law", "pid"], ["--trials", "0"], ["--spread", "1.5"]])
def test_command_rejects_bad_arguments(argv, capsys):
    from sip_control.cli import main

    assert main(["swingup-robustness", *argv]) == 2
    assert capsys.readouterr().out.strip()  # a one-line reason, not a traceback


def test_approach_is_the_lqr_near_upright_and_4_42_elsewhere():
    from sip_control.catch import lyapunov_matrix

    law, damped = make_swingup("approach", P), make_swingup("damped", P)
    Pm, K = lyapunov_matrix(P)
    near = np.array([[0.02, 0.1, 0.05, -0.4], [0.0, 0.1 + 2 * math.pi, 0.0, -0.47]])  # the second wrapped
    far = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.1, 0.0, 6.0], HANGING])  # outside the band; V > level; down
    wrapped = near.copy()
    wrapped[:, 1] = np.mod(wrapped[:, 1] + math.pi, 2 * math.pi) - math.pi
    assert np.allclose(law(near), -(wrapped @ K))
    assert np.allclose(law(far), damped(far))
    assert all(w @ Pm @ w <= law.level for w in wrapped)
    assert far[1] @ Pm @ far[1] > law.level


def test_clopper_pearson_upper_bound():
    from scipy.stats import binom

    from sip_control.swingup.trials import clopper_pearson_upper

    # 0 failures in n: the rate at which n successes in a row have probability 5 % ("rule of three")
    assert clopper_pearson_upper(0, 1000) == pytest.approx(1 - 0.05 ** (1 / 1000))
    assert clopper_pearson_upper(0, 1000) == pytest.approx(0.002991, abs=1e-6)
    # the bound is the rate at which k or fewer failures have probability 5 %
    for k, n in ((0, 50), (1, 50), (3, 1000), (13, 50)):
        ub = clopper_pearson_upper(k, n)
        assert binom.cdf(k, n, ub) == pytest.approx(0.05, rel=1e-6)
    assert clopper_pearson_upper(0, 1000, confidence=0.975) == pytest.approx(1 - 0.025 ** (1 / 1000))
    assert clopper_pearson_upper(5, 5) == 1.0
    with pytest.raises(ValueError):
        clopper_pearson_upper(6, 5)


def test_a_catch_after_the_swing_time_is_a_failure():
    from sip_control.swingup.trials import Run

    r = Run(np.array([10.0, 40.0]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2, dtype=bool),
            [[], []])
    f = r.failures(math.radians(1.0), 0.4, swing_time=30.0)
    assert f[0] is None and "after 30 s" in f[1]

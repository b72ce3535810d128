"""The plant model: parameters, equations of motion, linearization, series, energy."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from sip_plant import model
from sip_plant.integrate import Plant, end_stop, rk4_step, simulate
from sip_plant.params import (
    Limits,
    ParameterError,
    PlantParams,
    load_config,
    load_limits,
    load_params,
    params_from_mapping,
)
from sip_plant.series import SYMBOLS, linearize, order_terms, series

# check values of the dissertation's (3.9) and (3.11), signs restored
A0_SEED = np.array(
    [
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [0, 1.4967, -11.6073, -0.004821],
        [0, 25.6815, -26.3643, -0.08273],
    ]
)
B0_SEED = np.array([0, 0, 1.52441, 3.46248])


@pytest.fixture(scope="module")
def p() -> PlantParams:
    return load_params()


def sig_figs_equal(a: np.ndarray, b: np.ndarray, n: int) -> bool:
    """Equal to n significant figures, entry by entry (zeros exactly)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.where(b == 0, 1.0, 10 ** (np.floor(np.log10(np.abs(np.where(b == 0, 1, b)))) - n + 1))
    return bool(np.all(np.abs(a - b) <= 0.5 * scale))


def test_config_holds_the_reference_parameters(p):
    assert p == PlantParams()  # the defaults are the dissertation's parameter table (Appendix A.2)
    assert load_limits() == Limits(voltage=10.0, track=0.4)


def test_A0_B0_match_seed_to_4_significant_figures(p):
    A0, B0 = linearize(p)
    assert sig_figs_equal(A0, A0_SEED, 4), A0
    assert sig_figs_equal(B0, B0_SEED, 4), B0


def test_A0_matches_finite_difference_jacobian(p):
    A0, B0 = linearize(p)
    h = 1e-6
    J = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (model.f(e, p) - model.f(-e, p)) / (2 * h)
    np.testing.assert_allclose(J, A0, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(model.B(np.zeros(4), p), B0, rtol=1e-12)


def test_changed_parameters_change_the_linearization(p):
    A_heavy, _ = linearize(p.replace(Mp=0.3))
    A0, _ = linearize(p)
    assert not np.allclose(A_heavy, A0)


def _lagrangian_accelerations(p: PlantParams):
    """Independent derivation: Euler-Lagrange on (2.15) with damping (2.16)-(2.17).

    Generalized coordinates x, alpha; the cart carries the motor rotor turning
    at Kg xdot / rmp. The generalized force on x is the motor force (2.32)
    minus viscous damping Beq xdot; on alpha, -Bp alphadot.
    """
    t = sp.Symbol("t")
    V = sp.Symbol("V")
    x = sp.Function("x")(t)
    a = sp.Function("a")(t)
    xd, ad = x.diff(t), a.diff(t)
    xp = x - p.lp * sp.sin(a)
    yp = p.lp * sp.cos(a)
    T = (
        sp.Rational(1, 2) * p.M * xd**2
        + sp.Rational(1, 2) * p.Jm * (p.Kg * xd / p.rmp) ** 2
        + sp.Rational(1, 2) * p.Mp * (xp.diff(t) ** 2 + yp.diff(t) ** 2)
        + sp.Rational(1, 2) * (p.Mp * p.lp**2 / 3) * ad**2
    )
    U = p.Mp * p.g * yp
    L = T - U
    Fc = -(p.Kg**2) * p.Kt * p.Km * xd / (p.Rm * p.rmp**2) + p.Kg * p.Kt * V / (p.Rm * p.rmp)
    Qx = Fc - p.Beq * xd
    Qa = -p.Bp * ad
    ex = sp.diff(L.diff(xd), t) - L.diff(x) - Qx
    ea = sp.diff(L.diff(ad), t) - L.diff(a) - Qa
    X2, A2 = sp.symbols("X2 A2")
    al, v, w = sp.symbols("al v w")
    subs = {x.diff(t, 2): X2, a.diff(t, 2): A2}
    ex, ea = ex.subs(subs), ea.subs(subs)
    subs2 = {xd: v, ad: w}
    ex, ea = ex.subs(subs2).subs(a, al), ea.subs(subs2).subs(a, al)
    sol = sp.solve([ex, ea], [X2, A2], dict=True)[0]
    return sp.lambdify((al, v, w, V), (sol[X2], sol[A2]), "numpy")


def test_equations_of_motion_agree_with_lagrangian_derivation(p):
    acc = _lagrangian_accelerations(p)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, v, w, V = rng.uniform([-np.pi, -2, -15, -10], [np.pi, 2, 15, 10])
        ref = acc(a, v, w, V)
        ours = model.accelerations(a, v, w, V, p)
        np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-10)


def test_motor_force_is_2_32(p):
    # stalled motor: Fc = Kg Kt V / (Rm rmp)
    assert model.motor_force(0.0, 1.0, p) == pytest.approx(p.Kg * p.Kt / (p.Rm * p.rmp))
    # the force at no voltage opposes the motion
    assert model.motor_force(0.5, 0.0, p) < 0


def test_batch_equals_single_state(p):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(7, 4))
    fb, Bb = model.f(X, p), model.B(X, p)
    for i in range(7):
        np.testing.assert_array_equal(fb[i], model.f(X[i], p))
        np.testing.assert_array_equal(Bb[i], model.B(X[i], p))
    np.testing.assert_allclose(model.xdot(X, 2.0, p), fb + 2.0 * Bb, rtol=1e-12, atol=1e-12)


def test_series_has_no_even_terms_and_approximates_f(p):
    s = series(p)
    x, a, xd, ad = SYMBOLS
    V = sp.Symbol("V")
    xdd, add = model.accelerations(a, xd, ad, V, p, sp.sin, sp.cos)
    for e in (xdd.subs(V, 0), add.subs(V, 0)):
        assert order_terms(e, 2) == 0  # f2 = 0
    for e in (sp.diff(xdd, V), sp.diff(add, V)):
        assert order_terms(e, 1) == 0  # B1 = 0
    # f(X) - A0 X - f3(X) = O(|X|^5): the error shrinks by 2^5 per halving
    X = np.array([0.02, 0.15, 0.1, 0.3])
    errs = []
    for k in range(3):
        Xe = X / 2**k
        errs.append(np.linalg.norm(model.f(Xe, p) - s.A0 @ Xe - s.f3(Xe)))
    assert errs[0] / errs[1] == pytest.approx(32, rel=0.1)
    assert errs[1] / errs[2] == pytest.approx(32, rel=0.1)
    # B(X) - B0 - B2(X) = O(|X|^4)
    errs = [np.linalg.norm(model.B(X / 2**k, p) - s.B0 - s.B2(X / 2**k)) for k in range(3)]
    assert errs[0] / errs[1] == pytest.approx(16, rel=0.1)
    # scalar and vectorized f3, B2 agree
    np.testing.assert_allclose(s.f3_scalar(*X), s.f3(X), rtol=1e-14)
    np.testing.assert_allclose(s.B2_scalar(*X), s.B2(X), rtol=1e-14)


def test_sdc_factorization_reproduces_f(p):
    s = series(p)
    rng = np.random.default_rng(2)
    for X in [np.zeros(4), np.array([0.1, 0.0, 0.2, -1.0]), *rng.normal(size=(20, 4))]:
        np.testing.assert_allclose(s.sdc(X) @ X, model.f(X, p), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(s.sdc(np.zeros(4)), s.A0, rtol=1e-10, atol=1e-12)


def test_energy_conserved_without_damping_back_emf_and_input(p):
    ideal = p.replace(Beq=0.0, Bp=0.0, Km=0.0)
    X = np.array([0.0, 2.5, 0.3, 1.0])
    E0 = model.mechanical_energy(X, ideal)
    worst = 0.0
    for _ in range(10_000):  # 10 s at 1 ms
        X = rk4_step(X, 0.0, 1e-3, ideal)
        worst = max(worst, abs(model.mechanical_energy(X, ideal) - E0))
    assert worst / abs(E0) < 1e-6
    # and with damping the energy falls
    Xd = np.array([0.0, 2.5, 0.3, 1.0])
    for _ in range(2000):
        Xd = rk4_step(Xd, 0.0, 1e-3, p)
    assert model.mechanical_energy(Xd, p) < model.mechanical_energy(np.array([0.0, 2.5, 0.3, 1.0]), p)


def test_pendulum_energy_4_1(p):
    assert model.pendulum_energy(np.zeros(4), p) == 0.0
    assert model.pendulum_energy(np.array([0, np.pi, 0, 0]), p) == pytest.approx(-2 * p.Mp * p.lp * p.g)


def test_wrap_angle():
    assert model.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert model.wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert model.wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    np.testing.assert_allclose(model.wrap_angle(np.array([0.1, 2 * np.pi + 0.1])), [0.1, 0.1])


def test_voltage_saturates_in_the_plant(p):
    plant = Plant(p, np.zeros(4), 1e-3, Limits(voltage=5.0))
    other = Plant(p, np.zeros(4), 1e-3, Limits(voltage=5.0))
    plant.advance(100.0, 10)
    other.advance(5.0, 10)
    np.testing.assert_array_equal(plant.X, other.X)


def test_end_stop_stops_cart_and_conserves_pendulum_momentum(p):
    X = np.array([[0.41, 0.3, 0.5, 0.2], [-0.39, 0.1, -1.0, 0.0]])
    pa_before = p.Jp * X[0, 3] - p.Mp * p.lp * np.cos(X[0, 1]) * X[0, 2]
    hit = end_stop(X, 0.4, p)
    assert hit.tolist() == [True, False]
    assert X[0, 0] == 0.4 and X[0, 2] == 0.0
    assert p.Jp * X[0, 3] == pytest.approx(pa_before)
    # a cart driven into the stop stays at it
    plant = Plant(p, np.array([0.39, 0.0, 0.0, 0.0]), 1e-3)
    plant.advance(10.0, 500)
    assert plant.X[0] == pytest.approx(0.4)
    assert bool(plant.left_track)


def test_simulate_holds_the_input_between_samples(p):
    calls = []

    def ctl(X):
        calls.append(X.copy())
        return 1.0

    tr = simulate(ctl, np.zeros(4), 0.1, p, dt=1e-3, control_period=5e-3)
    assert len(calls) == 21 and tr.t[-1] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="multiple"):
        simulate(ctl, np.zeros(4), 0.1, p, dt=1e-3, control_period=2.5e-3)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("M", None, "model.M: missing"),
        ("Mp", "heavy", "model.Mp: expected a number"),
        ("lp", -0.3, "model.lp: must be > 0"),
        ("Rm", 0.0, "model.Rm: must be > 0"),
        ("Beq", float("nan"), "model.Beq: must be finite"),
        ("Bp", -1e-3, "model.Bp: must be >= 0"),
        ("g", True, "model.g: expected a number"),
    ],
)
def test_config_validation_names_the_key(tmp_path, key, value, message):
    cfg = load_config()
    values = dict(cfg["model"])
    if value is None:
        del values[key]
    else:
        values[key] = value
    with pytest.raises(ParameterError, match=message.replace(".", r"\.")):
        params_from_mapping(values)
    # and the same through a file
    import yaml

    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"model": values, "limits": cfg["limits"]}}}))
    with pytest.raises(ParameterError, match=message.replace(".", r"\.")):
        load_params(f)


def test_config_validation_rejects_unknown_keys_and_bad_files(tmp_path):
    values = dict(load_config()["model"], Mc=1.0)
    with pytest.raises(ParameterError, match="unknown key"):
        params_from_mapping(values)
    f = tmp_path / "broken.yaml"
    f.write_text("/**: [unclosed")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_params(f)
    f.write_text("foo: 1\n")
    with pytest.raises(ParameterError, match="ros__parameters"):
        load_params(f)


def test_coulomb_friction_stops_a_coasting_cart_sooner(p):
    from sip_plant.params import FrictionParams

    X0 = np.array([0.0, np.pi, 0.3, 0.0])  # pendulum hanging, cart coasting
    free = Plant(p, X0.copy(), 1e-3, end_stops=False)
    dry = Plant(p, X0.copy(), 1e-3, end_stops=False, friction=FrictionParams(Fc_cart=1.0, Fs_cart=1.0))
    free.advance(0.0, 40)
    dry.advance(0.0, 40)
    assert 0 < dry.X[0] < free.X[0]
    assert 0 <= dry.X[2] < free.X[2]
    with pytest.raises(ValueError, match="friction.Fc_cart"):
        FrictionParams(Fc_cart=-1.0)


def test_motor_voltage_inverts_the_motor_force():
    """(2.32) solved for Vm: the voltage back from the force and the speed (the fault suite reads what reached
    the motor so from the plant's states)."""
    from sip_plant.model import motor_force, motor_voltage

    p = load_params()
    rng = np.random.default_rng(0)
    xd, V = rng.uniform(-2.0, 2.0, 1000), rng.uniform(-10.0, 10.0, 1000)
    np.testing.assert_allclose(motor_voltage(xd, motor_force(xd, V, p), p), V, rtol=0, atol=1e-12)
    assert motor_voltage(0.7, motor_force(0.7, 0.0, p), p) == 0.0   # 0 V comes back exactly

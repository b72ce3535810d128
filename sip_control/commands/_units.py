"""Quantities on the command line: SI by default, other units only behind an explicit suffix.

Every ``sip`` command reads a physical value through :func:`quantity`: a plain
number is SI (m, rad, m/s, rad/s, s, V, Hz), a suffix converts explicitly::

    --initial-state 0 5deg 0 0      # alpha = 5 degrees, the rest SI
    --alpha0 180deg                 # the same as --alpha0 3.14159...
    --initial-state 20mm 0 0 0      # x = 0.02 m

A suffix of the wrong kind (``5mm`` for an angle), an unknown one, a value
that is not finite or one outside the option's bounds is refused by argparse
(one error line, exit status 2) before the command does anything.

A negative suffixed value (``-5deg``) is a value, not an option, in every
``sip`` parser (:func:`accept_negative_quantities`).

Parsing only: no import beyond the standard library (``sip --help`` stays fast).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

from sip_control.defaults import INITIAL_STATE_BOUNDS, RT_PRIORITY

__all__ = [
    "KINDS", "STATE_KINDS", "NEGATIVE_VALUE", "accept_negative_quantities", "UnitError", "parse_quantity",
    "quantity", "format_quantity", "format_state", "state_bounds_text", "InitialState", "add_initial_state",
    "add_rt_priority",
]

#: kind -> (its SI unit, {suffix: factor to SI}); the SI unit itself is accepted as a suffix too.
KINDS: dict[str, tuple[str, dict[str, float]]] = {
    "length": ("m", {"m": 1.0, "mm": 1e-3}),
    "angle": ("rad", {"rad": 1.0, "deg": math.pi / 180.0}),
    "velocity": ("m/s", {"m/s": 1.0, "mm/s": 1e-3}),
    "angular velocity": ("rad/s", {"rad/s": 1.0, "deg/s": math.pi / 180.0}),
    "time": ("s", {"s": 1.0, "ms": 1e-3}),
    "voltage": ("V", {"V": 1.0}),
    "frequency": ("Hz", {"Hz": 1.0}),
}
#: The kinds of the state X = [x, alpha, xdot, alphadot].
STATE_KINDS = ("length", "angle", "velocity", "angular velocity")
_STATE_NAMES = ("x", "alpha", "xdot", "alphadot")

_NUMBER = re.compile(
    r"^\s*([+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan))\s*([A-Za-z/]*)\s*$", re.IGNORECASE
)


#: What argparse is to read as a negative value rather than an option: ``-5deg``, ``-20mm``, ``-1e-3``.
NEGATIVE_VALUE = re.compile(r"^-\.?\d")


def accept_negative_quantities(parser: argparse.ArgumentParser) -> None:
    """Let ``parser`` read ``-5deg`` or ``-20mm`` as a value (argparse takes only ``-5`` and ``-0.5`` for one).

    argparse decides from its (long-standing, private) ``_negative_number_matcher`` whether a word
    that starts with ``-`` is an option; no ``sip`` option starts with a digit, so every such word is
    a value.
    """
    parser._negative_number_matcher = NEGATIVE_VALUE  # noqa: SLF001 (the one hook argparse has for it)


class UnitError(ValueError):
    """A value that is not a number of the expected kind."""


def parse_quantity(text: str, kind: str) -> float:
    """The SI value of ``text`` (a number, optionally with a unit suffix of ``kind``).

    Parameters
    ----------
    text : str
        ``"0.1"`` (SI), ``"5deg"``, ``"20 mm"``, ...
    kind : str
        A key of :data:`KINDS`.

    Returns
    -------
    float
        The value in the SI unit of ``kind``, finite.

    Raises
    ------
    UnitError
        If the text is no number, its suffix is not a unit of ``kind``, or the value is not finite.
    """
    si, units = KINDS[kind]
    m = _NUMBER.match(text)
    if m is None:
        raise UnitError(f"{text!r} is not a number (an {kind} in {si}{_suffix_hint(kind)})")
    number, suffix = m.group(1), m.group(2)
    if suffix and suffix not in units:
        other = next((k for k, (_, u) in KINDS.items() if suffix in u), None)
        what = f"a unit of {other}, not of {kind}" if other else "not a known unit"
        raise UnitError(f"{text!r}: {suffix} is {what}; give {si} (a plain number){_suffix_hint(kind)}")
    value = float(number) * units.get(suffix, 1.0)
    if not math.isfinite(value):
        raise UnitError(f"{text!r} is not finite")
    return value


def _suffix_hint(kind: str) -> str:
    si, units = KINDS[kind]
    others = [u for u in units if u != si]
    return f" or a suffix {', '.join(others)}" if others else ""


def quantity(kind: str, *, ge: float | None = None, gt: float | None = None,
             le: float | None = None) -> Callable[[str], float]:
    """An argparse ``type=`` for a quantity of ``kind``, with optional bounds (in SI).

    Parameters
    ----------
    kind : str
        A key of :data:`KINDS`.
    ge, gt, le : float, optional
        The value must be ``>= ge``, ``> gt``, ``<= le``.

    Returns
    -------
    callable
        ``str -> float`` (SI), raising :class:`argparse.ArgumentTypeError` with the reason.
    """
    si = KINDS[kind][0]

    def convert(text: str) -> float:
        try:
            v = parse_quantity(text, kind)
        except UnitError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        if ge is not None and not v >= ge:
            raise argparse.ArgumentTypeError(f"must be >= {ge:g} {si}, got {text}")
        if gt is not None and not v > gt:
            raise argparse.ArgumentTypeError(f"must be > {gt:g} {si}, got {text}")
        if le is not None and not v <= le:
            raise argparse.ArgumentTypeError(f"must be <= {le:g} {si}, got {text}")
        return v

    convert.__name__ = kind
    return convert


def format_quantity(value: float, kind: str) -> str:
    """``value`` (SI) as it would be typed: whole degrees as ``10deg``, anything else as the SI number."""
    if value == 0:
        return "0"
    if kind in ("angle", "angular velocity"):
        deg = math.degrees(value)
        if abs(deg - round(deg)) < 1e-9:
            return f"{round(deg)}deg" + ("/s" if kind == "angular velocity" else "")
    return f"{value:g}"


def format_state(X: Sequence[float]) -> str:
    """An initial state as it would be typed after ``--initial-state`` (``0 10deg 0 0``)."""
    return " ".join(format_quantity(v, k) for v, k in zip(X, STATE_KINDS, strict=True))


def state_bounds_text() -> str:
    """The plausibility bounds of an initial state, for help texts."""
    bx, ba, bv, bw = INITIAL_STATE_BOUNDS
    return f"|x| <= {bx:g} m (the track), |alpha| <= 2 pi rad, |xdot| <= {bv:g} m/s, |alphadot| <= {bw:g} rad/s"


class InitialState(argparse.Action):
    """``--initial-state X ALPHA XDOT ALPHADOT``: four quantities (SI or suffixed), finite and plausible."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        X = []
        for text, kind, name in zip(values, STATE_KINDS, _STATE_NAMES, strict=True):
            try:
                X.append(parse_quantity(text, kind))
            except UnitError as e:
                raise argparse.ArgumentError(self, f"{name}: {e}") from None
        for v, bound, name, kind in zip(X, INITIAL_STATE_BOUNDS, _STATE_NAMES, STATE_KINDS, strict=True):
            if abs(v) > bound:
                raise argparse.ArgumentError(
                    self, f"|{name}| = {abs(v):g} {KINDS[kind][0]} is beyond {bound:g} {KINDS[kind][0]} "
                          f"(bounds: {state_bounds_text()})")
        setattr(namespace, self.dest, X)


def add_initial_state(parser: argparse.ArgumentParser, default: Sequence[float]) -> None:
    """``--initial-state X ALPHA XDOT ALPHADOT`` with ``default`` (SI), its help telling the default and bounds."""
    parser.add_argument(
        "--initial-state", nargs=4, action=InitialState, default=list(default),
        metavar=("X", "ALPHA", "XDOT", "ALPHADOT"),
        help=f"initial state: cart position, pendulum angle (0 upright, pi hanging), cart velocity, pendulum "
             f"rate; SI (m rad m/s rad/s) or suffixed (mm deg mm/s deg/s); within {state_bounds_text()} "
             f"(default {format_state(default)})",
    )


def whole_number(lo: int, hi: int, what: str = "") -> Callable[[str], int]:
    """An argparse ``type=`` for a whole number in ``lo..hi`` (``what``: how the range is told when refused)."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number {lo}..{hi}, got {text!r}") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"expected {what or f'{lo}..{hi}'}, got {n}")
        return n
    return parse


#: An argparse ``type=`` for a SCHED_FIFO priority: 0 (off) or 1..99.
rt_priority_type = whole_number(0, 99, "0 (off) or 1..99")


def add_rt_priority(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority N``: SCHED_FIFO for the loop's nodes (plant, controllers, supervisor) and the recorder one
    below, refused out of 0..99."""
    parser.add_argument("--rt-priority", type=rt_priority_type, default=RT_PRIORITY, metavar="N",
                        help="run the loop's nodes (plant, controllers, supervisor) under SCHED_FIFO at priority "
                             "N and the recorder at N-1 (1-99; needs root, CAP_SYS_NICE or an rtprio limit: "
                             f"README); 0 = normal scheduling (default {RT_PRIORITY}, in real time)")

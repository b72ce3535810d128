"""``sip report``: rerun the experiments and write ``docs/results.md`` with its tables and figures."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

from ._units import quantity

HELP = "rerun the section 3.3, map, cost, experiment and calibration runs; write docs/results.md"

TABLE_3_1 = [((0.75, 4, 0, 0), 0.0003), ((5, 50, 0, 0), 0.002), ((800, 150, 1, 1), 0.1)]
SEED_33 = {"power_series": (30.85, 21.08), "lqr": (23.30, 18.22)}
#: The laws of section 3.3's table: the dissertation's two, (3.24) with the state-dependent B, and Al'brekht's
LAWS_33 = {"lqr": "LQR", "power_series": "(3.32)", "power_series_state_b": "(3.24)", "albrekht": "Al'brekht"}
MAPS = [
    ("fig3_4", ("alpha", "alphadot"), "Fig. 3.4: alpha0 x alphadot0, x0 = xdot0 = 0"),
    ("fig3_5", ("alpha", "x"), "Fig. 3.5: alpha0 x x0, xdot0 = alphadot0 = 0"),
    ("fig3_6", ("x", "xdot"), "Fig. 3.6: x0 x xdot0, alpha0 = alphadot0 = 0, |x| < 400 mm enforced"),
]
MAPS_3D = [
    ("fig3_7_8", ("alpha", "alphadot", "xdot"), "Figs. 3.7/3.8: alpha0 x alphadot0 x xdot0, x0 = 0"),
    ("fig3_9_10", ("x", "alpha", "alphadot"), "Figs. 3.9/3.10: x0 x alpha0 x alphadot0, xdot0 = 0"),
]
#: The laws on the maps, with their names in the text: the dissertation's two, and Al'brekht's (docs/albrekht.md)
MAP_LAWS = {"lqr": "LQR", "power_series": "power series", "albrekht": "Al'brekht"}
REQUIRE_TRACK = {"fig3_6"}  # without the track every such start is recovered


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="docs/results.md", help="the report (default docs/results.md)")
    p.add_argument("--figures", default="docs/figures", help="directory of the figures")
    p.add_argument("--work", default="runs/report", help="directory of the bags of the runs (default runs/report)")
    p.add_argument("--n", type=int, default=121, help="grid points per axis of the maps (default 121)")
    p.add_argument("--step", type=quantity("angle", gt=0), default=math.radians(0.01), metavar="ANGLE",
                   help="angle resolution of section 3.3, rad or with a suffix (default 0.01deg)")
    p.add_argument("--quick", action="store_true", help="small grids and coarse steps (a smoke run)")
    p.add_argument("--reuse-bags", action="store_true",
                   help="analyse the experiments' bags of a previous run under --work instead of running them again")
    p.add_argument("--skip", default="", help="comma-separated sections to skip: s33,maps,cost,experiments,calibration")
    p.add_argument("--experiments-inprocess", action="store_true",
                   help="run the experiments of Tables 3.1-3.4 in-process (the same plant, sensing and "
                        "stabilizer, without the node graph's processes and DDS: much faster)")


def _fmt(a: float) -> str:
    return "—" if a != a else f"{a:.2f}"


def section_33(step: float, quick: bool) -> tuple[str, dict]:
    """First failing initial angle, Table 3.1 weights, with and without the track (section 3.3)."""
    from sip_control.region import Criterion, first_failure_angle
    from sip_control.stabilizers import make_stabilizer
    from sip_plant.params import Limits, load_limits, load_params

    p = load_params()
    lim = load_limits()
    pairs = TABLE_3_1[1:2] if quick else TABLE_3_1
    data: dict = {"rows": []}
    lines = [
        "| Q | R | voltage limit | law | first failing α0 (°) | with \\|x\\| < 400 mm (°) | dissertation (°) "
        "| dissertation with track (°) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    variants = [("±10 V", lim)] + ([] if quick else [("none", Limits(voltage=1e12, track=lim.track))])
    for (Q, R), (vname, limits) in ((qr, v) for qr in pairs for v in variants):
        for law in LAWS_33:
            ctl = make_stabilizer(law, p, list(Q), R)
            a = first_failure_angle(ctl, p, Criterion(), limits, step=step, coarse=max(step, 0.25))
            b = first_failure_angle(ctl, p, Criterion(track=True), limits, step=step, coarse=max(step, 0.25))
            seed = " | ".join(f"{v:.2f}" for v in SEED_33[law]) if law in SEED_33 else "— | —"
            data["rows"].append({"Q": list(Q), "R": R, "voltage_limit": vname, "law": law, "free": a, "track": b})
            lines.append(f"| diag{tuple(Q)} | {R:g} | {vname} | {LAWS_33[law]} | {_fmt(a)} | {_fmt(b)} | {seed} |")
    data["criterion"] = Criterion().describe()
    # sensitivity to the horizon, for the pair used in the maps
    Q, R = TABLE_3_1[1]
    data["horizon"] = {}
    for law in ("lqr", "power_series"):
        ctl = make_stabilizer(law, p, list(Q), R)
        data["horizon"][law] = {
            h: first_failure_angle(ctl, p, Criterion(horizon=h), lim, step=max(step, 0.05), coarse=0.25)
            for h in ((5.0, 20.0) if not quick else (5.0,))
        }
    return "\n".join(lines), data


def discuss_33(data: dict) -> str:
    """What the section 3.3 table shows, from its own numbers."""
    rows = [r for r in data["rows"] if r["voltage_limit"] == "±10 V"]
    lqr = [r for r in rows if r["law"] == "lqr"]
    best = min(lqr, key=lambda r: abs(r["free"] - SEED_33["lqr"][0]) + abs(r["track"] - SEED_33["lqr"][1]))
    ps_best = next(r for r in rows if r["law"] == "power_series" and r["Q"] == best["Q"])
    law_of = {(tuple(r["Q"]), r["law"]): r for r in rows}
    gap = max(abs(law_of[q, "lqr"]["free"] - law_of[q, "power_series"]["free"])
              for q in {tuple(r["Q"]) for r in rows})
    unsat = [r for r in data["rows"] if r["voltage_limit"] == "none"]
    text = [
        f"Under the ±10 V saturation, LQR with Q = diag{tuple(best['Q'])}, R = {best['R']:g} fails first at "
        f"{best['free']:.2f}° ({best['track']:.2f}° with the track), against the dissertation's LQR figures "
        f"23.30° and 18.22°. With the same weights the power-series law (3.32) fails at {ps_best['free']:.2f}° "
        f"({ps_best['track']:.2f}°), not at the dissertation's 30.85° and 21.08°: with the voltage saturated "
        "the two laws "
        f"fail within {gap:.2f}° of each other for every pair, because from such angles both demand far more "
        "than 10 V at once and spend the critical first tenths of a second at the limit, where the law no longer "
        "matters.",
    ]
    if unsat:
        u = {(tuple(r["Q"]), r["law"]): r["free"] for r in unsat}
        pairs = sorted({tuple(r["Q"]) for r in unsat})
        text.append(
            "Without saturation the power-series law does have the larger region, as Kennedy (2015) reports ("
            + "; ".join(f"diag{q}: LQR {u[(q, 'lqr')]:.2f}°, power series {u[(q, 'power_series')]:.2f}°"
                        for q in pairs)
            + "), but the angles are then far larger than the dissertation's."
        )
    text += _others_33(data["rows"])
    h = data.get("horizon", {})
    if h:
        ref = {r["law"]: r["free"] for r in rows if r["Q"] == list(TABLE_3_1[1][0])}
        moved = max(abs(v - ref[law]) for law, d in h.items() for v in d.values())
        text.append(
            "Changing the horizon from 10 s to "
            + " or ".join(f"{float(k):g} s" for k in next(iter(h.values())))
            + f" moves the first failing angle of Q = diag(5, 50, 0, 0), R = 0.002 by at most {moved:.2f}°."
        )
    text.append(
        "No one set of the assumptions above (Q, R, voltage limit, horizon, criterion) reproduces all four of "
        "the dissertation's figures; the angles here are reported as measured, and the model is not tuned to match."
    )
    return " ".join(text)


def _others_33(rows: list[dict]) -> list[str]:
    """Sentences on the laws the dissertation does not have in its table: their angles against LQR's."""
    by = {(r["voltage_limit"], tuple(r["Q"]), r["law"]): r for r in rows}
    text = []
    for law in (k for k in LAWS_33 if k not in SEED_33):
        parts = []
        for vname in dict.fromkeys(r["voltage_limit"] for r in rows):
            d = [(by[vname, q, law][key] - by[vname, q, "lqr"][key])
                 for (v, q, m) in by if v == vname and m == law for key in ("free", "track")]
            d = [x for x in d if x == x]
            if d:
                parts.append(f"{min(d):+.2f}° to {max(d):+.2f}° {'with' if vname != 'none' else 'without'} "
                             "the voltage limit")
        if parts:
            text.append(f"The first failing angle of {LAWS_33[law]} minus LQR's with the same Q, R (free and on "
                        f"the track): {', '.join(parts)}.")
    return text


def section_maps(fig_dir: Path, n: int, quick: bool, link: str = "figures") -> tuple[str, dict]:
    """The maps of Figs. 3.4-3.6 (three laws) and 3.7-3.10 (three axes: LQR and the power-series law (3.32))."""
    from sip_control.commands.region import DEFAULT_RANGES, save_maps
    from sip_control.defaults import Q_DEFAULT, R_DEFAULT
    from sip_control.region import Criterion, grid, region_maps
    from sip_control.stabilizers import make_stabilizer
    from sip_plant.params import load_limits, load_params

    Q, R = TABLE_3_1[1]
    p, limits = load_params(), load_limits()
    controllers = {m: make_stabilizer(m, p, list(Q), R) for m in MAP_LAWS}
    out_lines = []
    data = {}
    for name, axes, caption in MAPS:
        criterion = Criterion(horizon=3.0 if quick else 10.0, track=name in REQUIRE_TRACK)
        X0, values = grid({a: (*DEFAULT_RANGES[a], n) for a in axes})
        t0 = time.monotonic()
        maps, figures = region_maps(controllers, X0, tuple(len(v) for v in values), p, criterion, limits,
                                    dt=1e-3, control_period=1e-3)
        el = time.monotonic() - t0
        res = {"criterion": criterion.describe(), "Q": list(Q), "R": R, "voltage_limit": limits.voltage,
               "dt": 1e-3, "rate": 1000.0, **figures}
        save_maps(str(fig_dir / name), list(axes), values, maps, res)
        data[name] = dict(res, seconds=el)
        fr = res["stabilized_fraction"]
        out_lines.append(
            f"![{caption}]({link}/{name}.png)\n\n{caption}; {n}×{n} initial states, "
            "stabilized: " + ", ".join(f"{MAP_LAWS[m]} {100 * fr[m]:.1f}%" for m in MAP_LAWS)
            + f" of the grid ({el:.0f} s for the three).\n"
        )
    # Figs. 3.7-3.10: three axes, the default weights, LQR and the power-series law as the dissertation
    n3 = 11 if quick else 61
    laws3 = {m: make_stabilizer(m, p, list(Q_DEFAULT), R_DEFAULT) for m in ("lqr", "power_series")}
    criterion = Criterion(horizon=3.0 if quick else 10.0)
    for name, axes, caption in MAPS_3D:
        X0, values = grid({a: (*DEFAULT_RANGES[a], n3) for a in axes})
        t0 = time.monotonic()
        maps, figures = region_maps(laws3, X0, tuple(len(v) for v in values), p, criterion, limits,
                                    dt=1e-3, control_period=1e-3)
        el = time.monotonic() - t0
        res = {"criterion": criterion.describe(), "Q": list(Q_DEFAULT), "R": R_DEFAULT,
               "voltage_limit": limits.voltage, "dt": 1e-3, "rate": 1000.0, **figures}
        save_maps(str(fig_dir / name), list(axes), values, maps, res)
        data[name] = dict(res, seconds=el)
        fr = res["stabilized_fraction"]
        out_lines.append(
            f"![{caption}]({link}/{name}.png)\n\n{caption}; {n3}×{n3}×{n3} initial states, Q = "
            f"diag{tuple(Q_DEFAULT)}, R = {R_DEFAULT:g}; stabilized: LQR {100 * fr['lqr']:.1f}%, power series "
            f"{100 * fr['power_series']:.1f}% of the grid ({el:.0f} s for both).\n"
        )
    return "\n".join(out_lines), data


def section_experiments(work: Path, quick: bool, reuse: bool = False, inprocess: bool = False) -> tuple[str, dict]:
    """Tables 3.1-3.4 on the simulated plant as real as the lab's (sections 3.5.1-3.5.3).

    From node-graph runs in lockstep (default) or in-process
    (:func:`sip_control.experiments.simulate_experiment`).
    """
    from sip_control.experiments import (
        CALIBRATION_ROW,
        DURATION,
        EXPERIMENTS,
        SEED,
        SENSING,
        START_OFFSET_COUNTS,
        row_distance,
        run_experiment,
        simulate_experiment,
    )
    from sip_plant.params import load_amplifier, load_friction

    exps = [e for e in EXPERIMENTS if e.key in ("t31_3_power_series", "t34_lqr")] if quick else EXPERIMENTS
    results = {}
    for e in exps:
        print(f"  experiment {e.key} ...", file=sys.stderr)
        results[e.key] = simulate_experiment(e) if inprocess else run_experiment(e, work / "experiments", reuse=reuse)
        results[e.key]["worst"] = 10 ** row_distance(results[e.key], SEED[e.key])[1]
    cols = [("x", "mm"), ("a", "°"), ("xd", "mm/s"), ("ad", "°/s"), ("xa", "mm"), ("aa", "°"), ("xda", "mm/s"),
            ("ada", "°/s"), ("V", "V"), ("Va", "V"), ("Vi", "V s")]
    names = {"x": "\\|x\\|max", "a": "\\|α\\|max", "xd": "\\|ẋ\\|max", "ad": "\\|α̇\\|max",
             "xa": "\\|x\\|avg", "aa": "\\|α\\|avg", "xda": "\\|ẋ\\|avg", "ada": "\\|α̇\\|avg",
             "V": "Vmax", "Va": "\\|Vm\\|avg", "Vi": "∫\\|Vm\\|dt"}

    def cell(v) -> str:
        return "—" if v is None else (f"{v:.3g}" if abs(v) < 100 else f"{v:.1f}")

    lines = [
        "| table | law | Q | R | pulse | " + " | ".join(f"{names[c]} ({u})" for c, u in cols)
        + " | worst factor |",
        "|---|---|---|---|---|" + "---|" * len(cols) + "---|",
    ]
    for e in exps:
        r, s = results[e.key], SEED.get(e.key, {})
        head = f"| {e.table} | {e.method} | diag{e.Q} | {e.R:g} | {'1.5°' if e.pulse else '—'} |"
        mark = " (calibration row)" if e.key == CALIBRATION_ROW else ""
        lines.append(head + " ".join(f" {cell(r[c])} |" for c, _ in cols) + f" {r['worst']:.2f}{mark} |")
        lines.append("| | *dissertation* | | | |" + " ".join(f" *{cell(s.get(c))}* |" for c, _ in cols) + " |")
    fr, amp = load_friction(), load_amplifier()
    lqr = [e.key for e in exps if e.method == "lqr"]
    within = [k for k in lqr if results[k]["worst"] <= 3.0]
    how = (f"a {DURATION:g} s run in-process (`sip report --experiments-inprocess`: the plant, the encoders and the "
           "stabilizer of the node graph, in one process)" if inprocess else
           f"a {DURATION:g} s lockstep run of the node graph, recorded by the recorder")
    text = (
        f"Each row: {how}, analysed over the whole run. The simulated plant adds to the model what an apparatus "
        "has and the model lacks, each an assumption stated here: encoder quantization only "
        "(2.275e-5 m and 2π/4096 rad per count, "
        f"`sip_plant/sensing.py`; {SENSING['sensing_noise']:g} counts of added noise), rates by a filtered "
        f"difference at {SENSING['sensing_cutoff']:g} Hz; dry friction with stiction (`config/sip.yaml`, "
        f"`friction`; `docs/model.md`): on the cart Fc = {fr.Fc_cart:g} N sliding, Fs = {fr.Fs_cart:g} N "
        f"breakaway, at the pendulum axis {fr.Tc_pend:g} N m and {fr.Ts_pend:g} N m; the amplifier's ±10 V and a "
        f"delay of {amp.delay_samples} control sample(s) (`amplifier`). A run from rest starts "
        f"{START_OFFSET_COUNTS[1]:g} pendulum count(s) and {START_OFFSET_COUNTS[0]:g} cart counts off upright: "
        "the motion is excited by that offset and by friction, not by noise. "
        f"The cart's Coulomb friction and the filter's cut-off were calibrated once, on the row {CALIBRATION_ROW} "
        "(`sip calibrate --friction`, `docs/model.md`); every other row is a prediction. The pulse adds 1.5° to "
        "the angle at t = 5 s; it is an instantaneous jump, the dissertation's of unstated shape, and through the "
        "velocity filter it appears as a rate spike that saturates the voltage for the first samples (the |α̇|max "
        "and Vmax of the pulse rows). The italic rows "
        "are the dissertation's experimental figures (— where the text used here lacks them). *Worst factor*: "
        "the largest ratio, either way, between a figure of ours and the dissertation's in that row. "
        f"Of the {len(lqr)} LQR rows, {len(within)} are within a factor of 3 in every column"
        + (f" ({', '.join(within)})" if within else "") + ". "
        + _beyond_three(exps, results, SEED, names) + "\n\n"
        + "\n".join(lines)
    )
    return text, results


def _beyond_three(exps, results: dict, seed: dict, names: dict) -> str:
    """One sentence naming, for each row more than a factor of 3 off, its worst column and both figures."""
    out = []
    for e in exps:
        r, s = results[e.key], seed[e.key]
        ratios = {c: max(r[c] / v, v / r[c]) if r[c] > 0 else math.inf for c, v in s.items() if v is not None}
        c = max(ratios, key=ratios.get)
        if ratios[c] > 3.0:
            out.append(f"{e.key} ({names[c].replace(chr(92), '')} {r[c]:.3g} against {s[c]:.3g})")
    return ("Beyond a factor of 3, by their worst column: " + "; ".join(out) + ".") if out else ""


def section_calibration(fig_dir: Path, work: Path, link: str = "figures") -> tuple[str, dict]:
    """sip calibrate on a simulated excitation bag with known parameters."""
    from msg_adapters.bag import write_run_bag
    from sip_control.calibrate import calibrate_bag, excitation_run
    from sip_control.commands.calibrate import plot_residuals
    from sip_plant.params import load_params

    bag = work / "calibration_bag"
    if bag.exists():
        shutil.rmtree(bag)
    p0 = load_params(None)
    t, X, Vm = excitation_run(p0.replace(Beq=6.1, Bp=0.0021), duration=20.0, seed=0)
    write_run_bag(str(bag), t, X, Vm, applied=Vm)
    fit = calibrate_bag(str(bag), p0)
    plot_residuals(fit, str(fig_dir / "calibration.png"))
    res = fit.as_dict()
    lines = ["| parameter | config | true (simulated plant) | fit | std | error |", "|---|---|---|---|---|---|"]
    for name, true in (("Beq", 6.1), ("Bp", 0.0021)):
        d = res["parameters"][name]
        lines.append(
            f"| {name} | {d['nominal']:g} | {true:g} | {d['value']:.5g} | {d['std']:.2g} | "
            f"{100 * (d['value'] - true) / true:+.2f}% |"
        )
    lines.append(f"\n![calibration residuals]({link}/calibration.png)\n")
    return "\n".join(lines), res


def figure_link(fig_dir: Path, out: Path) -> str:
    """The figures' directory as the report links it: relative to the report's own directory."""
    return Path(os.path.relpath(fig_dir.resolve(), out.resolve().parent)).as_posix()


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    fig_dir = Path(args.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    n = 31 if args.quick else args.n
    step = 0.25 if args.quick else math.degrees(args.step)  # section 3.3 scans in degrees, as the text
    parts: dict[str, str] = {}
    data: dict = {}
    t_all = time.monotonic()
    if "s33" not in skip:
        print("section 3.3: first failing angles ...", file=sys.stderr)
        parts["s33"], data["s33"] = section_33(step, args.quick)
    if "maps" not in skip:
        print("maps of Figs. 3.4-3.6 ...", file=sys.stderr)
        parts["maps"], data["maps"] = section_maps(fig_dir, n, args.quick, figure_link(fig_dir, Path(args.out)))
    if "cost" not in skip:
        from ._report_cost import section_cost

        print("cost along the trajectories ...", file=sys.stderr)
        parts["cost"], data["cost"] = section_cost(TABLE_3_1[1][0], TABLE_3_1[1][1], args.quick)
    if "experiments" not in skip:
        print("experiments of Tables 3.1-3.4 ...", file=sys.stderr)
        parts["experiments"], data["experiments"] = section_experiments(work, args.quick, args.reuse_bags,
                                                                        args.experiments_inprocess)
    if "calibration" not in skip:
        print("calibration ...", file=sys.stderr)
        link = figure_link(fig_dir, Path(args.out))
        parts["calibration"], data["calibration"] = section_calibration(fig_dir, work, link)
    previous = fig_dir / "results.json"
    if skip and previous.is_file():
        # a skipped section keeps what the last run wrote, so that one section can be rerun alone
        old = json.loads(previous.read_text())
        for name in skip:
            if name in old.get("parts", {}):
                parts[name], data[name] = old["parts"][name], old["data"][name]
    order = ["s33", "maps", "cost", "experiments", "calibration"]
    parts = {k: parts[k] for k in order if k in parts}
    text = render(parts, data, time.monotonic() - t_all, args)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    previous.write_text(json.dumps({"parts": parts, "data": data}, indent=2, default=float))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def render(parts: dict[str, str], data: dict, seconds: float, args: argparse.Namespace) -> str:
    flags = (" --quick" if args.quick else "") + (" --reuse-bags" if args.reuse_bags else "")
    flags += " --experiments-inprocess" if getattr(args, "experiments_inprocess", False) else ""
    flags += f" --skip {args.skip}" if args.skip else ""
    doc = [
        "# Results",
        "",
        "The tables and figures of Chapters 2 and 3 of Kennedy (2015)¹ (sections 2.3 and 3.3, Figs. 3.4–3.6,",
        "Tables 3.1–3.4), rerun on the model of this package; equation, table and figure numbers are the",
        "dissertation's. Everything on this page is produced by `sip report`; rerun it to regenerate the page and",
        f"`docs/figures/` (model parameters: `config/sip.yaml`). This page was last written by `sip report{flags}`",
        f"in {seconds / 60:.1f} min on a 2-core machine shared with other work"
        + ("; the sections it skipped are those of the previous run" if args.skip else "")
        + ("; `--reuse-bags` analysed the bags recorded by the previous run" if args.reuse_bags else "") + ".",
        "",
    ]
    if "s33" in parts:
        doc += [
            "## Section 3.3: the first initial angle a stabilizer cannot recover",
            "",
            "Initial state `[0, α0, 0, 0]`; RK4 at 1 ms, controller at 1 kHz, voltage held between samples.",
            f"Criterion: {data['s33']['criterion']}.",
            "The dissertation's figures are for one Q, R and voltage limit, which it does not state.",
            "",
            parts["s33"],
            "",
            discuss_33(data["s33"]),
            "",
        ]
    if "maps" in parts:
        doc += [
            "## Stability regions (Figs. 3.4–3.10): LQR, the power-series law (3.32) and Al'brekht's",
            "",
            "Q = diag(5, 50, 0, 0), R = 0.002 (the Table 3.1 pair whose LQR first-failure angles match the",
            "dissertation's), ±10 V, track not enforced, same criterion as above. Blue: LQR; red: power series;",
            "green: Al'brekht's law (docs/albrekht.md), which the dissertation does not have.",
            "",
            parts["maps"],
        ]
    if "cost" in parts:
        from ._report_cost import discuss

        doc += [
            "## Cost along the trajectories: LQR, (3.32), (3.24) and Al'brekht's",
            "",
            "The cost (3.4), J = ∫ (XᵀQX + R u²) dt, that each law incurs from `[0, α0, 0, 0]`, with the Q and R",
            "all four are designed for, Q = diag(5, 50, 0, 0), R = 0.002; RK4 at 1 ms, controller at 1 kHz, u the",
            "applied voltage (saturated where there is a limit), the cart free of end stops",
            "(`sip_control.cost.cost_to_go`). Each trajectory runs until XᵀPX has fallen to 1e-5 of its initial",
            "value, and XᵀPX there is added as the rest of the cost. Every cost is divided by X0ᵀPX0, LQR's optimal",
            "value for the linearized model, which every law's cost must approach as α0 → 0: the offset left at",
            "0.1° is the sampling's (it falls tenfold at 0.1 ms, last table). (X0ᵀPX0 + V4) / X0ᵀPX0 is",
            "Al'brekht's optimal value of the nonlinear model to fourth order (continuous control, no limit).",
            "—: not recovered (fell, or not settled within 30 s); †: the cart reached |x| = 400 mm, so the start",
            "fails with the track enforced. *Lowest*: the law of the lowest cost, *tie* when the costs are within",
            "1e-6 of each other; *on the track*: among the starts that stayed on it. The angles: a fixed set and,",
            "for each law, one step (0.05°) below each of its first failing angles. The continuous-time costs",
            "against the optimum of a boundary-value solve are in docs/albrekht.md. This section alone is rerun",
            "by `sip report --skip s33,maps,experiments,calibration` (1–2 min).",
            "",
            parts["cost"],
            "",
            discuss(data["cost"]),
            "",
        ]
    if "experiments" in parts:
        doc += [
            "## Stabilization and disturbance experiments (Tables 3.1–3.4)",
            "",
            parts["experiments"],
            "",
        ]
    if "calibration" in parts:
        doc += [
            "## Model calibration (section 2.3)",
            "",
            "`sip calibrate` on a simulated calibration experiment (multisine drive of the cart with the",
            "pendulum hanging, then free decay), with encoder quantization (the resolutions of",
            "`sip_plant/sensing.py`) and 0.5-count noise, made with Beq and Bp different from the config file:",
            "",
            parts["calibration"],
        ]
    doc += [
        "",
        "¹ E. A. Kennedy, *Swing-up and Stabilization of a Single Inverted Pendulum: Real-Time Implementation*,",
        "PhD dissertation, North Carolina State University, 2015.",
    ]
    return "\n".join(doc) + "\n"

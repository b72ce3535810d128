"""sip report's pieces: the experiment definitions and the section 3.3 discussion."""

from __future__ import annotations

import math

from sip_control.commands.report import discuss_33
from sip_control.experiments import EXPERIMENTS, PULSE, SEED, graph_options


def test_every_experiment_has_the_seeds_figures_and_a_valid_graph(tmp_path):
    assert {e.key for e in EXPERIMENTS} == set(SEED)
    for e in EXPERIMENTS:
        o = graph_options(e, tmp_path / e.key)
        assert o.clock == "lockstep" and o.record and o.method == e.method
        plant = " ".join(o.extra["plant_sim"])
        assert "sensing:=true" in plant
        assert ("disturbance_schedule" in plant) == e.pulse
        assert f"R:={e.R!r}" in o.extra["stabilizer"]
    assert math.isclose(math.degrees(PULSE), 1.5)


def test_discussion_is_made_of_the_tables_numbers():
    rows = []
    for Q, R, lqr, ps in (((0.75, 4, 0, 0), 3e-4, (23.1, 18.0), (23.0, 18.1)),
                          ((5, 50, 0, 0), 2e-3, (23.3, 18.2), (23.2, 18.3))):
        rows.append({"Q": list(Q), "R": R, "voltage_limit": "±10 V", "law": "lqr", "free": lqr[0], "track": lqr[1]})
        rows.append({"Q": list(Q), "R": R, "voltage_limit": "±10 V", "law": "power_series", "free": ps[0],
                     "track": ps[1]})
    text = discuss_33({"rows": rows, "horizon": {"lqr": {5.0: 23.4}, "power_series": {5.0: 23.2}}})
    assert "Q = diag(5, 50, 0, 0), R = 0.002 fails first at 23.30°" in text  # the closest to the seed
    assert "fail within 0.10° of each other" in text
    assert "by at most 0.10°" in text

"""sip calibrate: recover Beq and Bp from a simulated bag with quantization and noise."""

from __future__ import annotations

import json

import numpy as np
import pytest

from msg_adapters.bag import write_run_bag
from sip_control.calibrate import calibrate, excitation_run
from sip_control.cli import main
from sip_plant.params import load_params


def test_calibrate_recovers_Beq_and_Bp_from_a_simulated_bag(tmp_path, capsys):
    bag = tmp_path / "excite"
    # the "true" plant differs from config/sip.yaml (Beq 5.4, Bp 0.0024) by 10-15 %
    assert main(["calibrate", "--make-bag", str(bag), "--true", "Beq=6.1", "--true", "Bp=0.0021",
                 "--duration", "12", "--seed", "3"]) == 0
    capsys.readouterr()
    png = tmp_path / "res.png"
    assert main(["calibrate", str(bag), "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    beq, bp = out["parameters"]["Beq"], out["parameters"]["Bp"]
    assert beq["value"] == pytest.approx(6.1, rel=0.05)
    assert bp["value"] == pytest.approx(0.0021, rel=0.05)
    # the stated confidence covers the truth and is not vacuous
    assert beq["ci95"][0] < 6.1 < beq["ci95"][1] or abs(beq["value"] - 6.1) < 3 * beq["std"] + 1e-3
    assert 0 < bp["std"] < 0.1 * bp["value"]
    # residuals at the encoder-count scale
    assert out["rms_x_m"] < 5 * 2.275e-5
    assert png.stat().st_size > 1000


def test_calibrate_is_exact_on_exact_data():
    p = load_params()
    true = p.replace(Beq=4.9, Bp=0.0027)
    t, X, V = excitation_run(true, duration=6.0, counts=None, noise_counts=0.0)
    r = calibrate(t, X, V, p)
    np.testing.assert_allclose(r.values, [4.9, 0.0027], rtol=1e-4)


def test_calibrate_rejects_bad_requests(tmp_path, capsys):
    p = load_params()
    t, X, V = excitation_run(p, duration=2.0)
    with pytest.raises(ValueError, match="cannot fit"):
        calibrate(t, X, V, p, names=("Mc",))
    with pytest.raises(ValueError, match="uniformly"):
        calibrate(np.r_[t[:10], t[12:]], np.r_[X[:10], X[12:]], np.r_[V[:10], V[12:]], p)
    # a bag without the applied voltage cannot be calibrated from
    bag = tmp_path / "novolt"
    write_run_bag(bag, t, X)
    assert main(["calibrate", str(bag)]) == 2
    assert "applied_voltage" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path / "missing")]) == 2
    assert "sip calibrate:" in capsys.readouterr().err

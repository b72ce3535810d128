"""Bad configuration and bad bags: a clear message and a failing exit status, never a traceback."""

from __future__ import annotations

import pytest
from fault_harness import run_and_check


@pytest.mark.ros
@pytest.mark.slow
def test_broken_params_files_and_config(ros_env, tmp_path, fault_lines):
    results = run_and_check("config", tmp_path, fault_lines)
    assert {r.fault for r in results} >= {"params file: malformed YAML", "params file: wrong type",
                                          "config: missing model value (Mp)",
                                          "config: non-physical value (M = -0.94)"}


def test_broken_bags_given_to_analyze(tmp_path, fault_lines):
    results = run_and_check("bags", tmp_path, fault_lines)
    assert len(results) == 4 and all("sip analyze: error" in r.detail for r in results)

"""Running a group of :mod:`sip_control.faults` from a test and asserting every outcome."""

from __future__ import annotations

from pathlib import Path

from sip_control.faults import format_result, run_groups, summary

#: The tests' plant rate (Hz): the graph at 500 Hz does not keep up on a loaded 2-core machine (steps
#: without a fresh command above 70 % at load 12), which makes the real-time loop fail for reasons that
#: are not the injected fault. ``sip faults`` measures at 500 Hz.
RATE = 100.0


def run_and_check(group: str, tmp: Path, lines: list[str]) -> list:
    """Run one scenario group; fail with every line if any fault was not handled as designed."""
    results = run_groups([group], tmp, rate=RATE)
    text = [format_result(r) for r in results]
    lines.extend(text)
    assert results, f"group {group} produced no results"
    bad = [t for r, t in zip(results, text, strict=True) if not r.ok]
    assert not bad, f"{group}: not handled as designed:\n" + "\n".join(bad) + "\n\nall:\n" + "\n".join(text) \
        + "\n" + summary(results) + f"\nlogs and bags under {tmp}"
    return results

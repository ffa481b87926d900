"""The whole harness against an HCU the bench is not told of, and against the ECMS HCU: the soak
lane (`pytest -m soak tests`).

The first takes about 7 minutes here, more on a loaded host (a warm-up in which the bench's driver
learns the HCU, then all of harness/ at 3x, then what the bench could not judge again at lower
scales), the second about 6, so neither is in the README's test command; the bus lane's
`tests/test_harness_bench.py` drives the same plain HCU through the same endpoint on a selection,
and the README's command runs the whole harness against our rule-based HCU.
"""

import sys

import pytest
from nested_harness import FALLBACK_SCALES, PLAIN, run_harness, verdicts, without_isg_hil

pytestmark = pytest.mark.soak


def test_the_whole_harness_passes_an_hcu_it_is_not_told_of(tmp_path):
    """The plain HCU (python-can, cantools, can-isotp and udsoncan; isg_hil refused at import) with a
    progressive pedal map (alpha^2.2) and regeneration nobody told the bench, through the socketcand
    endpoint: by default the bench's driver learns it in a warm-up on the NEDC's first ECE-15 and
    starts each bench from there, and every requirement of harness/ passes, its diagnostics too: an
    HCU written from the DBC and harness/requirements.toml alone is judged on what it does, not on
    what the bench assumed of it. The report says what the driver knew. A test the bench could not
    judge (an error: it overran, or this normal-priority HCU waited for a CPU, in every attempt) is
    driven again alone at each lower scale of FALLBACK_SCALES, after its own warm-up; a failure stands."""
    command = f"{without_isg_hil(PLAIN)} --pedal progressive:2.2 --regen1 8 --regen2 35 --regen-min-rpm 1200"
    extra = ("--hcu-via", "socketcand")
    (tmp_path / "at-3x").mkdir()
    proc, junit, out = run_harness(tmp_path / "at-3x", ["harness"], command, "3", extra, None, 1800)
    assert "knew the HCU's pedal map and regeneration as: learned, in a warm-up on nedc_first_ece" in proc.stdout
    warm_up = next(out.glob("warm-up-*"))
    assert "pedal-map and" in next(warm_up.rglob("learned_hcu.toml")).read_text()
    seen = verdicts(junit)
    assert seen and any("test_diagnostics" in node for node in seen), "the diagnostics were not run"
    tried = []
    for scale in FALLBACK_SCALES:
        again = sorted(node for node, v in seen.items() if v == "error")
        if not again:
            break
        tried.append(f"{len(again)} at {scale}x")
        (tmp_path / f"at-{scale}x").mkdir()
        proc, junit, _ = run_harness(tmp_path / f"at-{scale}x", again, command, scale, extra, None, 1800)
        seen.update({node: v for node, v in verdicts(junit).items() if node in again})
    not_passed = {node: v for node, v in seen.items() if v != "passed"}
    assert not not_passed, f"{not_passed} (driven again: {', '.join(tried) or 'none'})\n{proc.stdout[-3000:]}"


def test_the_whole_harness_passes_the_ecms_hcu(tmp_path):
    """Our ECMS HCU (`isg-hil hcu --strategy ecms`) behind the bus as the rule-based one is: every
    requirement of harness/ passes at 3x, a test the bench could not judge there run again at 1x
    (the plugin's --fallback-time-scale), the bench's driver told our pedal map and regeneration,
    which the ECMS HCU shares."""
    ecms = f"{sys.executable} -m isg_hil.cli hcu --strategy ecms"
    proc, junit, _ = run_harness(tmp_path, ["harness"], ecms, "3", ("--fallback-time-scale", "1"), "ours", 1800)
    seen = verdicts(junit)
    assert seen and any("test_diagnostics" in node for node in seen), "the diagnostics were not run"
    not_passed = {node: v for node, v in seen.items() if v != "passed"}
    assert proc.returncode == 0 and not not_passed, f"{not_passed}\n{proc.stdout[-3000:]}"

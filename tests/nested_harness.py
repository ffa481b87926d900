"""Nested harness runs for the tests of the harness itself (tests/test_harness*.py).

A nested run is `pytest harness/... --hcu-cmd ...` in a subprocess, judged by its output, its
JUnit report and the plugin's tally line; a run that did not give the verdict its case needs is
driven again at a lower time scale (`judged_run`), so that no proof silently does not count.
"""

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# time scale of the nested harness runs (the one CI runs the harness at); a run that did not judge
# what its case needs is run again at each lower scale of FALLBACK_SCALES, so that no proof silently
# does not count (`judged_run`); ISG_HIL_NESTED_TIME_SCALE=1 runs them at real time (harness/README.md
# quotes such a run)
SCALE = os.environ.get("ISG_HIL_NESTED_TIME_SCALE", "3")
FALLBACK_SCALES = ("2", "1")
# the plugin's last line: how many tests of the nested run ended in each verdict
TALLY = re.compile(r"isg-hil harness: \d+ tests: (\d+) passed, (\d+) failed, (\d+) inconclusive, "
                   r"(\d+) error \(bench overran\), (\d+) error \(HCU starved\)")

PLAIN = ROOT / "tests" / "hcus" / "plain_hcu.py"


def not_judged(proc, needs: str) -> str | None:
    """Why a nested run did not give the verdict its case `needs`, or None.

    - "failure" (a proof): a run without a failure that ended inconclusive or in a bench error has
      not shown the fault (a faulty HCU without debounce sets its DTC at a late frame of a loaded
      host, before the fault the test injects: a precondition not met);
    - "pass": a run that ended in a bench error has not shown the HCU passing;
    - "starved": the bench itself overran, so the HCU's starvation was not what ended the run."""
    tally = TALLY.search(proc.stdout)
    if tally is None:
        return None                         # no harness summary: the assertions report the run as it is
    passed, failed, inconclusive, overran, starved = map(int, tally.groups())
    if needs == "failure" and not failed and (inconclusive or overran or starved):
        return f"{inconclusive} inconclusive, {overran + starved} bench error(s), no failure"
    if needs == "pass" and (overran or starved):
        return f"{overran + starved} bench error(s)"
    if needs == "starved" and overran:
        return f"{overran} bench overrun error(s)"
    return None


def judged(proc, needs: str):
    """A nested run that did not judge fails the test that needed its verdict, with the reason."""
    why = not_judged(proc, needs)
    if why is not None:
        pytest.fail(f"the nested harness run did not judge the HCU ({why}), also at the lowest time scale: "
                    f"the proof was not made\n{proc.stdout[-2000:]}")
    return proc


def judged_run(tmp_path, selection, hcu_cmd, needs: str, extra=(), knowledge="ours", scale=SCALE, timeout_s=600):
    """`run_harness` at `scale`, and again at each lower scale of FALLBACK_SCALES while it did not give the
    verdict it `needs` (`not_judged`: a loaded host); the first run that did is returned, else the test fails."""
    scales = [scale] + [s for s in FALLBACK_SCALES if float(s) < float(scale)]
    for scale in scales:
        where = tmp_path / f"at-{scale}x"
        where.mkdir()
        proc, junit, out = run_harness(where, selection, hcu_cmd, scale, extra, knowledge, timeout_s)
        if not_judged(proc, needs) is None:
            return proc, junit, out
    judged(proc, needs)


def run_harness(tmp_path, selection, hcu_cmd, scale=SCALE, extra=(), knowledge="ours", timeout_s=600):
    """A nested harness run; with `hcu_cmd` the bench's driver is told `knowledge` (ours: our HCU
    with one fault has our pedal map), or None: the harness's default for an HCU not ours (learn)."""
    junit = tmp_path / "junit.xml"
    out = tmp_path / "results"
    selections = [selection] if isinstance(selection, str) else list(selection)
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *selections, "--time-scale", scale,
               "--harness-out", str(out), "--junitxml", str(junit), *extra]
    if hcu_cmd:
        command += ["--hcu-cmd", hcu_cmd]
        if knowledge is not None and "--hcu-knowledge" not in extra:
            command += ["--hcu-knowledge", knowledge]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    return proc, junit, out


def without_isg_hil(script: Path) -> str:
    """A command that runs `script` as a process with only public libraries would
    (tests/hcus/isolated.py: no isg_hil importable, the environment's PYTHON* variables ignored)."""
    import sysconfig

    return f"{sys.executable} -I -S {ROOT / 'tests' / 'hcus' / 'isolated.py'} {sysconfig.get_paths()['purelib']} {script}"


def verdicts(junit: Path) -> dict[str, str]:
    """Each test of a nested run's JUnit report by node ID: passed, failed, error (the bench's, as the
    plugin reports an attempt that was never clean) or skipped."""
    out = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        node = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name', '')}"
        out[node] = next((verdict for tag, verdict in (("failure", "failed"), ("error", "error"), ("skipped", "skipped"))
                          if list(case.iter(tag))), "passed")
    return out

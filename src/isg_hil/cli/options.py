"""The options and value types several `isg-hil` verbs share, defined once.

Every type gives argparse a one-line error that names the value (`must be > 0, got -1`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from isg_hil.cycles import CYCLES
from isg_hil.options import DRIVERS, REGEN_MODES, VARIANTS
from isg_hil.config import Hcu, choices_of


def number(convert, accept, requirement: str, what: str):
    """An argparse type: `convert` the text, then check it with `accept` (one-line errors)."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"must be {requirement}, got {text}")
        return value

    return parse


positive_float = number(float, lambda x: x > 0, "> 0", "a number")
seconds = number(float, lambda x: x >= 0, ">= 0", "a number of seconds")
repeat = number(int, lambda x: x >= 1, "at least 1", "a whole number")


def share(text: str) -> float:
    """A share in [0, 1)."""
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a share in [0, 1), got {text!r}")
    return value


def tolerance(text: str) -> tuple[str, float]:
    """SIGNAL=TOLERANCE, the tolerance >= 0."""
    name, sep, value = text.partition("=")
    try:
        tol = float(value)
    except ValueError:
        tol = -1.0
    if not sep or not name or tol < 0:
        raise argparse.ArgumentTypeError(f"expected SIGNAL=TOLERANCE (>= 0), got {text!r}")
    return name, tol


def add_ecus(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory (default: the repository's ecus/)")


def add_strategy(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strategy", default=None, choices=choices_of(Hcu, "strategy"),
                   help="the HCU's torque split: rule (eq. 9-12) or ecms (default: hcu.toml's strategy)")


def add_segment(p: argparse.ArgumentParser) -> None:
    """--cycle, --from, --to."""
    p.add_argument("--cycle", default="nedc", choices=sorted(CYCLES), help="drive cycle (default nedc)")
    p.add_argument("--from", dest="t_from", type=seconds, default=None, metavar="S", help="start of the segment (s)")
    p.add_argument("--to", dest="t_to", type=seconds, default=None, metavar="S", help="end of the segment (s)")


def add_run(p: argparse.ArgumentParser) -> None:
    """What a run drives (simulate, plant, run): the cycle and its segment, the models, the calibration."""
    add_segment(p)
    p.add_argument("--repeat", type=repeat, default=1, help="run the cycle N times in series (default 1)")
    p.add_argument("--driver", default="lookahead", choices=DRIVERS, help="driver model (default lookahead)")
    p.add_argument("--regen", default="reg3", choices=REGEN_MODES, help="regenerative braking (default reg3)")
    p.add_argument("--variant", default="torquesplit", choices=list(VARIANTS), help="vehicle variant of Table 3")
    add_strategy(p)
    p.add_argument("--dt", type=positive_float, default=0.001, metavar="SECONDS", help="plant step (default 0.001)")
    p.add_argument("--soc", type=float, default=None, help="initial SoC (default bms.toml soc_initial)")
    add_ecus(p)
    p.add_argument("--plant-fmu", type=Path, default=None, metavar="PATH.fmu",
                   help="an FMI 2.0 co-simulation FMU as the plant (docs/fmu.md); needs --fmu-map")
    p.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.toml",
                   help="the FMU's variables for the plant's inputs and outputs, units, signs, parameters")


def add_bus(p: argparse.ArgumentParser) -> None:
    """Which bus, which contract, how fast (plant, run, hcu, replay)."""
    p.add_argument("--interface", default=None,
                   help="python-can interface (default: python-can's config, else socketcan on vcan0 if it "
                        "exists, else the embedded bus; 'embedded' forces it)")
    p.add_argument("--channel", default=None, help="python-can channel (e.g. vcan0)")
    p.add_argument("--dbc", type=Path, default=None, help="bus contract (default dbc/isg_hybrid.dbc)")
    p.add_argument("--time-scale", type=positive_float, default=1.0, metavar="K",
                   help="run K times faster than wall time (default 1)")


def add_bench(p: argparse.ArgumentParser) -> None:
    """What the plant process of a bus run writes and injects (plant, run)."""
    p.add_argument("--trace", type=Path, default=None, help="candump -L trace of every frame (default OUT/trace.log)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<timestamp>)")
    p.add_argument("--hcu-wait", type=seconds, default=30.0, metavar="S",
                   help="wall seconds to wait for the HCU's first frames (default 30)")
    p.add_argument("--no-ui", action="store_true",
                   help="no live dashboard (it is shown only on a terminal anyway); one line per phase on stderr")
    p.add_argument("--mf4", action="store_true",
                   help="also write OUT/trace.mf4 and OUT/timeseries.mf4 (the plant's and the DBC's decoded physical "
                        "signals, with units) for MDF viewers; needs the mf4 extra")
    p.add_argument("--fault", action="append", default=[], metavar="KIND[:MESSAGE]@FROM[-TO]",
                   help="inject a fault of the harness's injector at simulated seconds FROM (to TO), e.g. "
                        "drop:BMS_Status@20-25 (a silent BMS) or contactor_open@30; repeatable")
    p.add_argument("--hcu-knowledge", default="ours", metavar="ours|learn[:FILE]|linear|FILE",
                   help="what the driver assumes of the HCU's pedal map and regeneration torques (eq. 44-48): "
                        "ours (ecus/hcu.toml; default), learn (learned while driving from the linear pedal, or "
                        "from FILE's tables; written to OUT/learned_hcu.toml), linear (eq. 45, nothing known) or an "
                        "HCU description file (harness/README.md), e.g. a learned_hcu.toml")


def add_our_hcu(p: argparse.ArgumentParser) -> None:
    """Which of our HCUs (hcu, replay)."""
    p.add_argument("--regen", default="reg3", choices=REGEN_MODES, help="our HCU's regeneration (default reg3)")
    p.add_argument("--variant", default="torquesplit", choices=list(VARIANTS), help="vehicle variant (default torquesplit)")

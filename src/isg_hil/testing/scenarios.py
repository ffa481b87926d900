"""Bench scenarios as data: what the plant bench drives while an HCU is under test.

A scenario is a TOML table (`harness/scenarios.toml`), either a segment of a named cycle

    [nedc_first_ece]
    description = "the first ECE-15 of the NEDC"
    cycle = "nedc"
    from_s = 0
    to_s = 195

or its own segment table in the cycle format of `docs/cycles.md`
(`[duration_s, from_kmh, to_kmh, gear, operation]`, gear n, Kn, PM or GC), which the driver model
follows. Optional keys: `soc` (initial SoC), `driver` (`lookahead` or `pi`), `pedals` (windows in
which the pedals are held at fixed travel instead of the driver model's: coast-down, a fixed brake
application), and `faults` (faults switched on and off at given simulated times, e.g. the BMS
opening its contactor).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from isg_hil.config import read_toml
from isg_hil.cycles import CycleError, DriveCycle, load_cycle, parse_segments, sample_segments
from isg_hil.driver.scripted import PedalWindow
from isg_hil.options import DRIVERS
from isg_hil.shell.faults import Fault, ScheduledFault

KEYS = {"description", "cycle", "from_s", "to_s", "segments", "soc", "driver", "pedals", "faults"}
FAULT_TIME_KEYS = {"from_s", "to_s"}


class ScenarioError(ValueError):
    """A scenario file or entry that is wrong (one-line message naming the file and the key)."""


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    cycle_name: str | None = None
    from_s: float | None = None
    to_s: float | None = None
    segments: tuple = ()
    soc: float | None = None
    driver: str = "lookahead"
    pedals: tuple[PedalWindow, ...] = ()
    faults: tuple[ScheduledFault, ...] = field(default=())

    def cycle(self, cycle_s: float = 0.01) -> DriveCycle:
        if self.cycle_name is not None:
            return load_cycle(self.cycle_name, cycle_s, 1, self.from_s, self.to_s)
        return sample_segments(self.name, parse_segments(self.segments, f"scenario {self.name}"), cycle_s)

    @property
    def duration_s(self) -> float:
        return self.cycle().duration_s


def _number(where: str, value, low: float | None = None, high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{where} must be a number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ScenarioError(f"{where} must lie in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def parse_scenario(name: str, table: dict, where: str) -> Scenario:
    here = f"{where}: [{name}]"
    unknown = set(table) - KEYS
    if unknown:
        raise ScenarioError(f"{here}: unknown key {sorted(unknown)[0]!r} (known: {', '.join(sorted(KEYS))})")
    if ("cycle" in table) == ("segments" in table):
        raise ScenarioError(f"{here}: give either 'cycle' (with from_s/to_s) or 'segments'")
    driver = table.get("driver", "lookahead")
    if driver not in DRIVERS:
        raise ScenarioError(f"{here}.driver: must be one of {', '.join(DRIVERS)}, got {driver!r}")
    soc = _number(f"{here}.soc", table["soc"], 0.0, 1.0) if "soc" in table else None
    pedals = []
    for i, w in enumerate(table.get("pedals", [])):
        at = f"{here}.pedals[{i}]"
        if not isinstance(w, dict) or set(w) != {"from_s", "to_s", "alpha", "beta"}:
            raise ScenarioError(f"{at}: needs exactly from_s, to_s, alpha, beta")
        window = PedalWindow(_number(f"{at}.from_s", w["from_s"], 0.0), _number(f"{at}.to_s", w["to_s"], 0.0),
                             _number(f"{at}.alpha", w["alpha"], 0.0, 1.0), _number(f"{at}.beta", w["beta"], 0.0, 1.0))
        if window.to_s <= window.from_s:
            raise ScenarioError(f"{at}: to_s must be after from_s")
        pedals.append(window)
    faults = []
    for i, f in enumerate(table.get("faults", [])):
        at = f"{here}.faults[{i}]"
        if not isinstance(f, dict) or "kind" not in f or "from_s" not in f:
            raise ScenarioError(f"{at}: needs at least kind and from_s")
        params = {k: v for k, v in f.items() if k not in FAULT_TIME_KEYS}
        try:
            fault = Fault(**params)
        except TypeError as exc:
            raise ScenarioError(f"{at}: {exc}".replace("Fault.__init__() ", "")) from None
        to_s = _number(f"{at}.to_s", f["to_s"], 0.0) if "to_s" in f else None
        faults.append(ScheduledFault(fault, _number(f"{at}.from_s", f["from_s"], 0.0), to_s))
    scenario = Scenario(
        name=name, description=str(table.get("description", "")),
        cycle_name=table.get("cycle"),
        from_s=_number(f"{here}.from_s", table["from_s"], 0.0) if "from_s" in table else None,
        to_s=_number(f"{here}.to_s", table["to_s"], 0.0) if "to_s" in table else None,
        segments=tuple(tuple(row) if isinstance(row, list) else row for row in table.get("segments", ())),
        soc=soc, driver=driver, pedals=tuple(pedals), faults=tuple(faults))
    try:
        scenario.cycle()
    except CycleError as exc:
        raise ScenarioError(f"{here}: {exc}") from None
    return scenario


def load_scenarios(path: Path) -> dict[str, Scenario]:
    path = Path(path)
    data = read_toml(path, ScenarioError, "no such scenario file")
    out = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise ScenarioError(f"{path}: top-level key {name!r} must be a [table] (one per scenario)")
        out[name] = parse_scenario(name, table, str(path))
    return out

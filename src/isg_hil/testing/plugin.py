"""The pytest plugin of the isg-hil harness (entry point `pytest11: isg_hil`).

Options (group "isg-hil harness"): `--interface/--channel` (the bus; default as `isg-hil run`:
vcan0 if it is up, else the embedded bus the plugin starts), `--hcu-cmd` (the HCU under test as a
command; default ours), `--hcu-external` (the HCU is already on the bus: nothing is started), `--hcu-priority` (its
scheduling class: other, fifo:N, rr:N),
`--time-scale`, `--dbc`, `--ecus`, `--scenarios` (default `harness/scenarios.toml`),
`--harness-out` (where each test's trace and summary go; kept for failing tests) and
`--keep-traces` (keep them for passing tests too). With pytest-xdist (`-n N`) scenarios run
side by side, each worker on an embedded bus of its own; on a shared bus `-n` is switched off.

Fixture `bench`: `bench.start("scenario")` starts the plant bench on that scenario (and the HCU
under test), waits until the HCU has answered and the cycle runs, and returns a `BenchRun` with
the decoded bus view (`run.view`), the fault injector (`run.inject(...)`, `with run.fault(...)`),
`run.require(condition, "what must hold")` for a test's precondition, `run.restart_hcu()` (stop
the HCU under test, by SIGKILL unless asked otherwise, and start it again), and the end of the run
(`run.wait_done()` → summary; `run.duration_s` is the scenario's simulated length, the window
the bench drives and watches, so the one a check of the HCU's timing should judge). Every HCU the plugin starts gets `ISG_HIL_HCU_MEMORY`, a fault
memory file of the test's own (ours keeps its DTCs there across restarts).

Fixture `uds`: a UDS tester (`isg_hil.diag.tester.UdsTester`: udsoncan's client over can-isotp)
on the session's bus, addressed with the DBC's diagnostic IDs. Diagnostic requirements carry the
marker `diagnostics`; `-m "not diagnostics"` deselects them for an HCU without UDS. Mark a test with `@pytest.mark.requirement("REQ-ID", "what it
checks")`: the summary table and a failure name it.

Verdicts, as test languages have them (TTCN-3: pass, fail, inconc, error):
- *passed* / *failed*: the HCU met or broke the requirement, judged on a run in which the bench
  kept time;
- *inconclusive*: a precondition of the test did not hold (`run.require`), so the requirement
  could not be observed: reported as a skip whose reason starts with "inconclusive:" (neither green
  nor red; CI does not fail on it, the table and the JUnit `<skipped>` say why);
- *error*: the test failed while the bench overran, in every attempt (a plant step late by
  `[bench] max_stall_hcu_cycles` HCU cycles or more, `harness/requirements.toml`): not a verdict
  on the HCU. A test that failed while its bench overran is run again, up to `[bench] attempts`
  times; a failure stands only from a clean attempt. A pass stands even if the bench stalled (a
  stall of the bench delays or drops its frames, which can only make the HCU look worse); the
  JUnit property `bench_overrun_passed` says so. The table and the JUnit properties give the
  number of attempts. A CPU of the machine lost to every task for as long (the host took it: a
  probe per CPU at the highest real-time priority measures it, `isg_hil.realtime.freeze`, where
  the session may use SCHED_FIFO 99) counts as a bench overrun too: it stops the HCU under test
  and the bench alike, and neither run-queue wait shows it. A test that could not observe the HCU in time (`run.too_slow`: a UDS answer
  too late to decide a debounce window) counts as an overrun too. With `--fallback-time-scale K`
  a test that no attempt judged gets as many attempts again at K (a slower bench keeps time on a
  loaded host); the table's tries and the JUnit property `fallback_time_scale` say so.
- *error: HCU starved*: the same for an HCU under test that we started and that waited on the run
  queue (runnable, no CPU free) for `[bench] max_hcu_wait_hcu_cycles` or more in one stretch
  (`isg_hil.realtime.schedstat`): the machine's doing, not the HCU's. `--hcu-priority fifo:10`
  gives it the bench's own real-time class.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from isg_hil.testing.busview import CATCH_UP_S
from isg_hil.shell.faults import Fault

RESULTS_KEY = pytest.StashKey[list]()
LIMITS_KEY = pytest.StashKey[dict]()
INCONCLUSIVE = "inconclusive: "
# the learning driver's warm-up: the NEDC's first ECE-15 drives the pedal map's low and middle travel
# at the speeds of most scenarios and brakes with and without the switch (195 s simulated)
WARM_UP_SCENARIO = "nedc_first_ece"
BENCH_OVERRAN = INCONCLUSIVE + "the bench overran"
HCU_STARVED = INCONCLUSIVE + "the HCU under test waited"


def pytest_addoption(parser):
    from isg_hil.bus.embedded import HCU_VIA

    g = parser.getgroup("isg-hil harness", "isg-hil: bus-level acceptance tests of an HCU")
    g.addoption("--interface", default=None, help="python-can interface (default: vcan0 if up, else the embedded bus)")
    g.addoption("--channel", default=None, help="python-can channel (e.g. vcan0)")
    g.addoption("--hcu-cmd", default=None, metavar="COMMAND",
                help="the HCU under test (default: ours); gets CAN_INTERFACE, CAN_CHANNEL, ISG_HIL_TIME_SCALE")
    g.addoption("--hcu-external", action="store_true", help="the HCU is already on the bus; start none")
    g.addoption("--hcu-via", default="embedded", choices=HCU_VIA,
                help="how the HCU under test joins the embedded bus: embedded (this package's python-can "
                     "interface; default) or socketcand (python-can's own client: an HCU without isg-hil)")
    g.addoption("--hcu-knowledge", default=None, metavar="ours|learn[:FILE]|linear|FILE",
                help="what the bench's driver assumes of the HCU's pedal map and regeneration torques: ours "
                     "(default for our HCU), learn (default with --hcu-cmd or --hcu-external: learned in a "
                     f"warm-up on scenario {WARM_UP_SCENARIO}, then by every bench from there), learn:FILE, linear "
                     "(eq. 45, nothing known) or an HCU description file (harness/README.md)")
    g.addoption("--hcu-priority", default="other", metavar="CLASS",
                help="scheduling class of the HCU under test: other (default: as it starts; ours asks for "
                     "SCHED_FIFO 10 itself), fifo:N or rr:N (fifo:10 = the bench's own class)")
    g.addoption("--time-scale", type=float, default=1.0, metavar="K",
                help="run K times faster than wall time (1 for a real HCU; default 1)")
    g.addoption("--fallback-time-scale", type=float, default=None, metavar="K",
                help="a test whose every attempt the bench could not judge (it overran, or the HCU waited for a "
                     "CPU) is run again, as many attempts, at K (< --time-scale; 1 is real time); the report "
                     "gives the scale that judged it (not with --hcu-external)")
    g.addoption("--dbc", type=Path, default=None, help="bus contract (default dbc/isg_hybrid.dbc)")
    g.addoption("--plant-fmu", type=Path, default=None, metavar="PATH.fmu",
                help="an FMI 2.0 co-simulation FMU as the bench's plant (docs/fmu.md); needs --fmu-map")
    g.addoption("--fmu-map", type=Path, default=None, metavar="MAP.toml", help="the FMU's variables for the plant's boundary")
    g.addoption("--ecus", type=Path, default=None, help="plant calibration directory (default ecus/)")
    g.addoption("--scenarios", type=Path, default=None, help="scenario file (default harness/scenarios.toml)")
    g.addoption("--requirements", type=Path, default=None,
                help="limits of the HCU requirements (default harness/requirements.toml)")
    g.addoption("--harness-out", type=Path, default=Path("harness-results"),
                help="per-test traces and summaries (default harness-results/)")
    g.addoption("--keep-traces", action="store_true", help="keep the traces of passing tests too")


def pytest_configure(config):
    config.addinivalue_line("markers", "requirement(id, text): the HCU requirement a harness test checks")
    config.addinivalue_line("markers", "diagnostics: a requirement on the HCU's UDS diagnostics (REQ-DIA); "
                                       "deselect with -m 'not diagnostics' for an HCU without UDS")
    config.stash[RESULTS_KEY] = []
    config.pluginmanager.register(_ResultCollector(config.stash[RESULTS_KEY]), "isg-hil-results")
    _run_serially_on_a_shared_bus(config)


class _ResultCollector:
    """Collects each harness test's row of the summary table from its teardown report, where the
    test ran in this process or in a pytest-xdist worker."""

    def __init__(self, results: list):
        self.results = results

    def pytest_runtest_logreport(self, report):
        result = getattr(report, "isg_hil_result", None)
        if result is not None:
            self.results.append(result)


def _run_serially_on_a_shared_bus(config) -> None:
    """Scenarios run side by side (pytest-xdist's `-n N`) only where each worker has a bus of its
    own: the embedded bus, which every worker starts for itself. On socketcan (vcan0, a real
    adapter) or with `--hcu-external` all benches would share one bus and one HCU, so xdist is
    switched off before it starts its workers (its own `pytest_configure` runs last)."""
    if not getattr(config.option, "tx", None) or getattr(config.option, "dist", "no") == "no":
        return
    from isg_hil.bus.selection import BusSelectionError, needs_embedded_server, select_bus

    try:
        shared = config.getoption("hcu_external") or not needs_embedded_server(
            select_bus(config.getoption("interface"), config.getoption("channel")))
    except BusSelectionError:
        return                                # the `hil` fixture reports it as one line
    if shared:
        config.option.dist, config.option.tx = "no", []
        config.option.numprocesses = 0
        config.issue_config_time_warning(pytest.PytestConfigWarning(
            "isg-hil harness: the bus is shared (socketcan or --hcu-external): scenarios run one after "
            "another, -n is ignored"), stacklevel=2)


# --- the session: bus, contract, scenarios ----------------------------------------------------
@dataclass
class HilSession:
    config: pytest.Config
    bus_config: dict
    environment: dict
    describe: str
    contract: object
    scenarios: dict
    time_scale: float
    scheduling: object                   # the HCU's scheduling class (realtime.schedclass)
    knowledge: str = "ours"              # what the bench's driver knows of the HCU (run_inputs.hcu_knowledge)
    knowledge_said: str = "ours"         # the same, as the report says it
    stack: ExitStack = field(default_factory=ExitStack)
    relay_watch: object = None           # the embedded bus relay's run-queue wait (realtime.schedstat)
    freezes: object = None               # the machine's freezes (realtime.freeze.FreezeProbes)

    def option(self, name):
        return self.config.getoption(name)

    @property
    def hcu_cycle_s(self) -> float:
        """The HCU's cycle, from the DBC (the GenMsgCycleTime of its command messages)."""
        return self.contract.hcu_cycle_s


def _harness_file(config, name: str) -> Path:
    candidates = [Path("harness") / name, Path(config.rootpath) / "harness" / name]
    return next((p for p in candidates if p.is_file()), candidates[0])


@pytest.fixture(scope="session")
def requirements(pytestconfig):
    """The limits of the requirements (`harness/requirements.toml` or `--requirements`)."""
    from isg_hil.testing.checks import Requirements

    try:
        return Requirements.load(pytestconfig.getoption("requirements") or _harness_file(pytestconfig, "requirements.toml"))
    except ValueError as exc:
        pytest.exit(f"isg-hil harness: {exc}", returncode=4)


@pytest.fixture(scope="session")
def hil(pytestconfig):
    """The bus and the contract every harness test of the session shares."""
    from isg_hil import config
    from isg_hil.bus.codec import BusContract, ContractError
    from isg_hil.bus.embedded import embedded_port
    from isg_hil.run_inputs import hcu_knowledge
    from isg_hil.sim import SimulationError
    from isg_hil.bus.selection import BusSelectionError
    from isg_hil.shell.common import ShellError
    from isg_hil.shell.run import bring_up_bus
    from isg_hil.testing.scenarios import ScenarioError, load_scenarios

    from isg_hil.realtime.schedclass import SchedulingClassError, parse_scheduling_class

    opt = pytestconfig.getoption
    if not opt("time_scale") > 0:
        pytest.exit(f"--time-scale must be > 0, got {opt('time_scale')}", returncode=4)
    if opt("fallback_time_scale") is not None and not 0 < opt("fallback_time_scale") < opt("time_scale"):
        pytest.exit(f"--fallback-time-scale must be > 0 and below --time-scale {opt('time_scale'):g}, "
                    f"got {opt('fallback_time_scale'):g}", returncode=4)
    try:
        scheduling = parse_scheduling_class(opt("hcu_priority"))
        scheduling.check_permitted()
    except SchedulingClassError as exc:
        pytest.exit(f"isg-hil harness: {exc}", returncode=4)
    from isg_hil.testing.bench import start_server

    start_server()                  # the benches' fork server loads the plant while the bus comes up
    stack = ExitStack()
    try:
        contract = BusContract(opt("dbc"))
        knowledge = opt("hcu_knowledge") or ("learn" if opt("hcu_cmd") or opt("hcu_external") else "ours")
        hcu_knowledge(config.load_calibration(opt("ecus")), knowledge)    # checked once, here
        from isg_hil.fmu.plant_fmu import check_plant_fmu

        check_plant_fmu(opt("plant_fmu"), opt("fmu_map"))                           # checked once; each bench loads it
        scenarios = load_scenarios(opt("scenarios") or _harness_file(pytestconfig, "scenarios.toml"))
        # an external HCU joins the embedded bus on its well-known port; ours get a free one
        handle = bring_up_bus(stack, opt("interface"), opt("channel"), embedded_port() if opt("hcu_external") else 0,
                              opt("hcu_via"))
    except (ContractError, ScenarioError, BusSelectionError, ShellError, SimulationError, config.ConfigError,
            ValueError) as exc:
        stack.close()
        pytest.exit(f"isg-hil harness: {exc}", returncode=4)
    session = HilSession(pytestconfig, handle.config, handle.environment, handle.where(), contract,
                         scenarios, opt("time_scale"), scheduling, knowledge, stack)
    session.knowledge_said = knowledge
    if handle.relay_pid:                       # the relay is part of the bench: its CPU waits are the bench's
        from isg_hil.realtime.schedstat import RunQueueWatch

        counted = _wait_counted_ms(pytestconfig, opt("time_scale"), "max_stall_hcu_cycles", contract.hcu_cycle_s)
        session.relay_watch = RunQueueWatch(handle.relay_pid, min_wait_ms=counted).start()
        stack.callback(session.relay_watch.stop)
    session.freezes = _freeze_probes(pytestconfig, stack, contract.hcu_cycle_s)
    yield session
    stack.close()


def _freeze_probes(config, stack: ExitStack, hcu_cycle_s: float):
    """The machine's freeze probes for the session (per xdist worker), counting a freeze from the
    bench limit at the session's time scale (a fallback round's is longer: it is judged there)."""
    from isg_hil.realtime.freeze import FreezeProbes

    out = Path(config.getoption("harness_out")) / f"freeze-probes-{os.getpid()}"
    out.mkdir(parents=True, exist_ok=True)
    limit_ms = _bench_limits(config)["max_stall_hcu_cycles"] * hcu_cycle_s / config.getoption("time_scale") * 1e3
    probes = FreezeProbes(out, limit_ms)
    stack.callback(shutil.rmtree, out, ignore_errors=True)
    stack.callback(probes.stop)
    return probes


# --- one bench per test -----------------------------------------------------------------------
class BenchRun:
    """A running scenario: the bus view, the faults, the bench's summary at the end."""

    def __init__(self, name, process, view, hcu, out: Path, watch=None, starter=None):
        self.scenario = name
        self.process, self.view, self.hcu, self.out = process, view, hcu, out
        self.watch = watch                   # the HCU's run-queue wait (realtime.schedstat), if we started it
        self.starter = starter               # () -> (HcuProcess, watch): starts the HCU under test again
        self.restarts = 0
        self.summary: dict | None = None
        self.slow: str | None = None         # why the bench could not observe in time (`too_slow`)
        self.broken_by: float | None = None  # when an `expect` failed: the instant its evidence ends

    def restart_hcu(self, kill: bool = True) -> float:
        """Stop the HCU under test (SIGKILL: nothing flushed; else SIGTERM) and start it again; the
        simulated time at which it was stopped. An HCU the plugin did not start cannot be restarted:
        the test is inconclusive."""
        import signal

        if self.hcu is None or self.starter is None:
            pytest.skip(f"{INCONCLUSIVE}the HCU under test is external (--hcu-external): it cannot be restarted")
        stopped = self.now()
        if kill:
            self.hcu.process.send_signal(signal.SIGKILL)
        self.hcu.stop()
        if self.watch is not None:
            self.watch.stop()
        self.restarts += 1
        self.hcu, self.watch = self.starter(self.restarts)
        return stopped

    @property
    def trace(self) -> Path:
        return self.out / "trace.log"

    @property
    def duration_s(self) -> float:
        """The scenario's simulated length: the time the bench drives and watches (after it the
        plant is shutting down and the HCU's peers fall silent)."""
        return self.process.params.scenario.duration_s

    @property
    def contract(self):
        return self.view.contract

    def now(self) -> float:
        """Simulated time now, once the view has received the frames sent up to now (a window of
        the view that ends here is then complete)."""
        wall = time.time()
        self.view.wait_until_seen(wall, CATCH_UP_S)
        self.view.read_to()
        return self.process.sim_time(wall)

    def sleep(self, seconds: float) -> None:
        """Let `seconds` of simulated time pass."""
        self.process.sleep(seconds)
        self.view.read_to()

    def inject(self, kind: str, message: str | None = None, **params):
        """Switch a fault on (see `isg_hil.shell.faults`); returns its handle (`.on_s`)."""
        self.view.read_to()
        return self.process.inject(Fault(kind, message, **params))

    def clear(self, handle):
        """Switch a fault off; the handle gets `.off_s` and `.frames_affected`."""
        self.view.read_to()
        return self.process.clear(handle)

    @contextmanager
    def fault(self, kind: str, message: str | None = None, **params):
        handle = self.inject(kind, message, **params)
        try:
            yield handle
        finally:
            if not self.process.finished:
                self.clear(handle)

    def expect(self, ok, message: str, seen_by: float | None) -> None:
        """An assertion of the requirement whose failure is on the bus by simulated instant `seen_by`
        (a launch that had not reached its speed by the time required, the first gap as long as the
        receivers' timeout): a bench stall or an HCU starvation that began after that instant cannot
        have caused the failure and does not void it. A plain `assert`, or `seen_by` None (not
        known), counts everything the test has read up to its failure as evidence."""
        if not ok:
            self.broken_by = seen_by
            raise AssertionError(message)

    def evidence_until(self) -> float:
        """The latest simulated instant the evidence of a failure can rest on: the failed `expect`'s
        instant, or the latest one the test looked at (its queries of the view, `now`, `sleep`,
        faults, the summary: all of the scenario)."""
        return self.broken_by if self.broken_by is not None else self.view.read_until

    def require(self, condition, what: str) -> None:
        """A precondition of the test: if it does not hold, the verdict is inconclusive, not failed."""
        if not condition:
            pytest.skip(f"{INCONCLUSIVE}precondition not met in scenario {self.scenario}: {what}")

    def too_slow(self, what: str) -> None:
        """The bench could not observe the HCU fast enough to judge it (`what`: which observation):
        the attempt counts as a bench overrun, is run again, and is an error if no attempt is clean."""
        self.slow = f"{BENCH_OVERRAN}: {what}"
        pytest.fail(self.slow)

    def wait_done(self) -> dict:
        """Wait for the scenario's end; the bench's summary (summary.json of the run)."""
        self.summary = self.process.wait_done(self.duration_s / self.process.time_scale + 60.0)
        self.view.wait_until_seen(time.time(), CATCH_UP_S)    # the HCU still sends: the view catches up
        return _Evidence(self.summary or {}, lambda: self.view.read_to(self.duration_s))

    def stop(self) -> dict | None:
        if self.summary is None:
            self.summary = self.process.stop()
        if self.watch is not None:
            self.watch.stop()
        return self.summary

    def hcu_waits(self) -> list[tuple[float, float, float]]:
        """The HCU's run-queue waits during the scenario: (t_from, t_to) in simulated s, wait in ms."""
        return self._during(self.watch.episodes if self.watch is not None else [])

    def relay_waits(self, relay_watch) -> list[tuple[float, float, float]]:
        """The same for the embedded bus relay (shared by the session's scenarios)."""
        return self._during(relay_watch.episodes if relay_watch is not None else [])

    def machine_freezes(self, probes) -> list[list[float]]:
        """The machine's freezes during the scenario (`realtime.freeze`), as the waits above."""
        return self._during(probes.seen() if probes is not None else [])

    def bench_hurt(self, late_ms: float, gap_ms: float) -> list[list[float]]:
        """Where the bench was seen held up, [t_from, t_to, ms] in simulated s: frames that reached the
        view `late_ms` (wall) after they were sent, gaps of `gap_ms` (simulated) in the HCU's frames."""
        return self.view.deliveries_late_by(late_ms) + self.view.command_gaps(gap_ms)

    def _during(self, episodes) -> list[list[float]]:
        from isg_hil.realtime.schedstat import in_simulated_time

        return in_simulated_time(episodes, self.process.started_wall, self.process.time_scale, self.duration_s)


class _Evidence(dict):
    """The bench's summary as a test reads it: what the test takes from it is evidence of the whole
    scenario (`read` is called at each look)."""

    def __init__(self, summary: dict, read):
        super().__init__(summary)
        self._read = read

    def __getitem__(self, key):
        self._read()
        return super().__getitem__(key)

    def get(self, key, default=None):
        self._read()
        return super().get(key, default)


class HarnessBench:
    """What the `bench` fixture gives a test: `start(scenario)`, at `time_scale` (the session's, or
    `--fallback-time-scale` in a fallback round)."""

    def __init__(self, hil: HilSession, out: Path, time_scale: float):
        self.hil, self.out, self.time_scale = hil, out, time_scale
        self.runs: list[BenchRun] = []
        self.stack = ExitStack()

    def start(self, scenario: str, soc: float | None = None) -> BenchRun:
        import dataclasses

        from isg_hil.bus.selection import open_bus
        from isg_hil.realtime.schedstat import RunQueueWatch
        from isg_hil.shell.run import HcuProcess, hcu_command, our_hcu_command
        from isg_hil.testing.bench import START_MARGIN_S, BenchParams, BenchProcess, BenchStartError
        from isg_hil.testing.busview import BusView

        hil = self.hil
        if scenario not in hil.scenarios:
            raise KeyError(f"no scenario {scenario!r} (known: {', '.join(sorted(hil.scenarios))})")
        sc = hil.scenarios[scenario]
        if soc is not None:
            sc = dataclasses.replace(sc, soc=soc)
        out = self.out / (scenario if not any(r.scenario == scenario for r in self.runs) else f"{scenario}-{len(self.runs)}")
        out.mkdir(parents=True, exist_ok=True)
        scale = self.time_scale
        view_bus = open_bus(hil.bus_config)
        self.stack.callback(_shutdown, view_bus)
        view = BusView(view_bus, hil.contract, scale)
        self.stack.callback(view.close)
        params = BenchParams(hil.bus_config, hil.option("dbc"), hil.option("ecus"), sc, scale, out,
                             hcu_knowledge=hil.knowledge, plant_fmu=hil.option("plant_fmu"),
                             fmu_map=hil.option("fmu_map"))
        process = BenchProcess(params)
        self.stack.callback(process.stop)
        hcu = watch = starter = None
        if not hil.option("hcu_external"):
            command = hcu_command(hil.option("hcu_cmd"), our_hcu_command("torquesplit", "reg3", scale,
                                                                          hil.option("dbc"), hil.option("ecus")))
            environment = {**hil.environment, "ISG_HIL_TIME_SCALE": repr(scale),
                           "ISG_HIL_HCU_MEMORY": str(out / "hcu-fault-memory.json")}
            counted = _wait_counted_ms(hil.config, scale, "max_hcu_wait_hcu_cycles", hil.hcu_cycle_s)

            def starter(restarts: int = 0):
                log = out / ("hcu.log" if not restarts else f"hcu-{restarts + 1}.log")
                process = HcuProcess(command, environment, log, hil.scheduling)
                self.stack.callback(process.stop)
                waits = RunQueueWatch(process.pid, min_wait_ms=counted).start()
                self.stack.callback(waits.stop)
                return process, waits

            hcu, watch = starter()
        try:
            process.wait_started(params.hcu_wait_s + START_MARGIN_S, hcu.died if hcu else lambda: None)
        except BenchStartError as exc:
            pytest.fail(f"scenario {scenario}: {exc} (HCU log: {out / 'hcu.log'})", pytrace=False)
        view.t0_wall = process.started_wall
        run = BenchRun(scenario, process, view, hcu, out, watch, starter)
        self.runs.append(run)
        return run

    def close(self) -> None:
        for run in self.runs:
            run.stop()
        self.stack.close()

    def restart(self, time_scale: float) -> None:
        """Stop this attempt's benches and clear its files: the next attempt starts afresh at `time_scale`."""
        self.close()
        self.runs, self.stack, self.time_scale = [], ExitStack(), time_scale
        if self.out.exists():
            shutil.rmtree(self.out)


def _shutdown(bus) -> None:
    try:
        bus.shutdown()
    except Exception:  # the embedded bus may already be gone at the end of the session
        import can

        can.BusABC.shutdown(bus)


def _test_dir(root: Path, nodeid: str) -> Path:
    return root / re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid.split("::", 1)[-1]).strip("_")


def _warm_up(hil: HilSession) -> None:
    """Once per session (per xdist worker): the driver learns the HCU under test on the warm-up
    scenario, and every bench after starts from what it learned (`learn:FILE`). A warm-up that did
    not complete ends the session: no test could be judged fairly without it."""
    from isg_hil.run_inputs import LEARNED_FILE

    out = Path(hil.option("harness_out")) / f"warm-up-{os.getpid()}"
    if out.exists():
        shutil.rmtree(out)
    harness = HarnessBench(hil, out, hil.time_scale)
    try:
        run = harness.start(WARM_UP_SCENARIO)
        summary = run.wait_done()
    except Exception as exc:                     # the bench's own one-line reasons
        pytest.exit(f"isg-hil harness: the driver's warm-up on {WARM_UP_SCENARIO} failed: {exc}", returncode=4)
    finally:
        harness.close()
    learned = run.out / LEARNED_FILE
    if not summary or not summary.get("completed") or not learned.is_file():
        pytest.exit(f"isg-hil harness: the driver's warm-up on {WARM_UP_SCENARIO} did not complete ({run.out})",
                    returncode=4)
    hil.knowledge = f"learn:{learned}"
    hil.knowledge_said = f"learned, in a warm-up on {WARM_UP_SCENARIO} and then by each bench"


@pytest.fixture
def bench(hil, request):
    """Start plant benches on scenarios for this test; everything is stopped at its end."""
    if hil.knowledge == "learn":
        _warm_up(hil)
    out = _test_dir(Path(hil.option("harness_out")), request.node.nodeid)
    if out.exists():
        shutil.rmtree(out)
    harness = HarnessBench(hil, out, hil.time_scale)
    request.node.stash[BENCH_KEY] = harness
    started = time.monotonic()
    yield harness
    harness.close()
    verdict = _verdict(request.node)
    report, overrun = verdict.call_report, verdict.overrun
    reason = overrun or ""
    if overrun:
        outcome = "starved" if overrun.startswith(HCU_STARVED) else "overran"
    elif report is not None and report.skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        reason = reason.removeprefix("Skipped: ")
        outcome = "inconclusive" if reason.startswith(INCONCLUSIVE) else "skipped"
    elif report is not None:
        outcome = report.outcome
    else:
        outcome = "error"
    keep = outcome in ("failed", "overran", "starved", "error")
    traces = [str(r.trace) for r in harness.runs]
    marker = request.node.get_closest_marker("requirement")
    tried = max(1, verdict.attempts)
    # JUnit takes a test's properties from its teardown report, made after this
    request.node.user_properties.append(("attempts", tried))
    if verdict.fell_back_to is not None:
        request.node.user_properties.append(("fallback_time_scale", verdict.fell_back_to))
    if verdict.overruns:
        request.node.user_properties.append(("bench_overruns", " | ".join(verdict.overruns)))
    verdict.result = {                     # makereport puts it on the teardown report
        "nodeid": request.node.nodeid,
        "test": request.node.name, "requirement": marker.args[0] if marker and marker.args else "",
        "text": marker.args[1] if marker and len(marker.args) > 1 else "",
        "scenarios": ", ".join(r.scenario for r in harness.runs),
        "outcome": outcome, "reason": reason, "seconds": time.monotonic() - started,
        "traces": traces if keep else [], "knowledge": hil.knowledge_said,
        "attempts": tried, "fallback_time_scale": verdict.fell_back_to}
    if not keep and not hil.option("keep_traces") and out.exists():
        shutil.rmtree(out, ignore_errors=True)


BENCH_KEY = pytest.StashKey[HarnessBench]()


@dataclass
class Verdict:
    """What the harness holds of one test (on `item.stash`): its attempts, the overrun or HCU
    starvation of each attempt that did not stand, the one that voids the last attempt (None: it
    stands), the time scale of the fallback round if it came to one, what the report adds to a
    failure, the call report, and the test's row of the report."""
    attempts: int = 0
    overruns: list = field(default_factory=list)
    overrun: str | None = None
    fell_back_to: float | None = None
    notes: list = field(default_factory=list)
    call_report: object = None
    result: dict | None = None


VERDICT_KEY = pytest.StashKey[Verdict]()


def _verdict(item) -> Verdict:
    return item.stash.setdefault(VERDICT_KEY, Verdict())


@pytest.fixture
def uds(hil):
    """A UDS tester on the session's bus (udsoncan over can-isotp, the DBC's diagnostic IDs)."""
    from isg_hil.bus.selection import open_bus
    from isg_hil.diag.tester import UdsTester

    ids = hil.contract.diagnostics
    if ids is None:
        pytest.fail(f"{hil.contract.path} has no diagnostic messages (DiagRequest/DiagResponse): "
                    "the UDS requirements need the HCU's request and response IDs", pytrace=False)
    bus = open_bus(hil.bus_config)
    tester = UdsTester(bus, ids)
    tester.client.open()
    yield tester
    tester.client.close()
    _shutdown(bus)


def _bench_limits(config) -> dict:
    """`[bench]` of the requirements file: the stall that voids a verdict, the attempts."""
    if LIMITS_KEY not in config.stash:
        from isg_hil.testing.checks import Requirements

        path = config.getoption("requirements") or _harness_file(config, "requirements.toml")
        try:
            limits = Requirements.load(path).get("bench", {})
        except ValueError:
            limits = {}
        config.stash[LIMITS_KEY] = {"max_stall_hcu_cycles": float(limits.get("max_stall_hcu_cycles", 2.0)),
                                    "max_hcu_wait_hcu_cycles": float(limits.get("max_hcu_wait_hcu_cycles", 2.0)),
                                    "attempts": int(limits.get("attempts", 3))}
    return config.stash[LIMITS_KEY]


def _wait_counted_ms(config, time_scale: float, key: str, hcu_cycle_s: float) -> float:
    """The per-sample wait that counts towards the `[bench]` limit `key` (realtime.schedstat)."""
    from isg_hil.realtime.schedstat import counted_wait_ms

    return counted_wait_ms(_bench_limits(config)[key] * hcu_cycle_s / time_scale * 1e3)


def bench_overrun(summaries, time_scale: float, max_stall_hcu_cycles: float, hcu_cycle_s: float, relay_waits=(),
                  machine_freezes=()):
    """The worst bench stall of these runs at or beyond the limit, as one line, or None: a plant step
    that late (`bus.bench_stalls` of each summary), the relay waiting that long for a CPU
    (`relay_waits`: (scenario, [(t_from, t_to, ms), ...]) per run) or a CPU of the machine lost to
    every task that long (`machine_freezes`, the same form)."""
    limit_ms = max_stall_hcu_cycles * hcu_cycle_s / time_scale * 1e3
    worst = None
    for scenario, summary in summaries:
        for t_from, t_to, late_ms in (summary or {}).get("bus", {}).get("bench_stalls", []):
            if late_ms >= limit_ms and (worst is None or late_ms > worst[0]):
                worst = (late_ms, t_from, scenario, "")
    for why, waits in ((" (the bus relay waited for a CPU)", relay_waits),
                       (" (a CPU of the machine was lost to every task: the host took it)", machine_freezes)):
        for scenario, episodes in waits:
            for t_from, t_to, wait_ms in episodes:
                if wait_ms >= limit_ms and (worst is None or wait_ms > worst[0]):
                    worst = (wait_ms, t_from, scenario, why)
    if worst is None:
        return None
    return (f"{BENCH_OVERRAN} by {worst[0]:.1f} ms at t = {worst[1]:.2f} s of scenario {worst[2]}{worst[3]} "
            f"(limit {limit_ms:.1f} ms: {max_stall_hcu_cycles:g} HCU cycle(s) at time scale {time_scale:g})")


def hcu_starved(waits, time_scale: float, max_wait_hcu_cycles: float, hcu_cycle_s: float):
    """The longest run-queue wait of the HCU under test at or beyond the limit, as one line, or None.

    `waits`: (scenario, [(t_from, t_to, wait_ms), ...]) per run, from `BenchRun.hcu_waits`."""
    limit_ms = max_wait_hcu_cycles * hcu_cycle_s / time_scale * 1e3
    worst = None
    for scenario, episodes in waits:
        for t_from, t_to, wait_ms in episodes:
            if wait_ms >= limit_ms and (worst is None or wait_ms > worst[0]):
                worst = (wait_ms, t_from, scenario)
    if worst is None:
        return None
    return (f"{HCU_STARVED} {worst[0]:.1f} ms for a CPU (runnable, not running) at t = {worst[1]:.2f} s of "
            f"scenario {worst[2]} (limit {limit_ms:.1f} ms: {max_wait_hcu_cycles:g} HCU cycle(s) at time scale "
            f"{time_scale:g}; --hcu-priority fifo:10 gives it the bench's class)")


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """Call a harness test again while its bench could not judge it (`_judged`), each attempt on
    benches started afresh, up to `[bench] attempts` times, and as many times again at
    `--fallback-time-scale` if none stood. The attempt that stands is the test's outcome; if none
    did, its failure stands with the overrun that voids it (the report calls it an error)."""
    harness = pyfuncitem.stash.get(BENCH_KEY, None)
    if harness is None:
        return None
    import inspect

    item, verdict = pyfuncitem, _verdict(pyfuncitem)
    attempts = max(1, _bench_limits(item.config)["attempts"])
    scales = [harness.time_scale]
    fallback = item.config.getoption("fallback_time_scale")
    if fallback is not None and not item.config.getoption("hcu_external"):
        scales.append(fallback)
    args = {name: item.funcargs[name] for name in inspect.signature(item.obj).parameters}
    properties = list(item.user_properties)        # those of the setup; each attempt adds its own
    for round_, scale in enumerate(scales):
        for _ in range(attempts):
            if verdict.attempts:
                harness.restart(scale)
            item.user_properties[:] = properties
            verdict.attempts, verdict.notes = verdict.attempts + 1, []
            verdict.fell_back_to = scale if round_ else None
            try:
                item.obj(**args)
                failure = None
            except (Exception, pytest.fail.Exception) as exc:
                failure = exc
            verdict.overrun = _judged(item, harness, failure is not None)
            if verdict.overrun is None:
                if failure is not None:
                    raise failure
                return True
            verdict.overruns.append(verdict.overrun)
    raise failure


def _judged(item, harness: HarnessBench, failed: bool) -> str | None:
    """What voids this attempt, as one line, or None: it stands. A failure is voided by a stall of
    the bench that began before its evidence was on the bus (`_void`): what the test read of the
    view, and for a test with the `uds` tester the end of its last wait for an answer; a pass
    stands over a stall (JUnit property `bench_overrun_passed`), a stall can only make the HCU look
    worse."""
    overrun = _void(harness, item.config, None)
    if overrun is None:
        return None
    if not failed:
        item.user_properties.append(("bench_overrun_passed", overrun))
        return None
    evidence = {id(r): r.evidence_until() for r in harness.runs}
    if "uds" in item.fixturenames:               # the tester's answers are readings the view does not see
        answered = item.funcargs["uds"].answered_wall
        if answered is not None:
            evidence = {id(r): max(evidence[id(r)], r.process.sim_time(answered)) for r in harness.runs}
    overrun_in_evidence = _void(harness, item.config, evidence)
    if overrun_in_evidence is None:
        seen = ", ".join(f"{r.scenario} by t = {evidence[id(r)]:.2f} s" for r in harness.runs)
        item.user_properties.append(("bench_overrun_after_evidence", overrun))
        _verdict(item).notes.append(f"the failure was on the bus ({seen}) before the bench stall: {overrun}")
    return overrun_in_evidence


def _void(harness: HarnessBench, config, evidence: dict[int, float] | None) -> str | None:
    """What voids a failed verdict of this test, as one line, or None: a bench overrun (a plant
    step late, the relay waiting for a CPU, a freeze of a CPU that met the bench), the HCU starved
    of its CPU, a bench too slow to observe. `evidence`: per run (by id), the simulated
    instant its evidence ends (`BenchRun.evidence_until`); a stall that began more than the stall
    limit after it is left out, it came after the failure was on the bus. None: all stalls count."""
    limits = _bench_limits(config)
    scale, relay, cycle_s = harness.time_scale, harness.hil.relay_watch, harness.hil.hcu_cycle_s
    margin_s = limits["max_stall_hcu_cycles"] * cycle_s      # simulated s: a frame late by the limit

    def before(run, episodes):
        if evidence is None:
            return episodes
        return [e for e in episodes if e[0] <= evidence[id(run)] + margin_s]

    def met_the_bench(run, freezes):
        # a freeze of a CPU on which no process of the bench had work leaves it on time: it counts
        # where it met a plant step (the plant's own stalls count anyway), a frame in the relay (the
        # view received frames late) or the HCU under test (a gap of a cycle plus the limit)
        if not freezes:
            return freezes
        limit_ms = limits["max_stall_hcu_cycles"] * cycle_s / scale * 1e3
        hurt = run.bench_hurt(limit_ms, (1.0 + limits["max_stall_hcu_cycles"]) * cycle_s * 1e3)
        return [f for f in freezes if any(h[0] <= f[1] + margin_s and h[1] >= f[0] - margin_s for h in hurt)]

    stalls = [(r.scenario, {"bus": {"bench_stalls": before(r, (r.stop() or {}).get("bus", {}).get("bench_stalls", []))}})
              for r in harness.runs]
    freezes = [(r.scenario, before(r, met_the_bench(r, r.machine_freezes(harness.hil.freezes)))) for r in harness.runs]
    return (bench_overrun(stalls, scale, limits["max_stall_hcu_cycles"], cycle_s,
                          relay_waits=[(r.scenario, before(r, r.relay_waits(relay))) for r in harness.runs],
                          machine_freezes=freezes)
            or hcu_starved([(r.scenario, before(r, r.hcu_waits())) for r in harness.runs], scale,
                           limits["max_hcu_wait_hcu_cycles"], cycle_s)
            or next((r.slow for r in harness.runs if r.slow), None))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    verdict = item.stash.get(VERDICT_KEY, None)
    if report.when == "teardown" and verdict is not None and verdict.result is not None:
        # an attribute of the report, so that pytest-xdist carries it to the controller
        report.isg_hil_result = verdict.result
    if report.when != "call":
        return
    verdict = _verdict(item)
    verdict.call_report = report
    harness = item.stash.get(BENCH_KEY, None)
    if harness is None:
        return
    if verdict.overrun is not None and report.failed:
        # every attempt overran: an error of the bench, not a failure of the HCU
        attempts = max(1, _bench_limits(item.config)["attempts"])
        also = f", {attempts} more at {verdict.fell_back_to:g}x" if verdict.fell_back_to is not None else ""
        report.outcome, report.when = "failed", "setup"
        report.longrepr = f"{verdict.overrun}; {attempts} attempt(s){also}, none clean"
    for note in verdict.notes:
        report.sections.append(("isg-hil", note))
    marker = item.get_closest_marker("requirement")
    if marker and marker.args:
        item.user_properties.append(("requirement", marker.args[0]))
    for run in harness.runs:
        item.user_properties.append(("trace", str(run.trace)))
    if report.failed:
        what = f"requirement {marker.args[0]} ({marker.args[1]})" if marker and len(marker.args) > 1 else item.name
        traces = ", ".join(str(r.trace) for r in harness.runs) or "none"
        report.sections.append(("isg-hil", f"broken: {what}\ntrace kept: {traces}"))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    results = config.stash.get(RESULTS_KEY, [])
    if not results:
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title="isg-hil harness: HCU requirements")
    for col in ("requirement", "test", "scenario", "result", "tries", "s", "trace kept"):
        table.add_column(col, justify="right" if col in ("s", "tries") else "left", overflow="fold")
    style = {"passed": "green", "failed": "bold red", "error": "yellow", "overran": "yellow", "starved": "yellow",
             "inconclusive": "yellow", "skipped": "dim"}
    shown = {"overran": "error: bench overran", "starved": "error: HCU starved"}
    for r in results:
        outcome = r["outcome"]
        table.add_row(r["requirement"], r["test"], r["scenarios"],
                      f"[{style.get(outcome, 'yellow')}]{shown.get(outcome, outcome)}[/]",
                      str(r["attempts"]) + (f" (then {r['fallback_time_scale']:g}x)" if r.get("fallback_time_scale") else ""),
                      f"{r['seconds']:.1f}", "\n".join(r["traces"]))
    text, tty = io.StringIO(), bool(terminalreporter.isatty)
    Console(file=text, width=max(100, shutil.get_terminal_size().columns), force_terminal=tty,
            color_system="standard" if tty else None).print(table)
    terminalreporter.write(text.getvalue())
    for r in results:
        if r["reason"]:
            terminalreporter.write_line(f"{r['test']}: {r['reason']}")
    for knowledge in sorted({r.get("knowledge", "ours") for r in results}):
        terminalreporter.write_line(f"the bench's driver knew the HCU's pedal map and regeneration as: {knowledge}")
    terminalreporter.write_line(verdict_counts(results))


def verdict_counts(results: list[dict]) -> str:
    """One line for the report: the verdicts and how many attempts they took."""
    counts = {}
    for r in results:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    attempts = sum(r["attempts"] for r in results)
    reruns = sum(r["attempts"] - 1 for r in results)
    shown = ", ".join(f"{counts.get(k, 0)} {name}" for k, name in (
        ("passed", "passed"), ("failed", "failed"), ("inconclusive", "inconclusive"),
        ("overran", "error (bench overran)"), ("starved", "error (HCU starved)")))
    other = sum(v for k, v in counts.items() if k not in ("passed", "failed", "inconclusive", "overran", "starved"))
    return (f"isg-hil harness: {len(results)} tests: {shown}" + (f", {other} other" if other else "")
            + f"; {attempts} attempts ({reruns} re-run after a bench overrun or a starved HCU)")

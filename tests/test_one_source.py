"""One model, one source: the compiled model and the same code as plain Python agree; the HCU the
bus runs is the HCU a sweep runs; numba's cache never serves a stale model; the records derive
from the calibration schema and the signal dataclasses."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isg_hil import config, jit, loop, records, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions, SimulationError
from isg_hil.signals import HcuCommands, VehicleStatus

PACKAGE = Path(jit.__file__).resolve().parent
CASES = [dict(), dict(driver="pi"), dict(regen="reg1"), dict(regen="off", variant="stopstart"),
         dict(variant="base16", dt=0.01)]
RUN = """
import json, sys
from isg_hil import config, jit, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions
cal = config.load_calibration()
out = {"loop": jit.LOOP, "runs": []}
for case in json.loads(sys.argv[1]):
    r = sim.run(load_cycle("nedc", 0.01, 1, 0.0, 60.0), cal, RunOptions(**case))
    out["runs"].append({"v": r.v.tolist(), "alpha": r.alpha.tolist(), "soc": r.soc.tolist(),
                        "fuel_kg": r.fuel_kg, "energy": r.energy_J, "timeseries": r.timeseries})
print(json.dumps(out))
"""


def run_in_child(script: str, *args, python: bool, env=None) -> dict:
    env = {**os.environ, **(env or {}), "NUMBA_DISABLE_JIT": "1" if python else "0"}
    done = subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_compiled_model_and_the_same_code_as_python_give_the_same_runs():
    """Checks numba, not two implementations: one source, compiled in this process and run as plain
    Python in a child (NUMBA_DISABLE_JIT=1). Fails, not skips, if either side did not run as meant."""
    assert jit.LOOP == "compiled", "numba is not in effect here: this test would compare Python with Python"
    compiled = run_in_child(RUN, json.dumps(CASES), python=False)
    python = run_in_child(RUN, json.dumps(CASES), python=True)
    assert (compiled["loop"], python["loop"]) == ("compiled", "python")
    for case, a, b in zip(CASES, compiled["runs"], python["runs"]):
        for key in ("v", "alpha", "soc"):
            np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-9, err_msg=f"{case} {key}")
        np.testing.assert_allclose(np.array(a["timeseries"], float), np.array(b["timeseries"], float),
                                   rtol=1e-9, atol=1e-9, err_msg=str(case))
        assert a["fuel_kg"] == pytest.approx(b["fuel_kg"], rel=1e-9)
        assert a["energy"] == pytest.approx(b["energy"], rel=1e-9, abs=1e-6)


def test_the_hcu_of_the_bus_computes_the_commands_of_the_sweep_from_the_same_status(cal):
    """Cycle by cycle, the status record the closed loop (a sweep's `run_cycles`) gave its HCU, fed
    to the HCU the bus process runs (`sim.Hcu`), gives the commands the closed loop applied."""
    opts = RunOptions()
    cycle = load_cycle("nedc", 0.01, 1, 0.0, 200.0)
    r = sim.Records.of(cal, opts)
    arrays = sim.cycle_arrays(cycle)
    no_log, no_rows = sim.log_arrays(0, opts)[0], np.zeros((0, loop.ROW_COLUMNS))
    bus_hcu = sim.Hcu(cal, opts)
    differing, modes = 0, set()
    for k in range(len(cycle.speed_m_s)):
        loop.run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, sim.NO_SCRIPT, k, k + 1,
                        sim.NO_BAND, sim.NO_BAND, no_log, no_rows)
        status = VehicleStatus(*r.status[0].tolist())
        swept = HcuCommands(*r.commands[0].tolist())
        on_bus = bus_hcu.step(status)
        differing += on_bus != swept
        modes.add((swept.engine_mode, swept.isg_mode))
    assert differing == 0
    assert len(modes) >= 5            # the segment exercises torque split, regeneration, fuel cut, stops


def test_a_non_finite_state_stops_the_loop_with_one_line(cal):
    r = sim.Records.of(cal, RunOptions())
    r.state[0]["soc"] = float("nan")
    with pytest.raises(SimulationError, match="non-finite state by t = 0.00 s"):
        sim.check_finite(r.state[0], 0.01)


CACHE_PROBE = """
import json
from isg_hil import config, jit, loop, sim
from isg_hil.options import RunOptions
r = sim.Records.of(config.load_calibration(), RunOptions())
s = r.state[0]
s["omega"] = 200.0
loop.plant_steps(r.params, r.state, 100)
print(json.dumps({"loop": jit.LOOP, "omega": float(s["omega"]), "cache": jit.cache_dir(jit.source_digest()).name}))
"""


def test_an_edited_callee_in_another_file_is_never_served_stale_from_the_cache(tmp_path):
    """`loop.plant_steps` calls `powertrain.advance`, which calls `engine.friction` in another file:
    numba's own cache checks only the cached function's file; ours is keyed by every source."""
    copy = tmp_path / "src" / "isg_hil"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    env = {"PYTHONPATH": str(copy.parent), "ISG_HIL_CACHE_DIR": str(tmp_path / "cache"),
           "ISG_HIL_ECUS": str(config.default_ecus_dir())}
    first = run_in_child(CACHE_PROBE, python=False, env=env)
    again = run_in_child(CACHE_PROBE, python=False, env=env)
    assert first == again and first["loop"] == "compiled"
    engine = copy / "plant" / "engine.py"
    text = engine.read_text()
    assert "return p.engine_friction_c0_Nm + " in text
    engine.write_text(text.replace("return p.engine_friction_c0_Nm + ", "return 2.0 * p.engine_friction_c0_Nm + "))
    edited = run_in_child(CACHE_PROBE, python=False, env=env)
    assert edited["cache"] != first["cache"]
    assert edited["omega"] < first["omega"] - 0.1          # more friction: the crank slows down more


def test_the_parameter_record_holds_every_calibration_value():
    def leaves(cls, prefix):
        for f in dataclasses.fields(cls):
            kind = {x.name: x for x in dataclasses.fields(cls)}[f.name].type
            sub = getattr(config, kind, None) if isinstance(kind, str) else kind
            if dataclasses.is_dataclass(sub):
                if sub is not config.Engine:
                    yield from leaves(sub, prefix + f.name + "_")
            else:
                name = prefix + f.name
                yield name[:-4] + "_rad_s" if name.endswith("_rpm") else name

    names = set(records.PARAMS.names)
    missing = [n for part, cls in config.FILES.items() for n in leaves(cls, part + "_") if n not in names]
    assert missing == []
    assert {f"engine_{f.name}".replace("_rpm", "_rad_s") for f in dataclasses.fields(config.Engine)} <= names


def test_the_status_and_command_records_are_the_signal_dataclasses():
    assert records.STATUS.names == tuple(f.name for f in dataclasses.fields(VehicleStatus))
    assert records.COMMANDS.names == tuple(f.name for f in dataclasses.fields(HcuCommands))


def test_a_calibration_that_does_not_fit_the_records_is_one_line(cal):
    long = dataclasses.replace(cal.hcu.regen, speed_rpm=list(range(1000, 1000 + 40 * 10, 10)),
                               phase1_Nm=[1.0] * 40, phase2_Nm=[1.0] * 40)
    bad = dataclasses.replace(cal, hcu=dataclasses.replace(cal.hcu, regen=long))
    with pytest.raises(SimulationError, match="'hcu.regen.speed_rpm' has more values than the model's records hold"):
        sim.Records.of(bad, RunOptions())


ENTRY_POINTS = ("run_cycles", "hcu_cycle", "plant_side_cycle", "plant_steps", "report_status")
COMPILE_PROBE = """
import json
from isg_hil import config, loop, sim
sim.compile_core(config.load_calibration())
print(json.dumps({name: [sum(getattr(loop, name).stats.cache_hits.values()),
                         sum(getattr(loop, name).stats.cache_misses.values())] for name in %r}))
""" % (ENTRY_POINTS,)


def test_isg_hil_compile_leaves_nothing_for_a_plant_or_hcu_process_to_compile(tmp_path):
    """After `isg-hil compile` (what tools/setup.sh ends with) a new process finds every entry point a
    run starts with in numba's cache: hits, no misses (numba's own dispatcher statistics)."""
    env = {**os.environ, "ISG_HIL_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", "compile"], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0 and "model core ready in" in done.stderr and str(tmp_path / "cache") in done.stderr, \
        done.stderr
    probe = subprocess.run([sys.executable, "-c", COMPILE_PROBE], env=env, capture_output=True, text=True, timeout=600)
    assert probe.returncode == 0, probe.stderr
    stats = json.loads(probe.stdout)
    assert all(hits >= 1 and misses == 0 for hits, misses in stats.values()), stats


def test_a_process_that_loads_the_core_leaves_scipy_linalg_unloaded_but_importable():
    """numba's BLAS check would import scipy.linalg at the first compiled call (about 0.4 s of every
    plant and HCU start) for linear algebra the core never does: `jit` loads numba's array maths
    with scipy.linalg hidden, which a process that wants it still imports afterwards."""
    probe = ("import sys\nfrom isg_hil import config, sim\nsim.compile_core(config.load_calibration())\n"
             "print('scipy.linalg' in sys.modules)\nimport scipy.linalg\nprint(scipy.linalg.norm([3.0, 4.0]))")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=600)
    assert done.stdout.split() == ["False", "5.0"], done.stderr[-2000:]

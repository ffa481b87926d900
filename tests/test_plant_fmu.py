"""An FMU as the plant (`--plant-fmu`, `--fmu-map`): our plant exported and loaded back gives the
native plant's run (offline and on the bus, within 0.5 %), a plant FMU that is not ours drives a
cycle, the harness runs on an FMU plant, and what a user can get wrong gets one line."""

import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")

from isg_hil import config, sim  # noqa: E402
from isg_hil.cycles import load_cycle  # noqa: E402
from isg_hil.fmu.export import export, map_path_of  # noqa: E402
from isg_hil.fmu.plant_fmu import FmuPlant  # noqa: E402
from isg_hil.options import RunOptions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ISG_HIL = [sys.executable, "-m", "isg_hil.cli"]
SIMPLE = ROOT / "tests" / "fmus" / "simple_vehicle.py"
SIMPLE_MAP = ROOT / "tests" / "fmus" / "simple_vehicle.toml"


@pytest.fixture(scope="module")
def ours(tmp_path_factory):
    fmu = export(tmp_path_factory.mktemp("ours") / "plant.fmu")
    return fmu, map_path_of(fmu)


@pytest.fixture(scope="module")
def simple(tmp_path_factory):
    where = tmp_path_factory.mktemp("simple")
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(SIMPLE), "-d", str(where)], check=True,
                   capture_output=True)
    return where / "SimpleCar.fmu"


def relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-12)


def test_our_plant_exported_and_loaded_back_runs_the_nedc_as_the_native_plant(ours):
    """Offline, NEDC 0-200 s. Not bit for bit: the FMU (like the bench) sums the energy, fuel and
    distance integrals one plant step at a time, the offline loop ten steps per `advance` call; the
    states themselves (speeds, SoC) take the same steps."""
    cal = config.load_calibration()
    opts = RunOptions()
    cycle = load_cycle("nedc", opts.cycle_s, 1, None, 200.0)
    native = sim.run(cycle, cal, opts)
    plant = FmuPlant(*ours, opts.dt)
    try:
        via_fmu = sim.run(cycle, cal, opts, plant=plant)
    finally:
        plant.close()
    assert relative(via_fmu.distance_m, native.distance_m) < 1e-9
    assert relative(via_fmu.fuel_kg, native.fuel_kg) < 1e-9
    assert relative(via_fmu.soc[-1], native.soc[-1]) < 1e-9
    assert relative(via_fmu.energy_J["regen"], native.energy_J["regen"]) < 1e-9


def bus_summary(tmp_path, name, *extra):
    out = tmp_path / name
    done = subprocess.run([*ISG_HIL, "run", "--to", "200", "--time-scale", "3", "--no-ui", "--out", str(out), *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads((out / "summary.json").read_text()), done.stdout


@pytest.mark.soak
def test_on_the_bus_the_fmu_plant_matches_the_native_plant_within_half_a_percent(ours, tmp_path):
    """NEDC 0-200 s at 3x, our HCU: two real-time runs (frames arrive at slightly different plant
    steps in each), so within 0.5 %, not bit for bit. Two minutes of real time: the soak lane; the
    bus lane drives the FMU plant on the bus in the harness test below and in docs/fmu.md."""
    native, _ = bus_summary(tmp_path, "native")
    fmu, printed = bus_summary(tmp_path, "fmu", "--plant-fmu", str(ours[0]), "--fmu-map", str(ours[1]))
    assert fmu["plant"]["fmu"] == str(ours[0]) and fmu["plant"]["outputs_not_given"] == []
    assert "FMU " in printed and fmu["completed"]
    assert relative(fmu["distance_km"], native["distance_km"]) < 0.005
    assert relative(fmu["fuel"]["grams"], native["fuel"]["grams"]) < 0.005
    assert relative(fmu["soc"]["end"] - fmu["soc"]["start"] + 1.0, native["soc"]["end"] - native["soc"]["start"] + 1.0) < 0.005
    assert abs(fmu["soc"]["end"] - native["soc"]["end"]) < 0.005 * native["soc"]["end"]


@pytest.mark.bus
def test_the_harness_runs_on_the_fmu_plant(ours, tmp_path):
    """A selection of the harness (functions, a fault reaction, diagnostics) with the FMU as plant."""
    selection = ["harness/test_functions.py::test_launch_from_standstill_reaches_the_target_speed",
                 "harness/test_faults.py::test_a_silent_peer_stops_the_isg_until_it_is_back[BMS_Status]",
                 "harness/test_diagnostics.py::test_a_silent_peer_sets_its_dtc[BMS_Status]"]
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *selection, "--time-scale", "3",
                           "--harness-out", str(tmp_path / "results"), "--plant-fmu", str(ours[0]),
                           "--fmu-map", str(ours[1])], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    assert "3 passed" in done.stdout


def test_a_plant_fmu_that_is_not_ours_drives_a_cycle(simple, tmp_path):
    """tests/fmus/simple_vehicle.py: its own names, units (rpm, km/h, %, kN), the machine's torque
    counted the other way, no fuel or energies: NEDC 0-200 s completes and follows the cycle."""
    out = tmp_path / "simple"
    done = subprocess.run([*ISG_HIL, "simulate", "--to", "200", "--out", str(out), "--plant-fmu", str(simple),
                           "--fmu-map", str(SIMPLE_MAP)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert "fuel_mass" in s["plant"]["outputs_not_given"] and "distance" not in s["plant"]["outputs_not_given"]
    assert abs(s["distance_km"] - 1.01) < 0.06                      # ECE-15 hills: about 1.0 km by 200 s
    assert s["speed_error_kmh"]["rms"] < 1.5
    assert s["soc"]["end"] > s["soc"]["start"]                      # it regenerated (the sign convention held)
    assert "not given by the" in done.stdout                         # the table says which figures are 0


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind to see a write into freed memory")
def test_a_pythonfmu_plant_that_is_not_ours_exits_without_touching_freed_memory(simple):
    """PythonFMU 0.7.0's binary frees its state twice at process exit (`fmu.pythonfmu_exit`); an FMU
    that is not ours does not release it itself, so the loader must. glibc aborts on it only now
    and then (CI: `simulate` with this FMU, exit -6, "corrupted double-linked list"); valgrind
    sees the read of the freed block in `finalizePythonInterpreter` in every run without the release."""
    script = ("import sys\nfrom isg_hil.fmu.plant_fmu import FmuPlant\n"
              "FmuPlant(sys.argv[1], sys.argv[2], 0.001).close()\n")
    done = subprocess.run(["valgrind", "-q", "--undef-value-errors=no", sys.executable, "-c", script, str(simple),
                           str(SIMPLE_MAP)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert "finalizePythonInterpreter" not in done.stderr, done.stderr[-3000:]
    assert done.returncode == 0, done.stderr[-2000:]


def rewritten(fmu: Path, where: Path, name: str, edit) -> Path:
    """A copy of `fmu` whose modelDescription.xml went through `edit`."""
    out = where / name
    with zipfile.ZipFile(fmu) as z, zipfile.ZipFile(out, "w") as w:
        for item in z.namelist():
            data = z.read(item)
            if item == "modelDescription.xml":
                data = edit(data.decode()).encode()
            w.writestr(item, data)
    return out


def one_line(args, words):
    done = subprocess.run([*ISG_HIL, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and words in done.stderr and done.stderr.count("\n") == 1, done.stderr
    return done


def test_hostile_fmus_and_maps_get_one_line(ours, simple, tmp_path):
    fmu, good_map = ours
    sim_args = ["simulate", "--to", "5", "--out", str(tmp_path / "run")]
    one_line([*sim_args, "--plant-fmu", str(fmu)], "needs --fmu-map")
    one_line([*sim_args, "--plant-fmu", str(tmp_path / "none.fmu"), "--fmu-map", str(good_map)], "no such FMU file")
    (tmp_path / "junk.fmu").write_text("not a zip")
    one_line([*sim_args, "--plant-fmu", str(tmp_path / "junk.fmu"), "--fmu-map", str(good_map)], "not a readable FMU")
    fmi3 = rewritten(fmu, tmp_path, "fmi3.fmu", lambda x: x.replace('fmiVersion="2.0"', 'fmiVersion="3.0"'))
    one_line([*sim_args, "--plant-fmu", str(fmi3), "--fmu-map", str(good_map)], "FMI 3.0")
    me = rewritten(fmu, tmp_path, "me.fmu", lambda x: re.sub(r"<CoSimulation\b", "<ModelExchange", x))
    one_line([*sim_args, "--plant-fmu", str(me), "--fmu-map", str(good_map)], "model-exchange FMU only")
    bad = tmp_path / "bad.toml"
    bad.write_text(good_map.read_text().replace('crank_speed = "crank_speed"', 'crank_speed = "no_such_var"'))
    one_line([*sim_args, "--plant-fmu", str(fmu), "--fmu-map", str(bad)], "the FMU has no variable 'no_such_var'")
    bad.write_text(good_map.read_text().replace('vehicle_speed = "vehicle_speed"',
                                                'vehicle_speed = {variable = "vehicle_speed", unit = "kg"}'))
    one_line([*sim_args, "--plant-fmu", str(fmu), "--fmu-map", str(bad)], "does not convert to m/s")
    bad.write_text(good_map.read_text().replace('soc = "soc"\n', ''))
    one_line([*sim_args, "--plant-fmu", str(fmu), "--fmu-map", str(bad)], "must map soc")


def test_a_failing_do_step_ends_the_run_with_what_it_has(simple, tmp_path):
    failing = tmp_path / "failing.toml"
    failing.write_text(SIMPLE_MAP.read_text() + "fail_after_s = 3.0\n")
    out = tmp_path / "run"
    done = one_line(["simulate", "--to", "10", "--out", str(out), "--plant-fmu", str(simple), "--fmu-map", str(failing)],
                    "doStep at t = 3.0")
    assert str(out) in done.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is False
    rows = (out / "timeseries.csv").read_text().splitlines()[1:]
    assert 55 <= len(rows) <= 62, len(rows)                          # 20 Hz up to the failure at 3 s
    bus = tmp_path / "bus"
    done = subprocess.run([*ISG_HIL, "run", "--to", "10", "--time-scale", "3", "--no-ui", "--out", str(bus),
                           "--plant-fmu", str(simple), "--fmu-map", str(failing)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 2 and "doStep at t = 3.0" in last and "Traceback" not in done.stderr, done.stderr
    assert json.loads((bus / "summary.json").read_text())["completed"] is False
    assert (bus / "trace.log").stat().st_size > 0
    shutil.rmtree(bus)

"""Our plant as an FMI 2.0 co-simulation FMU: exported with PythonFMU, valid for FMPy, and
stepped by FMPy's own `simulate_fmu` bit for bit as the plant steps natively (the same compiled
`loop.plant_steps` behind the boundary of `plant.boundary`)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from isg_hil import config  # noqa: E402
from isg_hil.fmu.export import export, validate  # noqa: E402
from isg_hil.fmu.plant_model import PlantModel, parameters  # noqa: E402
from isg_hil.plant.boundary import INPUTS, OUTPUTS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
INPUT_CSV = ROOT / "docs" / "data" / "fmu_inputs.csv"
OUT_NAMES = [p.name for p in OUTPUTS]


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    return export(tmp_path_factory.mktemp("fmu") / "plant.fmu")


def test_the_exported_fmu_is_valid_and_describes_the_boundary(plant_fmu):
    assert validate(plant_fmu) == []
    md = fmpy.read_model_description(str(plant_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    by_name = {v.name: v for v in md.modelVariables}
    for port in INPUTS:
        assert by_name[port.name].causality == "input" and by_name[port.name].type == port.kind
    for port in OUTPUTS:
        assert by_name[port.name].causality == "output"
    cal = config.load_calibration()
    for p in parameters(cal, "torquesplit"):
        v = by_name[p.name]
        assert v.causality == "parameter" and float(v.start) == p.start and v.unit == p.unit
        assert float(v.min) == p.minimum and float(v.max) == p.maximum
    assert by_name["vehicle.mass_kg"].unit == "kg" and by_name["engine_combustion_torque"].unit == "N.m"


IN_NAMES = [p.name for p in INPUTS]


def simulate(plant_fmu, stop: float, step: float, **kwargs):
    """FMPy's simulate_fmu with the CSV's inputs, recording the inputs as the FMU saw them too
    (FMPy interpolates continuous inputs between the CSV's rows)."""
    inputs = fmpy.util.read_csv(str(INPUT_CSV))
    return fmpy.simulate_fmu(str(plant_fmu), stop_time=stop, output_interval=step, input=inputs,
                             output=OUT_NAMES + IN_NAMES, **kwargs)


def native(recorded, step: float, overrides=None):
    """PlantModel driven as the FMU was: FMPy samples a row after each doStep, with the inputs that
    step had (it sets the next ones before the next step), so row i+1's inputs drive step i."""
    model = PlantModel(config.load_calibration())
    model.start(overrides)
    rows = [[model.get(name) for name in OUT_NAMES]]
    for row in recorded[1:]:
        for name in IN_NAMES:
            model.set(name, row[name])
        model.step(step)
        rows.append([model.get(name) for name in OUT_NAMES])
    return np.array(rows, dtype=float)


def test_fmpy_simulate_fmu_matches_the_native_plant_bit_for_bit(plant_fmu):
    result = simulate(plant_fmu, 4.0, 0.01)
    got = np.column_stack([result[n].astype(float) for n in OUT_NAMES])
    expected = native(result, 0.01)
    assert got.shape == expected.shape == (401, len(OUT_NAMES))
    assert np.array_equal(got, expected), np.abs(got - expected).max(axis=0)
    assert got[-1, OUT_NAMES.index("distance")] > 5.0          # the car moved: the inputs reached it


def test_fmpy_s_command_line_simulates_it_and_exits_cleanly(plant_fmu, tmp_path):
    """FMPy's own command line, in processes of their own, exits 0 with its result written: PythonFMU
    0.7.0's binary frees its state twice at process exit (`fmu.pythonfmu_exit`); before the FMU
    released it from Python's atexit, glibc aborted (exit 134) after the result was written, in
    every run here with the fault handler on."""
    for attempt in range(3):
        out = tmp_path / f"out-{attempt}.csv"
        proc = subprocess.run([sys.executable, "-X", "faulthandler", "-m", "fmpy.cli", "simulate", str(plant_fmu),
                               "--input-file", str(INPUT_CSV), "--stop-time", "2", "--output-interval", "0.01",
                               "--output-variables", "crank_speed", "vehicle_speed", "--output-file", str(out)],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (proc.returncode, proc.stderr[-1500:])
        assert len(out.read_text().splitlines()) == 202                     # the header and t = 0 .. 2 s


def test_parameters_change_the_plant_as_the_calibration_does(plant_fmu):
    heavy = simulate(plant_fmu, 2.0, 0.01, start_values={"vehicle.mass_kg": 2500.0})
    speed = OUT_NAMES.index("vehicle_speed")
    assert np.array_equal(heavy["vehicle_speed"], native(heavy, 0.01, {"vehicle.mass_kg": 2500.0})[:, speed])
    assert heavy["vehicle_speed"][-1] < native(heavy, 0.01)[-1, speed]


def test_a_step_that_is_not_whole_plant_steps_is_refused_by_do_step(plant_fmu):
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(plant_fmu))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(plant_fmu)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.002)
    with pytest.raises(FMICallException, match="discard"):
        fmu.doStep(currentCommunicationPoint=0.002, communicationStepSize=0.0015)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("args,words", [
    (["fmu", "validate", "no-such.fmu"], "no such FMU file"),
    (["fmu", "validate", "README.md"], "not a readable FMU"),
    (["fmu", "export", "plant.zip"], "must end in .fmu"),
])
def test_bad_input_gets_one_line(tmp_path, args, words):
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", *args], cwd=ROOT if "README" in args[-1] else tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and words in done.stderr and done.stderr.count("\n") == 1, done.stderr

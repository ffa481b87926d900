"""Any FMI 2.0 co-simulation FMU as the plant, through FMPy, mapped onto the plant's boundary.

The map file (TOML) names the FMU's variable for each port of `plant.boundary`, in the FMU's own
units and signs, and may set the FMU's parameters:

    [inputs]
    engine_combustion_torque = "engine.T_ind"            # the FMU variable, in its declared unit
    isg_torque = {variable = "isg.torque", scale = -1.0}  # a sign the FMU counts the other way
    [outputs]
    vehicle_speed = {variable = "car.v", unit = "km/h"}   # a unit the FMU does not declare itself
    [parameters]
    "car.mass" = 1564.0

Required outputs: crank_speed, vehicle_speed, soc, clutch_slip; the others (clutch torque and
state, fuel, distance, the energies) are read when mapped and stay zero otherwise (the run's
figures then miss them; `missing_outputs` lists them). Inputs not mapped are not given to the FMU.
Each value is converted between the FMU's unit (the map's `unit`, else the one the FMU declares,
else the boundary's SI unit) and the boundary's SI unit (`UNITS`); a unit of another dimension
is refused. Between two controller-cycle boundaries the actuators are constant,
so the bench's n plant steps are one `doStep` of n x dt.

Refused with a one-line `FmuError`: a file that is no FMU, an FMI version other than 2.0, a
model-exchange-only FMU, a map naming a variable the FMU lacks or a port the boundary lacks, a
unit that does not convert, a `doStep` that fails (the caller then writes what it has).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from isg_hil.config import read_toml
from isg_hil.fmu.export import FmuError
from isg_hil.fmu.pythonfmu_exit import release_state_at_exit
from isg_hil.plant.boundary import INPUTS, OUTPUTS, Port

REQUIRED_OUTPUTS = ("crank_speed", "vehicle_speed", "soc", "clutch_slip")
#: unit -> (SI unit of the boundary, factor to SI)
UNITS = {
    "N.m": ("N.m", 1.0), "Nm": ("N.m", 1.0), "kN.m": ("N.m", 1e3),
    "N": ("N", 1.0), "kN": ("N", 1e3),
    "rad/s": ("rad/s", 1.0), "rpm": ("rad/s", 2.0 * math.pi / 60.0), "1/min": ("rad/s", 2.0 * math.pi / 60.0),
    "m/s": ("m/s", 1.0), "km/h": ("m/s", 1.0 / 3.6),
    "1": ("1", 1.0), "": ("1", 1.0), "%": ("1", 0.01),
    "kg": ("kg", 1.0), "g": ("kg", 1e-3),
    "m": ("m", 1.0), "km": ("m", 1e3),
    "J": ("J", 1.0), "kJ": ("J", 1e3), "MJ": ("J", 1e6), "W.h": ("J", 3600.0), "kW.h": ("J", 3.6e6),
    "kg/J": ("kg/J", 1.0), "g/kW.h": ("kg/J", 1e-3 / 3.6e6), "g/kWh": ("kg/J", 1e-3 / 3.6e6),
}


@dataclass
class Binding:
    port: Port
    variable: str
    reference: int
    kind: str             # the FMU variable's type: Real, Integer, Boolean
    factor: float         # FMU value x factor = SI value


class FmuPlant:
    def __init__(self, fmu_path: Path | str, map_path: Path | str, dt: float, instantiate: bool = True):
        """`instantiate=False` checks the FMU's description and the map without loading its binary."""
        try:
            import fmpy
            from fmpy.fmi2 import FMU2Slave
        except ImportError:
            raise FmuError("--plant-fmu needs the fmu extra: pip install -e '.[fmu]' (FMPy)") from None
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise FmuError(f"{self.path}: no such FMU file")
        version = fmi_version(self.path)
        if version != "2.0":
            raise FmuError(f"{self.path}: FMI {version}: the bench steps FMI 2.0 co-simulation FMUs")
        try:
            md = fmpy.read_model_description(str(self.path), validate=False)
        except Exception as exc:  # a broken model description
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise FmuError(f"{self.path}: not a readable FMU: {first}") from None
        if md.coSimulation is None:
            raise FmuError(f"{self.path}: a model-exchange FMU only: the bench needs FMI 2.0 co-simulation "
                           "(export it for co-simulation)")
        self.dt = dt
        self.variables = {v.name: v for v in md.modelVariables}
        mapping = read_toml(Path(map_path), FmuError, "no such FMU map file")
        where = f"{map_path}"
        unknown = set(mapping) - {"inputs", "outputs", "parameters"}
        if unknown:
            raise FmuError(f"{where}: unknown table(s) {', '.join(sorted(unknown))} (expected inputs, outputs, parameters)")
        self.inputs = self._bind(mapping.get("inputs", {}), {p.name: p for p in INPUTS}, where, "inputs")
        self.outputs = self._bind(mapping.get("outputs", {}), {p.name: p for p in OUTPUTS}, where, "outputs")
        missing = [name for name in REQUIRED_OUTPUTS if name not in {b.port.name for b in self.outputs}]
        if missing:
            raise FmuError(f"{where}: [outputs] must map {', '.join(missing)} (the plant-side ECUs read them)")
        self.missing_outputs = [p.name for p in OUTPUTS if p.name not in {b.port.name for b in self.outputs}]
        self.input_groups, self.output_groups = self._groups(self.inputs), self._groups(self.outputs)
        parameters = mapping.get("parameters", {})
        for name, value in parameters.items():
            if name not in self.variables:
                raise FmuError(f"{where}: [parameters] {name!r}: the FMU has no such variable")
            if not isinstance(value, (int, float, bool)):
                raise FmuError(f"{where}: [parameters] {name!r}: expected a number or true/false, got {value!r}")
        self.fmu = None
        if not instantiate:
            return
        self._tmp = tempfile.mkdtemp(prefix="isg-hil-fmu-")
        unzipped = fmpy.extract(str(self.path), unzipdir=self._tmp)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
        release_state_at_exit(Path(unzipped) / "resources")    # any PythonFMU plant, not only ours
        self.time = 0.0
        try:
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for name, value in parameters.items():
                self._set(self.variables[name].valueReference, self.variables[name].type, value)
            self.fmu.exitInitializationMode()
        except Exception as exc:  # FMICallException and the FMU's own errors
            self.close()
            raise FmuError(f"{self.path}: initialisation failed: {str(exc).splitlines()[0] if str(exc) else exc}") from None

    def _bind(self, table: dict, ports: dict, where: str, section: str) -> list[Binding]:
        out = []
        for name, spec in table.items():
            if name not in ports:
                raise FmuError(f"{where}: [{section}] {name!r} is not a port of the plant's boundary "
                               f"(known: {', '.join(ports)})")
            spec = {"variable": spec} if isinstance(spec, str) else dict(spec)
            variable = spec.get("variable")
            if not isinstance(variable, str):
                raise FmuError(f"{where}: [{section}] {name}: needs variable = \"NAME\"")
            v = self.variables.get(variable)
            if v is None:
                raise FmuError(f"{where}: [{section}] {name}: the FMU has no variable {variable!r}")
            if section == "inputs" and v.causality not in ("input", "parameter"):
                raise FmuError(f"{where}: [inputs] {name}: {variable!r} is a {v.causality} of the FMU, not an input")
            if section == "outputs" and v.causality not in ("output", "local"):
                raise FmuError(f"{where}: [outputs] {name}: {variable!r} is a {v.causality} of the FMU, not an output")
            port = ports[name]
            factor = 1.0
            if port.kind == "Real":
                unit = spec.get("unit") or v.unit or port.unit      # undeclared: the boundary's SI unit
                si, to_si = UNITS.get(unit, (None, None))
                if si is None:
                    raise FmuError(f"{where}: [{section}] {name}: unit {unit!r} of {variable!r} is not one the bench "
                                   f"converts (known: {', '.join(u for u in UNITS if u)})")
                if si != (port.unit or "1"):
                    raise FmuError(f"{where}: [{section}] {name}: unit {unit!r} of {variable!r} does not convert to "
                                   f"{port.unit or '1'}")
                factor = to_si * float(spec.get("scale", 1.0))
            out.append(Binding(port, variable, v.valueReference, v.type, factor))
        return out

    def _set(self, ref: int, kind: str, value) -> None:
        if kind == "Real":
            self.fmu.setReal([ref], [float(value)])
        elif kind == "Integer" or kind == "Enumeration":
            self.fmu.setInteger([ref], [int(value)])
        else:
            self.fmu.setBoolean([ref], [bool(value)])

    def _groups(self, bindings: list[Binding]) -> dict:
        """Bindings by FMI type, so that each doStep makes one get or set call per type."""
        groups = {}
        for b in bindings:
            kind = "Integer" if b.kind == "Enumeration" else b.kind
            groups.setdefault(kind, []).append(b)
        return {kind: ([b.reference for b in group], group) for kind, group in groups.items()}

    def sync(self, state) -> None:
        """The FMU's outputs into `state` (after its initialisation: the run starts from its state)."""
        s = state[0]
        get = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}
        for kind, (refs, group) in self.output_groups.items():
            for b, value in zip(group, get[kind](refs)):
                s[b.port.field] = value * b.factor if b.port.kind == "Real" else value

    def advance(self, state, steps: int) -> None:
        """`steps` plant steps: the actuators of `state` in, one doStep, the outputs into `state`."""
        s = state[0]
        for kind, (refs, group) in self.input_groups.items():
            if kind == "Real":
                self.fmu.setReal(refs, [float(s[b.port.field]) / b.factor if b.port.kind == "Real"
                                        else float(s[b.port.field]) for b in group])
            elif kind == "Integer":
                self.fmu.setInteger(refs, [int(s[b.port.field]) for b in group])
            else:
                self.fmu.setBoolean(refs, [bool(s[b.port.field]) for b in group])
        h = steps * self.dt
        try:
            self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=h)
        except Exception as exc:  # FMICallException: the FMU refused or failed the step
            raise FmuError(f"{self.path}: doStep at t = {self.time:.3f} s failed: "
                           f"{str(exc).splitlines()[0] if str(exc) else exc}") from None
        self.time += h
        self.sync(state)

    def close(self) -> None:
        if getattr(self, "fmu", None) is None:
            return
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        except Exception:  # an instance that never came up, or failed: nothing more to free
            pass
        shutil.rmtree(self._tmp, ignore_errors=True)


def fmi_version(path: Path) -> str:
    """The fmiVersion attribute of an FMU's model description; FmuError for a file that is no FMU."""
    import xml.etree.ElementTree as ET
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (zipfile.BadZipFile, KeyError, ET.ParseError, OSError) as exc:
        raise FmuError(f"{path}: not a readable FMU: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return root.get("fmiVersion", "unknown")


def check_plant_fmu(fmu_path: Path | None, map_path: Path | None) -> None:
    """FmuError if `--plant-fmu PATH --fmu-map MAP` could not be opened, without loading the FMU's binary.

    For a process that only checks and leaves the stepping to another: an FMU whose binary embeds an
    interpreter (PythonFMU's do) may corrupt the heap of a Python host at its exit."""
    if fmu_path is None and map_path is None:
        return
    _require_both(fmu_path, map_path)
    FmuPlant(fmu_path, map_path, 0.001, instantiate=False)


def _require_both(fmu_path: Path | None, map_path: Path | None) -> None:
    if fmu_path is None:
        raise FmuError("--fmu-map needs --plant-fmu (the FMU it maps)")
    if map_path is None:
        raise FmuError("--plant-fmu needs --fmu-map MAP.toml (which FMU variable is which port of the plant)")


def open_plant_fmu(fmu_path: Path | None, map_path: Path | None, dt: float) -> FmuPlant | None:
    """`--plant-fmu PATH --fmu-map MAP`: the FMU plant, or None for ours."""
    if fmu_path is None and map_path is None:
        return None
    _require_both(fmu_path, map_path)
    return FmuPlant(fmu_path, map_path, dt)

"""`isg-hil fmu export`: our plant as an FMI 2.0 co-simulation FMU, checked by FMPy.

PythonFMU builds the FMU from `fmu/slave.py` with the calibration (`ecus/`) and `plant.json`
as resources. Its model description lacks what FMI 2.0 asks of a model with outputs and what a
user needs of its variables, so it is completed here: the outputs as `InitialUnknowns`, units
(`UnitDefinitions`, SI base units), the parameters' ranges from the calibration schema, and each
variable's description from `plant.boundary`. FMPy's `validate_fmu` must then find no problem.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from isg_hil import config
from isg_hil.errors import UserError
from isg_hil.fmu.plant_model import parameters
from isg_hil.plant.boundary import INPUTS, OUTPUTS

#: FMI unit name -> SI base-unit exponents (kg, m, s, A, K, mol, cd, rad)
BASE_UNITS = {
    "N.m": {"kg": 1, "m": 2, "s": -2}, "kg/J": {"s": 2, "m": -2}, "N": {"kg": 1, "m": 1, "s": -2},
    "rad/s": {"s": -1, "rad": 1}, "m/s": {"m": 1, "s": -1}, "kg": {"kg": 1}, "m": {"m": 1}, "J": {"kg": 1, "m": 2, "s": -2},
    "m2": {"m": 2}, "kg/m3": {"kg": 1, "m": -3}, "m/s2": {"m": 1, "s": -2}, "kg.m2": {"kg": 1, "m": 2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "N.m.s2/rad2": {"kg": 1, "m": 2, "rad": -2},
    "A.h": {"A": 1, "s": 1}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "1": {},
}
FACTORS = {"A.h": 3600.0}


class FmuError(ValueError, UserError):
    """An FMU that cannot be built, read or used as asked (one-line message)."""


def map_path_of(fmu: Path) -> Path:
    """The map file written beside an exported FMU: `plant.fmu` -> `plant.map.toml`."""
    return Path(fmu).with_suffix(".map.toml")


def write_map(path: Path) -> Path:
    """The map of our FMU onto the plant's boundary (the same names, SI units): `--fmu-map` for it."""
    lines = ["# isg-hil fmu export: our plant's variables for the plant's boundary (isg-hil ... --plant-fmu "
             "FMU --fmu-map THIS)", "[inputs]"]
    lines += [f'{p.name} = "{p.name}"' for p in INPUTS]
    lines += ["", "[outputs]"] + [f'{p.name} = "{p.name}"' for p in OUTPUTS]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def export(out: Path, ecus: Path | None = None, variant: str = "torquesplit", dt: float = 0.001) -> Path:
    """Build `out` (.fmu) and its map file beside it (`map_path_of`); returns the FMU's path."""
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        raise FmuError("isg-hil fmu needs the fmu extra: pip install -e '.[fmu]' (PythonFMU and FMPy)") from None
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuError(f"{out}: an FMU file must end in .fmu")
    cal = config.load_calibration(ecus)
    ecus_dir = Path(ecus) if ecus is not None else config.default_ecus_dir()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copytree(ecus_dir, tmp / "ecus", ignore=shutil.ignore_patterns("*~", "__pycache__"))
        (tmp / "plant.json").write_text(json.dumps({"variant": variant, "dt": dt}))
        script = tmp / "isg_hil_plant.py"
        shutil.copy(Path(__file__).with_name("slave.py"), script)
        built = FmuBuilder.build_FMU(script, dest=tmp / "build", project_files=[tmp / "ecus", tmp / "plant.json"])
        out.parent.mkdir(parents=True, exist_ok=True)
        _complete_model_description(Path(built), out, parameters(cal, variant))
    write_map(map_path_of(out))
    return out


def _complete_model_description(built: Path, out: Path, params) -> None:
    with zipfile.ZipFile(built) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    ports = {p.name: p for p in INPUTS + OUTPUTS}
    by_param = {p.name: p for p in params}
    used = set()
    for var in root.iter("ScalarVariable"):
        name = var.get("name")
        typed = next(iter(var))
        if name in by_param:
            p = by_param[name]
            typed.set("unit", p.unit)
            typed.set("min", f"{p.minimum:.16g}")
            typed.set("max", f"{p.maximum:.16g}")
            var.set("description", f"calibration {name} (ecus/{name.split('.')[0]}.toml)")
            used.add(p.unit)
        elif name in ports:
            port = ports[name]
            var.set("description", port.description)
            if port.kind == "Real" and port.unit:
                typed.set("unit", port.unit)
                used.add(port.unit)
    units = ET.Element("UnitDefinitions")
    for unit in sorted(used):
        u = ET.SubElement(units, "Unit", name=unit)
        base = {k: str(v) for k, v in BASE_UNITS[unit].items()}
        if unit in FACTORS:
            base["factor"] = f"{FACTORS[unit]:g}"
        ET.SubElement(u, "BaseUnit", base)
    children = list(root)
    at = next(i for i, c in enumerate(children) if c.tag in ("CoSimulation", "ModelExchange")) + 1
    root.insert(at, units)
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    if outputs is not None and structure.find("InitialUnknowns") is None:
        initial = ET.SubElement(structure, "InitialUnknowns")
        for unknown in outputs:
            ET.SubElement(initial, "Unknown", index=unknown.get("index"))
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)


def validate(path: Path) -> list[str]:
    """FMPy's problems with the FMU (empty: valid)."""
    from fmpy.validation import validate_fmu

    if not Path(path).is_file():
        raise FmuError(f"{path}: no such FMU file")
    try:
        return list(validate_fmu(str(path)))
    except Exception as exc:  # a file that is no zip, no model description, ...
        raise FmuError(f"{path}: not a readable FMU: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None

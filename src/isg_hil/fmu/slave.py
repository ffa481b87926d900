"""The FMI 2.0 co-simulation slave of our plant (PythonFMU): `plant_model.PlantModel` behind FMI.

`isg-hil fmu export` builds an FMU around this file; the FMU's resources hold `ecus/` (the
calibration it was exported with) and `plant.json` (variant, plant step). The FMU runs in a
Python that has isg-hil installed (PythonFMU FMUs embed the interpreter of the importing tool's
environment: FMPy in this project's `.venv`).
"""

import json
from pathlib import Path

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

from isg_hil import config
from isg_hil.fmu.plant_model import PlantModel, parameters
from isg_hil.fmu.pythonfmu_exit import release_state_at_exit
from isg_hil.plant.boundary import INPUTS, OUTPUTS

KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class IsgHilPlant(Fmi2Slave):
    author = "isg-hil"
    description = ("ISG hybrid powertrain plant (Shen et al. 2010, eq. 1-8): crank with engine and ISG, "
                   "Karnopp clutch, 5-speed gearbox, vehicle, battery SoC")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = Path(self.resources) if self.resources else None
        release_state_at_exit(resources)
        settings = {"variant": "torquesplit", "dt": 0.001}
        ecus = None
        if resources is not None and (resources / "plant.json").is_file():
            settings = json.loads((resources / "plant.json").read_text())
            ecus = resources / "ecus"
        cal = config.load_calibration(ecus)
        self.model = PlantModel(cal, settings["variant"], settings["dt"])
        self.defaults = {p.name: p.start for p in parameters(cal, settings["variant"])}
        self.values = dict(self.defaults)
        for name in self.defaults:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        getter=lambda n=name: self.values[n],
                                        setter=lambda v, n=name: self.values.__setitem__(n, v)))
        for port in INPUTS:
            self.register_variable(KINDS[port.kind](port.name, causality=Fmi2Causality.input, variability=_variability(port),
                                                    getter=lambda n=port.name: self.model.get(n),
                                                    setter=lambda v, n=port.name: self.model.set(n, v)))
        for port in OUTPUTS:
            self.register_variable(KINDS[port.kind](port.name, causality=Fmi2Causality.output, variability=_variability(port),
                                                    getter=lambda n=port.name: self.model.get(n)))

    def exit_initialization_mode(self):
        inputs = {p.name: self.model.get(p.name) for p in INPUTS}
        changed = {k: v for k, v in self.values.items() if v != self.defaults[k]}
        self.model.start(changed)
        for name, value in inputs.items():
            self.model.set(name, value)

    def do_step(self, current_time, step_size):
        try:
            self.model.step(step_size)
        except ValueError:
            return False
        return True


def _variability(port):
    return Fmi2Variability.continuous if port.kind == "Real" else Fmi2Variability.discrete

"""Run the JRC gearshift tool (wltp-jrshift, GTR 15 / Regulation (EU) 2017/1151 Annex XXI Sub-Annex 2)
on one vehicle and one speed trace; stdin and stdout are JSON.

Run only by `tools/cycles/make_cycles.py`, with the python of a throwaway venv that has wltp-jrshift
(it pulls ~100 packages, so it is never a dependency of isg-hil). The WLTC traces themselves come from
the tool's demo input file; the vehicle, the trace (the demo file's class 3b or a given one)
and the case options come from stdin.

stdin:  {"vehicle": {RatedEnginePower, RatedEngineSpeed, IdlingEngineSpeed, VehicleTestMass, f0, f1, f2,
                     SafetyMargin, Ndv: [...], FullPowerCurve: [[rpm, kW, ASM%], ...], MaximumVelocityDefined},
         "trace": [[t, km/h], ...] (null: the demo file's class 3b WLTC),
         "downscaling": bool, "distance_compensation": bool}
stdout: {"tool": "wltp-jrshift 2.0.3", "t": [...], "original_v_kmh": the trace given, "v_kmh": the tool's
         (power-limited) trace, "gear": [...] (0 = neutral), "clutch_disengaged": [...], "downscaling_factor": f}
"""

import contextlib
import json
import os
import sys
from importlib import metadata

import numpy as np
import gearshift.core as core
from gearshift.core.load import dsp as load_dsp
from gearshift.core.model import dsp as model_dsp


def main() -> None:
    request = json.load(sys.stdin)
    demo = os.path.join(os.path.dirname(core.__file__), "..", "demos", "gs_input_demo.xlsx")
    with contextlib.redirect_stdout(sys.stderr):
        base = load_dsp({"input_file_name": demo})["base"]
        case = base["case"].iloc[0].copy()          # a class 3b case of the demo; every vehicle value is replaced
        case["class"] = "class3b"
        case["do_dsc"] = case["calc_dsc"] = bool(request["downscaling"])
        case["do_cmp"] = bool(request["distance_compensation"])
        case["do_cap"] = False
        inputs = core._obtain_inputs(case, base)["execution_case"]
        vehicle = dict(request["vehicle"])
        ndv = vehicle.pop("Ndv")
        inputs.update(vehicle)
        inputs["NoOfGears"] = len(ndv)
        inputs["gear_nbrs"] = list(range(1, len(ndv) + 1))
        inputs["Ndv"] = list(ndv)
        inputs["FullPowerCurve"] = np.array(vehicle["FullPowerCurve"], dtype=float)
        if request.get("trace") is not None:
            trace = np.array(request["trace"], dtype=float)
            inputs["Trace"] = trace
            inputs["PhaseLengths"] = [len(trace) - 1]
            # the downscaling window of Sub-Annex 1 is the WLTC's; downscaling is off for another
            # trace, but the tool still evaluates the window, so it must lie inside the trace
            n = len(trace) - 1
            inputs["ScalingStartTimes"], inputs["ScalingCorrectionTimes"], inputs["ScalingEndTimes"] = 0, n // 2, n
        out = model_dsp({"execution_case": inputs}, outputs=["shift_points", "speed_trace"])
    sp = out["shift_points"]
    gears = np.asarray(sp["InitialGearsFinalAfterClutch"]).astype(int)
    result = {
        "tool": f"wltp-jrshift {metadata.version('wltp-jrshift')}",
        "t": np.asarray(sp["TraceTimes"]).tolist(),
        "original_v_kmh": np.asarray(inputs["Trace"])[:, 1].tolist(),
        "v_kmh": np.asarray(sp["RequiredVehicleSpeeds"]).tolist(),
        "gear": gears.tolist(),
        "clutch_disengaged": np.asarray(sp["ClutchDisengaged"]).astype(bool).tolist(),
        "downscaling_factor": float(sp.get("downscalingFactor", 0.0)),
    }
    json.dump(result, sys.stdout)


if __name__ == "__main__":
    main()

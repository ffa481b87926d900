"""What the harness's bench fork server loads once (`testing.bench.bench_context`).

Importing this module imports every module a bench process runs and loads the plant's compiled
model from numba's cache, so that each bench forked from the server starts with all of it in
memory: a bench started as a fresh interpreter spent about 1.3 s of CPU on imports and cache loads
before its first step, in every test, while the other worker's bench ran in real time beside it.
A failure here is left for the bench itself to report: it then imports and loads what it needs.
"""

from isg_hil.bus.mf4 import defer

defer()                         # as the bench does: python-can without asammdf (candump traces only)

try:
    from isg_hil import config, sim
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.packing import FramePacker
    from isg_hil.bus.supervision import Supervision
    from isg_hil.testing import bench  # noqa: F401  (and with it what `_bench_main` imports)

    bench.import_bench_modules()
    sim.compile_core(config.load_calibration(None))
    _contract = BusContract(None)
    FramePacker(_contract.status)
    Supervision(_contract.commands)
except Exception:  # noqa: BLE001 - the bench reports its own errors, with the test's options
    pass

"""ASAM MDF4 (.mf4): CAN traces in the bus-logging layout, and a run's decoded physical signals.

Measurement tools (CANape, INCA, asammdf's viewer, Vector's tools) read MDF4. The frames are
stored exactly as python-can's `MF4Writer` stores them (channel groups `CAN_DataFrame`,
`CAN_ErrorFrame`, `CAN_RemoteFrame`, ASAM bus-logging channel names, its record types), so
`can.LogReader` reads them back; they are written in one piece here, with asammdf, because
`MF4Writer` extends the file frame by frame (about a second per few thousand frames: far too slow
for the plant's loop or a whole NEDC's 1.5 million frames). Bus channels are numbered from 1, as in
ASC and BLF ("can0" is channel 1).

`timeseries_mf4` writes what an MDF viewer should show of a run: the plant's time series (its
units from the column names) and every DBC signal decoded from the trace by asammdf's own
`extract_bus_logging`, with the DBC's units, both over simulated time.

asammdf comes with the `mf4` extra (`pip install 'isg-hil[mf4]'`, python-can's `[mf4]`); without
it every function here is a one-line `TraceError` that names the extra.
"""

from __future__ import annotations

import importlib
import re
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

_deferred = False           # `defer` hid asammdf from python-can

MISSING = "MF4 needs asammdf: install the mf4 extra (pip install 'isg-hil[mf4]')"


class Mf4Unavailable(ValueError):
    """asammdf is not installed (one-line message)."""


def require():
    """python-can's `can.io.mf4` with asammdf loaded (the first call after `defer` loads both), or a
    one-line `Mf4Unavailable` when asammdf is not installed."""
    global _deferred
    try:
        if _deferred:
            _deferred = False
            if sys.modules.get("asammdf", False) is None:
                del sys.modules["asammdf"]
            if "can.io.mf4" in sys.modules:
                # its classes look asammdf up in the module's globals when used, so the ones
                # python-can's LogReader and Logger already hold work after this too
                importlib.reload(sys.modules["can.io.mf4"])
        import asammdf  # noqa: F401
        from can.io import mf4
    except ImportError:
        raise Mf4Unavailable(MISSING) from None
    if getattr(mf4, "asammdf", None) is None:
        raise Mf4Unavailable(MISSING)
    return mf4


def is_mf4(path: Path) -> bool:
    return Path(path).suffix.lower() == ".mf4"


def defer() -> None:
    """Have python-can load without asammdf until an MF4 is read or written (`require`).

    python-can imports asammdf, and with it pandas and canmatrix, whenever it is imported, for its
    MF4 reader and writer, used or not: most of python-can's import time (about 0.7 s of CPU here),
    paid at every start of a plant, HCU or `isg-hil trace` process, and many times over in the vcan
    VM's emulated CPU. python-can treats an asammdf that cannot be imported as MF4 support not
    installed, so `import asammdf` fails until `require` undoes this. Every `isg-hil` verb calls it
    first; it changes nothing once python-can or asammdf is loaded."""
    global _deferred
    if "can" not in sys.modules and "asammdf" not in sys.modules:
        sys.modules["asammdf"] = None                  # `import asammdf` then raises ImportError
        _deferred = True


def available() -> bool:
    try:
        require()
    except Mf4Unavailable:
        return False
    return True


def _channel_number(channel) -> int:
    """1 for "can0" (or None), n for an integer channel n (ASC/BLF numbering)."""
    if isinstance(channel, int):
        return channel
    match = re.search(r"(\d+)$", str(channel or "can0"))
    return int(match.group(1)) + 1 if match else 1


def write_trace(frames: list, path: Path) -> int:
    """Every frame of `frames` (can.Message) into `path` as MDF4 bus logging; returns their number."""
    mf4 = require()
    from asammdf import MDF, Signal

    start = frames[0].timestamp if frames else time.time()
    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(start, timezone.utc)
    source = mf4.SourceInformation(source_type=mf4.SOURCE_BUS, bus_type=mf4.BUS_TYPE_CAN)
    kinds = (("CAN_DataFrame", mf4.STD_DTYPE, lambda m: not m.is_error_frame and not m.is_remote_frame),
             ("CAN_ErrorFrame", mf4.ERR_DTYPE, lambda m: m.is_error_frame),
             ("CAN_RemoteFrame", mf4.RTR_DTYPE, lambda m: m.is_remote_frame and not m.is_error_frame))
    for name, dtype, belongs in kinds:
        chosen = [m for m in frames if belongs(m)]
        records = np.zeros(len(chosen), dtype=dtype)
        stamps = np.array([m.timestamp - start for m in chosen], dtype="<f8")
        if chosen:
            records[f"{name}.BusChannel"] = [_channel_number(m.channel) for m in chosen]
            records[f"{name}.ID"] = [m.arbitration_id for m in chosen]
            records[f"{name}.IDE"] = [int(m.is_extended_id) for m in chosen]
            records[f"{name}.Dir"] = [0 if m.is_rx else 1 for m in chosen]
            records[f"{name}.DLC"] = [m.dlc for m in chosen]
            if name != "CAN_RemoteFrame":
                records[f"{name}.DataLength"] = [len(m.data) for m in chosen]
                data = records[f"{name}.DataBytes"]
                for i, m in enumerate(chosen):
                    data[i, :len(m.data)] = np.frombuffer(bytes(m.data), dtype=np.uint8)
        mdf.append(Signal(name=name, samples=records, timestamps=stamps, source=source))
    mdf.save(Path(path), overwrite=True, compression=2)
    mdf.close()
    return len(frames)


UNIT_SUFFIXES = (("_kmh", "km/h"), ("_rpm", "rpm"), ("_Nm", "Nm"), ("_rad_s", "rad/s"), ("_g_s", "g/s"),
                 ("_N", "N"), ("_s", "s"))
FRACTIONS = {"alpha": "1", "beta": "1", "soc": "1"}


def column_unit(name: str) -> str:
    """The unit a time-series column's name carries (`v_kmh` -> km/h); '' for a state number."""
    if name in FRACTIONS:
        return FRACTIONS[name]
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return ""


def timeseries_mf4(path: Path, columns: tuple, rows: list, trace_mf4: Path | None, dbc: Path,
                   loop_started_wall: float | None = None, time_scale: float = 1.0) -> int:
    """The plant's time series (simulated time, group "plant") and, from an MF4 trace, every DBC
    signal decoded by asammdf with the DBC's units, one group per message; returns the number of
    channels written. With `loop_started_wall` (the `time.time()` at which the plant's loop began)
    the frames' wall times become simulated time too, (t - loop start) x `time_scale`, so both
    overlay in a viewer (the HCU wait before the loop is negative); else trace time from its first frame."""
    require()
    from asammdf import MDF, Signal

    table = np.asarray(rows, dtype=float)
    t = table[:, 0]
    signals = [Signal(samples=table[:, i], timestamps=t, name=name, unit=column_unit(name),
                      comment="isg-hil plant, simulated time")
               for i, name in enumerate(columns) if i > 0]
    mdf = MDF(version="4.10")
    mdf.append(signals, comment="plant")
    if trace_mf4 is not None:
        with MDF(trace_mf4) as raw:
            first_frame_wall = raw.header.start_time.timestamp()
            decoded = raw.extract_bus_logging({"CAN": [(str(dbc), 0)]})
        offset, scale = ((first_frame_wall - loop_started_wall, time_scale) if loop_started_wall is not None
                         else (0.0, 1.0))
        for index, group in enumerate(decoded.groups):
            found = [decoded.get(ch.name, group=index, index=i) for i, ch in enumerate(group.channels) if i > 0]
            for sig in found:
                sig.timestamps = (sig.timestamps + offset) * scale
            if found:
                mdf.append(found, comment=group.channel_group.acq_name or f"bus group {index}")
        decoded.close()
    count = sum(len(g.channels) - 1 for g in mdf.groups)
    mdf.save(Path(path), overwrite=True, compression=2)
    mdf.close()
    return count

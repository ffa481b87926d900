"""The harness's view of the bus decodes and checks every frame as cantools and a receiving ECU do.

The view files frames in batches and decodes them in bulk (`testing.busview`); the oracle here is
the frame-by-frame way: cantools' decode of each payload and a `MessageSupervisor` of each message
fed one frame at a time. The frames are a recorded bench's own (commands and status frames of
`tests/data/stepping_reference.npz`), with faults mixed in: bad CRCs, frozen counters, short and
long frames, foreign, diagnostic, remote and error frames.
"""

from pathlib import Path

import can
import numpy as np
import pytest

from isg_hil.bus.codec import BusContract
from isg_hil.bus.supervision import MessageSupervisor
from isg_hil.bus.wire import FLAG_ERROR, FLAG_REMOTE, RECORD
from isg_hil.testing.busview import BusView

CONTRACT = BusContract()
REFERENCE = Path(__file__).parent / "data" / "stepping_reference.npz"


def recorded_frames(n_each: int = 3000):
    """(time, ID, flags, data) of a recorded bench's frames, in time order, with faults mixed in."""
    ref = np.load(REFERENCE)
    frames = [(float(t), int(i), 0, bytes(d[:n])) for key in ("in", "sent")
              for t, i, d, n in list(zip(ref[f"{key}_t"], ref[f"{key}_id"], ref[f"{key}_data"], ref[f"{key}_len"]))[:n_each]]
    frames.sort(key=lambda f: f[0])
    rng = np.random.default_rng(7)
    faulty = []
    for k, (t, frame_id, flags, data) in enumerate(frames):
        faulty.append((t, frame_id, flags, data))
        roll = rng.random()
        if roll < 0.02:                                   # the same frame again: a frozen counter
            faulty.append((t, frame_id, flags, data))
        elif roll < 0.04:                                 # a corrupt CRC (the next frame's own)
            t2, i2, f2, d2 = frames[k + 1] if k + 1 < len(frames) else frames[k]
            frames[k + 1 if k + 1 < len(frames) else k] = (t2, i2, f2, bytes([d2[0] ^ 0x5A]) + d2[1:])
        elif roll < 0.05:
            faulty.append((t, frame_id, flags, data[:3]))                  # too short to decode
        elif roll < 0.055 and len(data) < 8:
            faulty.append((t, frame_id, flags, data + b"\0"))              # too long: decodable, not valid
        elif roll < 0.06:
            faulty.append((t, 0x555, 0, bytes(8)))                         # nobody's ID
        elif roll < 0.065:
            faulty.append((t, next(iter(CONTRACT.diagnostic_names)), 0, bytes(8)))   # UDS: the tester's
        elif roll < 0.07:
            faulty.append((t, frame_id, FLAG_REMOTE, bytes(len(data))))
        elif roll < 0.075:
            faulty.append((t, 0, FLAG_ERROR, bytes(8)))
    return faulty


def frame_by_frame(frames):
    """What the view must show, one frame at a time: per message [(t, valid, values or None)], the
    supervisors, and how many frames were no message's (diagnostic frames aside)."""
    codecs = {c.frame_id: c for c in CONTRACT.commands + CONTRACT.status}
    supervisors = {i: MessageSupervisor(c) for i, c in codecs.items()}
    seen = {c.name: [] for c in codecs.values()}
    unknown = 0
    for t, frame_id, flags, data in frames:
        codec = codecs.get(frame_id)
        if codec is None or flags & (FLAG_ERROR | FLAG_REMOTE):
            unknown += frame_id not in CONTRACT.diagnostic_names
            continue
        ok = supervisors[frame_id].frame(data)
        try:
            values = codec.message.decode(data, decode_choices=False)
        except Exception:
            values = None
        seen[codec.name].append((t, ok and values is not None, values))
    return seen, supervisors, unknown


def test_the_view_shows_each_frame_as_cantools_and_a_receiver_frame_by_frame_do():
    frames = recorded_frames()
    expected, supervisors, unknown = frame_by_frame(frames)
    view = BusView(None, CONTRACT)
    records = [RECORD.pack(t, i, f, len(d), d) for t, i, f, d in frames]
    cut = np.cumsum(np.random.default_rng(1).integers(1, 40, size=len(records)))
    batches = np.split(np.arange(len(records)), cut[cut < len(records)])
    for n, batch in enumerate(batches):
        view.file(b"".join(records[k] for k in batch), frames[batch[-1]][0])
        if n % 50 == 0:
            view.frames("HCU_McuCommand")                 # a query mid-way: decoded in several parts
    assert view.unknown_frames == unknown > 0
    for codec in CONTRACT.commands + CONTRACT.status:
        rows = expected[codec.name]
        assert rows, codec.name
        seen = view.frames(codec.name)
        assert seen["total"] == len(rows)
        assert np.array_equal(seen["times"], [t for t, _, _ in rows])
        assert np.array_equal(seen["valid"], [ok for _, ok, _ in rows])
        assert (~seen["valid"]).any() or codec.name not in ("HCU_McuCommand", "EMS_Status")
        table = view.table(codec.name)
        valid = [values for _, ok, values in rows if ok]
        for s in codec.message.signals:
            assert np.array_equal(table[s.name], [v[s.name] for v in valid]), (codec.name, s.name)
            t, values = view.series(s.name, valid_only=False)
            decodable = [(t, v[s.name]) for t, _, v in rows if v is not None]
            assert np.array_equal(t, [a for a, _ in decodable]) and np.array_equal(values, [b for _, b in decodable])
            last = decodable[-1][1]
            assert view.latest(s.name, valid_only=False) == last and type(view.latest(s.name, False)) is type(last)
        mine, theirs = view.supervision(codec.name), supervisors[codec.frame_id]
        for count in ("crc_errors", "counter_errors", "lost_frames", "length_errors", "range_errors", "last_counter"):
            assert getattr(mine, count) == getattr(theirs, count), (codec.name, count)


def test_frames_fed_one_by_one_are_filed_as_the_same_frames():
    """`on_message_received` (a caller's own frames) files what the bus would have carried."""
    codec = CONTRACT.by_name["EMS_Status"]
    payload = codec.encode(CONTRACT.status_defaults(), 3)
    view = BusView(None, CONTRACT)
    view.on_message_received(can.Message(timestamp=1.0, arbitration_id=codec.frame_id, data=payload))
    view.on_message_received(can.Message(timestamp=1.01, arbitration_id=codec.frame_id, is_remote_frame=True, dlc=8))
    seen = view.frames("EMS_Status")
    assert seen["total"] == 1 and seen["valid"].all() and view.unknown_frames == 1
    assert view.latest("EngineSpeed") == pytest.approx(codec.message.decode(payload)["EngineSpeed"])

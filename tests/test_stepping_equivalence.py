"""The event-driven plant shell behaves exactly as the per-step one did, bit for bit.

`tests/data/stepping_reference.npz` was recorded by the plant shell that woke every 1 ms plant step
(see `stepping_rig.py`): NEDC 0-70 s in a simulated world, our HCU's frames at their instants, HCU
frames lost, corrupt and out of range, and the injector's faults (drop, delay, disconnect, an opened
contactor, a flood, a bad CRC, an out-of-range signal). Fed the same HCU frames at the same simulated
instants, today's shell must send every frame at the same instant with the same bytes, and log the
same cycles, timeseries rows, final state and frame statistics.
"""

import json

import numpy as np
import pytest

import stepping_rig as rig


@pytest.fixture(scope="module")
def runs():
    reference = np.load(rig.REFERENCE)
    world = rig.replay_world(reference)
    plant, result = rig.run_in(world)
    return reference, rig.outputs(world, plant, result), plant


def test_every_frame_leaves_at_the_same_instant_with_the_same_bytes(runs):
    reference, now, _ = runs
    assert len(now["sent_id"]) == len(reference["sent_id"])
    for key in ("sent_id", "sent_len", "sent_data"):
        same = (now[key] == reference[key]).reshape(len(now[key]), -1).all(axis=1)
        assert same.all(), f"{key}: first difference at frame {np.argmin(same)}"
    assert now["sent_t"].tobytes() == reference["sent_t"].tobytes()


@pytest.mark.parametrize("key", ["log", "timeseries", "state"])
def test_the_plant_integrates_the_same_steps_bit_for_bit(runs, key):
    reference, now, _ = runs
    assert now[key].shape == reference[key].shape
    assert now[key].tobytes() == reference[key].tobytes(), f"{key} differs"


def test_the_frame_statistics_are_the_same(runs):
    reference, now, _ = runs
    assert json.loads(str(now["book"])) == json.loads(str(reference["book"]))


def test_the_reference_exercises_what_it_claims(runs):
    """Not vacuous: the run drove, went through safe states and saw the injected errors."""
    reference, _, plant = runs
    book = json.loads(str(reference["book"]))
    assert reference["log"][:, 0].max() * 3.6 > 30.0
    assert len(book["safe_state_events"]) >= 2 and book["timeouts"] > 0
    assert book["e2e"]["HCU_EmsCommand"]["crc"] == 1 and book["e2e"]["HCU_TcuCommand"]["range"] == 1
    assert {a.fault.kind for a in plant.injector.history} >= {"drop", "delay", "flood", "disconnect"}


def test_it_wakes_only_for_events(runs):
    """Fewer wakes than plant steps: no wake for a step without a frame, a cycle start or a fault."""
    _, _, plant = runs
    stats = plant.clock.stats()
    assert stats.events < 0.95 * stats.steps


def test_status_frames_leave_at_the_send_phases_of_the_dbc():
    """With the project's DBC, each status message's frames leave at its GenMsgStartDelayTime in
    the cycle (after the cycles of waiting for the HCU, which send each cycle's frames at its start,
    and outside the injector's delays), and the plant wakes about twice per cycle, not ten times."""
    from isg_hil.bus.codec import BusContract

    contract = BusContract(None)
    world = rig.replay_world(np.load(rig.REFERENCE))
    plant, _ = rig.run_in(world, contract)
    phases = {round(c.offset_s * 1000) for c in contract.status}
    assert len(phases) >= 2, "the DBC sends its status messages at one phase only"
    for codec in contract.status:
        t = np.array([at for at, frame_id, _ in world.sent if frame_id == codec.frame_id and at > 0.05 and not 7.9 < at < 9.1])
        phase_ms = np.round(t * 1000.0).astype(int) % 10           # the plant's 1 ms step grid
        assert t.size > 100 and (phase_ms == round(codec.offset_s * 1000)).all(), (
            f"{codec.name}: frames at {sorted(set(phase_ms))} ms into the cycle, DBC says {codec.offset_s * 1000:g}")
    stats = plant.clock.stats()
    assert stats.events < 0.35 * stats.steps


def test_a_send_phase_the_plant_cannot_keep_is_one_line(tmp_path):
    """GSL_Status (20 ms) at 10 ms into the cycle: inside its own cycle, but not inside the ECU's 10 ms."""
    from isg_hil.bus.codec import BusContract, ContractError, dbc_with_send_offsets, default_dbc
    from isg_hil.shell.common import ShellError

    contract = BusContract(None)
    late = tmp_path / "late.dbc"
    late.write_text(dbc_with_send_offsets(default_dbc().read_text(), {contract.by_name["GSL_Status"].frame_id: 10}))
    with pytest.raises(ShellError, match="GSL_Status: GenMsgStartDelayTime 10 ms is not a whole number of plant "
                                         "steps .* below the ECU cycle"):
        rig.build_plant(rig.World(), BusContract(late))
    outside = tmp_path / "outside.dbc"
    outside.write_text(dbc_with_send_offsets(default_dbc().read_text(), {contract.by_name["EMS_Status"].frame_id: 10}))
    with pytest.raises(ContractError, match="EMS_Status: GenMsgStartDelayTime 10 ms is not inside its cycle of 10 ms"):
        BusContract(outside)

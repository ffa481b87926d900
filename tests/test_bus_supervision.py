"""Receive supervision: a silent, frozen or corrupt sender is caught within 3 of its cycles."""

from isg_hil.bus.codec import BusContract
from isg_hil.bus.supervision import MessageSupervisor, Supervision
from isg_hil.bus.wire import FLAG_REMOTE, RECORD
from isg_hil.signals import HcuCommands

CONTRACT = BusContract()
CODEC = CONTRACT.by_name["HCU_McuCommand"]      # 10 ms
DT = 0.01


def frames(n, start=0):
    return [CODEC.encode(HcuCommands(isg_torque_request=5.0), start + i) for i in range(n)]


def test_not_valid_before_the_first_frame_and_valid_after_it():
    sup = MessageSupervisor(CODEC)
    assert not sup.tick(DT)
    assert sup.frame(frames(1)[0]) and sup.tick(DT)


def test_a_silent_sender_times_out_at_the_third_missed_cycle_and_recovers():
    sup = MessageSupervisor(CODEC)
    for payload in frames(5):
        sup.frame(payload)
        assert sup.tick(DT)
    assert sup.tick(DT) and sup.tick(DT)          # two missed cycles: still valid
    assert not sup.tick(DT)                        # the third: timed out
    assert sup.timeouts == 1
    assert not sup.tick(DT) and sup.timeouts == 1  # one event, not one per cycle
    sup.frame(frames(1, start=9)[0])               # a fresh frame (the counter jumped: frames lost)
    assert sup.tick(DT) and sup.lost_frames == 4      # counters 5..8 never came


def test_a_frozen_counter_is_not_fresh():
    sup = MessageSupervisor(CODEC)
    payload = frames(1)[0]
    assert sup.frame(payload) and sup.tick(DT)
    for _ in range(3):
        assert not sup.frame(payload)
        sup.tick(DT)
    assert sup.timed_out and sup.counter_errors == 3


def test_a_bad_crc_or_a_wrong_length_is_counted_and_ignored():
    sup = MessageSupervisor(CODEC)
    good = frames(2)
    assert sup.frame(good[0])
    bad = bytearray(good[1])
    bad[0] ^= 0xFF
    assert not sup.frame(bytes(bad)) and sup.crc_errors == 1
    assert not sup.frame(good[1][:5]) and sup.length_errors == 1
    assert sup.e2e_errors == 2


def test_the_timeout_is_counted_in_the_message_cycles_not_the_receiver_cycles():
    slow = MessageSupervisor(CONTRACT.by_name["BMS_Limits"])       # 100 ms message, 10 ms receiver
    slow.frame(CONTRACT.by_name["BMS_Limits"].encode(CONTRACT.status_defaults(), 1))
    results = [slow.tick(DT) for _ in range(31)]
    assert all(results[:30]) and not results[30]     # the frame's cycle, then 300 ms = 3 of its cycles


def _record(frame_id, payload, flags=0):
    return RECORD.pack(0.0, frame_id, flags, len(payload), payload)


def test_one_batch_of_records_checks_each_frame_and_decodes_only_the_fresh_plausible_ones():
    from isg_hil.signals import VehicleStatus

    sup = Supervision(CONTRACT.status)
    ems, mcu = CONTRACT.by_name["EMS_Status"], CONTRACT.by_name["MCU_Status"]
    m_ems, m_mcu = CONTRACT.status.index(ems), CONTRACT.status.index(mcu)
    first = ems.encode(VehicleStatus(engine_speed=100.0), 0)
    later = ems.encode(VehicleStatus(engine_speed=200.0), 2)        # counter 1 was lost
    corrupt = bytearray(ems.encode(VehicleStatus(engine_speed=300.0), 3))
    corrupt[0] ^= 0x01
    # an MCU frame whose CRC and counter are right but whose ISG speed lies outside the DBC range
    speed = mcu.message.get_signal_by_name("IsgSpeed")
    raw = bytearray(mcu.encode(VehicleStatus(isg_speed=50.0), 0))
    bits = int.from_bytes(raw, "little") | (((1 << speed.length) - 1) << speed.start)
    raw = bytearray(bits.to_bytes(8, "little"))
    raw[0] = mcu.crc(bytes(raw))
    assert not speed.minimum <= mcu.message.decode(bytes(raw), decode_choices=False)["IsgSpeed"] <= speed.maximum
    records = b"".join([
        _record(ems.frame_id, first),
        _record(0x7FF, bytes(8)),                                   # not a supervised message
        _record(ems.frame_id, bytes(8), FLAG_REMOTE),               # a remote frame of a supervised ID
        _record(ems.frame_id, first),                               # the same counter again
        _record(ems.frame_id, later),
        _record(ems.frame_id, bytes(corrupt)),
        _record(ems.frame_id, later[:6]),
        _record(mcu.frame_id, bytes(raw)),
    ])
    assert sup.receive(records).tolist() == [1, 2]
    e, m = sup.supervisors[m_ems], sup.supervisors[m_mcu]
    assert (e.counter_errors, e.lost_frames, e.crc_errors, e.length_errors, e.range_errors) == (1, 1, 1, 1, 0)
    assert (m.e2e_errors, m.range_errors) == (0, 1)
    expected = VehicleStatus()
    ems.decode_into(later, expected)
    assert sup.table.reader(["engine_speed", "isg_speed"])(sup.values) == [expected.engine_speed, CONTRACT.status_defaults().isg_speed]
    valid = sup.tick(DT)
    assert valid[m_ems] and not valid[m_mcu]                        # the implausible frame is not used

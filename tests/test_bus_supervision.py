"""Receive supervision: a silent, frozen or corrupt sender is caught within 3 of its cycles."""

from isg_hil.bus.codec import BusContract
from isg_hil.bus.supervision import MessageSupervisor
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

"""The embedded bus: lossless, ordered, broadcast to every other client, loopback only."""

import socket
import sys
import time

import can
import pytest

from isg_hil.bus.embedded import start_embedded_bus

BURST = 20_000


@pytest.fixture(scope="module")
def embedded():
    with start_embedded_bus(0) as bus:
        yield bus


def drain(bus, n, timeout_s=20.0):
    got, deadline = [], time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        msg = bus.recv(0.5)
        if msg is not None:
            got.append(msg)
    return got


def test_a_burst_reaches_every_other_client_complete_and_in_order(embedded):
    sender, a, b = (can.Bus(**embedded.config) for _ in range(3))
    try:
        time.sleep(0.2)
        started = time.perf_counter()
        for i in range(BURST):
            sender.send(can.Message(arbitration_id=0x100 + i % 0x600, data=i.to_bytes(4, "little") + b"\x5a" * (i % 5),
                                    is_extended_id=False))
        for receiver in (a, b):
            got = drain(receiver, BURST)
            assert len(got) == BURST
            assert [int.from_bytes(m.data[:4], "little") for m in got] == list(range(BURST))
            assert all(m.dlc == 4 + i % 5 and m.arbitration_id == 0x100 + i % 0x600 for i, m in enumerate(got))
        rate = BURST / (time.perf_counter() - started)
        print(f"embedded bus: {BURST} frames to 2 receivers, {rate:,.0f} frames/s")
        assert sender.recv(0.2) is None                       # a node does not receive its own frames
    finally:
        for bus in (sender, a, b):
            bus.shutdown()


def test_a_batch_arrives_as_the_same_frames_sent_one_by_one(embedded):
    a, b = can.Bus(**embedded.config), can.Bus(**embedded.config)
    try:
        time.sleep(0.1)
        frames = [can.Message(arbitration_id=0x0C0 + i, data=bytes([i] * (i % 9)), is_extended_id=False)
                  for i in range(12)]
        a.send(frames[0])
        a.send_batch(frames[1:11])
        a.send(frames[11])
        got = drain(b, 12)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in frames]
        assert b.recv(0.1) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_a_filtered_client_receives_only_its_ids(embedded):
    a = can.Bus(**embedded.config)
    b = can.Bus(**embedded.config, can_filters=[{"can_id": 0x7EA, "can_mask": 0x7FF, "extended": False}])
    try:
        time.sleep(0.1)
        a.send_batch([can.Message(arbitration_id=i, data=b"\x01", is_extended_id=False) for i in (0x100, 0x7EA, 0x7EB)]
                     + [can.Message(arbitration_id=0x7EA, data=b"\x02", is_extended_id=True)])
        a.send(can.Message(arbitration_id=0x7EA, data=b"\x03", is_extended_id=False))
        got = drain(b, 2)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x7EA, b"\x01"), (0x7EA, b"\x03")]
        assert b.recv(0.1) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_flags_and_extended_ids_survive(embedded):
    a, b = can.Bus(**embedded.config), can.Bus(**embedded.config)
    try:
        time.sleep(0.1)
        a.send(can.Message(arbitration_id=0x1ABCDE01, data=b"\x01\x02", is_extended_id=True))
        a.send(can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=3, is_extended_id=False))
        ext, rtr = drain(b, 2)
        assert ext.is_extended_id and ext.arbitration_id == 0x1ABCDE01 and bytes(ext.data) == b"\x01\x02"
        assert rtr.is_remote_frame and rtr.dlc == 3 and rtr.arbitration_id == 0x123
    finally:
        a.shutdown()
        b.shutdown()


def test_a_client_leaving_does_not_disturb_the_others(embedded):
    a, b, c = (can.Bus(**embedded.config) for _ in range(3))
    try:
        time.sleep(0.1)
        c.shutdown()
        a.send(can.Message(arbitration_id=0x200, data=b"\xff", is_extended_id=False))
        assert [m.arbitration_id for m in drain(b, 1)] == [0x200]
    finally:
        a.shutdown()
        b.shutdown()


def test_classic_can_only():
    from isg_hil.bus.relay_client import RelayBus

    with start_embedded_bus(0) as server:
        bus = RelayBus(server.config["channel"])
        try:
            with pytest.raises(can.CanOperationError, match="classic CAN"):
                bus.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))
        finally:
            bus.shutdown()


def _until_heard(sender, receivers, timeout_s=10.0):
    """Send a marker (ID 0x0CF) until every receiver has one: all of them are on the relay. The
    receivers' buffers are then emptied, so what follows is all they get."""
    deadline, heard = time.monotonic() + timeout_s, set()
    while len(heard) < len(receivers) and time.monotonic() < deadline:
        sender.send(can.Message(arbitration_id=0x0CF, data=b"", is_extended_id=False))
        for i, bus in enumerate(receivers):
            if bus.recv(0.05) is not None:
                heard.add(i)
    assert len(heard) == len(receivers), "a client never joined the relay"
    for bus in receivers:
        while bus.recv(0.05) is not None:
            pass


def test_drain_and_send_payloads_carry_what_recv_and_send_batch_do(embedded):
    """The raw path of the embedded bus (the HCU's cycle: every frame at once, its commands in one
    write) gives the same frames, in the same order, as the python-can path."""
    from isg_hil.shell.common import drain as drain_all
    from isg_hil.bus.wire import message_of

    a, b, c = (can.Bus(**embedded.config) for _ in range(3))
    filtered = can.Bus(**embedded.config, can_filters=[{"can_id": 0x0C0, "can_mask": 0x7F0, "extended": False}])
    try:
        _until_heard(a, [b, c, filtered])
        sent = [can.Message(arbitration_id=0x0C1, data=b"\x01\x02", is_extended_id=False),
                can.Message(arbitration_id=0x18DAF110, data=bytes(range(8)), is_extended_id=True),
                can.Message(arbitration_id=0x0C2, is_remote_frame=True, dlc=4, is_extended_id=False),
                can.Message(arbitration_id=0x0D0, data=b"", is_extended_id=False)]
        for msg in sent:
            a.send(msg)
        payloads = [(0x0C3, bytes([3] * 8)), (0x100, b"\x0a")]
        a.send_payloads(payloads)
        expected = [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data) if not m.is_remote_frame else b"")
                    for m in sent] + [(i, False, False, d) for i, d in payloads]
        by_recv = [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data) if not m.is_remote_frame else b"")
                   for m in drain(c, len(expected))]
        assert by_recv == expected
        got, deadline = [], time.monotonic() + 10.0
        while len(got) < len(expected) and time.monotonic() < deadline:
            got += drain_all(b)
        as_messages = [message_of(*f) for f in got]
        assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data) if not m.is_remote_frame else b"")
                for m in as_messages] == expected
        assert as_messages[2].is_remote_frame and as_messages[2].dlc == 4
        assert drain_all(b) == []
        only, deadline = [], time.monotonic() + 10.0
        while len(only) < 3 and time.monotonic() < deadline:
            only += drain_all(filtered)
        assert [frame_id for _, frame_id, _, _ in only] == [0x0C1, 0x0C2, 0x0C3]    # its filter, as recv applies it
        assert filtered.recv(0.2) is None
    finally:
        for bus in (a, b, c, filtered):
            bus.shutdown()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="abstract Unix sockets are Linux's")
def test_clients_join_through_the_local_socket_and_meet_tcp_clients_on_one_bus(embedded, monkeypatch):
    from isg_hil.bus import relay_client

    local = can.Bus(**embedded.config)
    monkeypatch.setattr(relay_client, "_connect_local", lambda port, timeout: None)   # as where there is none
    tcp = can.Bus(**embedded.config)
    try:
        assert local.sock.family == socket.AF_UNIX and tcp.sock.family == socket.AF_INET
        time.sleep(0.1)
        local.send(can.Message(arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False))
        tcp.send(can.Message(arbitration_id=0x102, data=b"\x03", is_extended_id=False))
        assert [(m.arbitration_id, bytes(m.data)) for m in drain(tcp, 1)] == [(0x101, b"\x01\x02")]
        assert [(m.arbitration_id, bytes(m.data)) for m in drain(local, 1)] == [(0x102, b"\x03")]
    finally:
        local.shutdown()
        tcp.shutdown()

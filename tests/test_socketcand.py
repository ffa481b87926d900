"""socketcand on the embedded bus: the protocol as socketcand speaks it, and python-can's own client
(`interface="socketcand"`) on the same bus as native clients, both ways, in order, without loss."""

import logging
import socket
import time

import can
import pytest

from isg_hil.bus import socketcand
from isg_hil.bus.embedded import start_embedded_bus
from isg_hil.bus.wire import FLAG_EXTENDED, FLAG_REMOTE, RECORD

from test_embedded_bus import drain

BURST = 5_000


@pytest.fixture(scope="module")
def embedded():
    with start_embedded_bus(0) as bus:
        yield bus


@pytest.fixture(autouse=True)
def quiet_socketcand_client():
    # python-can's client logs a warning whenever a frame straddles two TCP reads
    logger = logging.getLogger("can.interfaces.socketcand.socketcand")
    level = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(level)


def client(server) -> can.BusABC:
    return can.Bus(interface="socketcand", channel="vcan0", host="127.0.0.1", port=server.socketcand_port, tcp_tune=True)


def test_the_handshake_and_the_errors_are_socketcand_s():
    s = socketcand.Session("vcan0")
    assert s.feed(b"< rawmode >") == (socketcand.UNKNOWN, b"")          # nothing before `open`
    assert s.feed(b"< open vcan0 >") == (b"< ok >", b"")
    assert s.feed(b"< echo >< rawmode >") == (b"< echo >< ok >", b"")
    assert s.receives_frames
    assert s.feed(b"< subscribe 0 0 123 >") == (socketcand.UNKNOWN, b"")  # the broadcast manager is not served
    assert s.feed(b"< bcmmode >") == (b"< ok >", b"") and not s.receives_frames
    other = socketcand.Session("vcan0")
    assert other.feed(b"< open can1 >") == (b"< error could not open bus >", b"")
    assert other.state == socketcand.CLOSED


def test_send_commands_are_parsed_in_pieces_and_malformed_ones_dropped():
    s = socketcand.Session()
    s.feed(b"< open vcan0 >< rawmode >")
    replies, records = s.feed(b"< send 123 3 1 a ff >< send 18FF00")
    assert replies == b""
    stamp, frame_id, flags, dlc, data = RECORD.unpack(records)
    assert (frame_id, flags, dlc, data[:dlc]) == (0x123, 0, 3, b"\x01\x0a\xff")
    replies, records = s.feed(b"01 2 1 2 >< send 123 2 1 >< send 800 0 >< send 12 9 1 2 3 4 5 6 7 8 9 >")
    frame_id, flags, dlc = RECORD.unpack(records)[1:4]
    assert (frame_id, flags, dlc) == (0x18FF0001, FLAG_EXTENDED, 2)
    assert s.malformed == 3          # DLC and bytes disagree; 0x800 is no standard ID; DLC 9


def test_frames_are_written_as_socketcand_writes_them():
    block = (RECORD.pack(1.5, 0x12, 0, 2, b"\xab\x01".ljust(8, b"\0"))
             + RECORD.pack(2.25, 0x1ABCDE01, FLAG_EXTENDED, 0, bytes(8))
             + RECORD.pack(3.0, 0x7FF, FLAG_REMOTE, 1, bytes(8)))
    assert socketcand.frame_text(block) == b"< frame 012 1.500000 AB01 >< frame 1ABCDE01 2.250000  >"


def test_python_can_s_client_and_a_native_client_see_each_other_in_order(embedded):
    native, other = can.Bus(**embedded.config), client(embedded)
    theirs = client(embedded)
    try:
        time.sleep(2 * embedded_hold())
        for i in range(BURST):
            native.send(can.Message(arbitration_id=0x100 + i % 0x600, data=i.to_bytes(4, "little") + b"\x5a" * (i % 5),
                                    is_extended_id=False))
        for receiver in (other, theirs):
            got = drain(receiver, BURST)
            assert [int.from_bytes(m.data[:4], "little") for m in got] == list(range(BURST))
            assert all(m.dlc == 4 + i % 5 and m.arbitration_id == 0x100 + i % 0x600 for i, m in enumerate(got))
        for i in range(BURST):
            other.send(can.Message(arbitration_id=0x1ABC0000 + i % 7, data=i.to_bytes(2, "little"), is_extended_id=True))
        for receiver in (native, theirs):
            got = drain(receiver, BURST)
            assert [int.from_bytes(m.data[:2], "little") for m in got] == list(range(BURST))
            assert all(m.is_extended_id and m.arbitration_id == 0x1ABC0000 + i % 7 for i, m in enumerate(got))
        assert other.recv(0.2) is None                        # a node does not receive its own frames
    finally:
        for bus in (native, other, theirs):
            bus.shutdown()


def test_frames_sent_while_a_client_joins_are_held_for_it_not_lost(embedded):
    native = can.Bus(**embedded.config)
    try:
        time.sleep(0.1)
        raw = socket.create_connection(("127.0.0.1", embedded.socketcand_port))
        assert raw.recv(64) == b"< hi >"
        raw.sendall(b"< open vcan0 >")
        assert raw.recv(64) == b"< ok >"
        raw.sendall(b"< rawmode >")
        time.sleep(0.02)                                       # on the bus, inside the hold
        native.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
        assert raw.recv(64) == b"< ok >"                       # alone in its read, as python-can needs
        raw.settimeout(2.0)
        assert raw.recv(64).startswith(b"< frame 321 ")
        raw.close()
    finally:
        native.shutdown()


def test_another_bus_name_is_refused_as_socketcand_refuses_it(embedded):
    with pytest.raises(can.CanError, match="could not open bus"):
        can.Bus(interface="socketcand", channel="can1", host="127.0.0.1", port=embedded.socketcand_port)


def embedded_hold() -> float:
    from isg_hil.bus.relay import RelayServer

    return RelayServer.JOIN_HOLD_S


def test_the_stub_in_docs_socketcand_md_joins_with_python_can_alone(embedded, tmp_path):
    import re
    import subprocess
    import sys
    import sysconfig
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    stub = re.search(r"```python\n(.*?)```", (root / "docs" / "socketcand.md").read_text(), flags=re.S).group(1)
    assert len(stub.strip().splitlines()) == 5
    (tmp_path / "stub.py").write_text(stub)
    isolated = root / "tests" / "hcus" / "isolated.py"
    env = {"PATH": "/usr/bin:/bin", **embedded.environment("socketcand")}
    proc = subprocess.Popen([sys.executable, "-I", "-S", str(isolated), sysconfig.get_paths()["purelib"],
                             str(tmp_path / "stub.py")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    native = can.Bus(**embedded.config)
    try:
        line = ""
        deadline = time.monotonic() + 30.0
        import select

        while not line and time.monotonic() < deadline:
            native.send(can.Message(arbitration_id=0x0C0, data=bytes([0, 0, 0x80, 0x0C, 0, 0, 0, 0]),
                                    is_extended_id=False))          # 0x0C80 x 0.25 = 800 rpm
            if select.select([proc.stdout], [], [], 0.2)[0]:
                line = proc.stdout.readline().strip()
        assert line == "engine 800.0 rpm", (line, proc.stderr.read() if proc.poll() is not None else "")
    finally:
        proc.kill()
        proc.wait()
        native.shutdown()

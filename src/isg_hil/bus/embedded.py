"""The embedded bus: a lossless, loopback-only, cross-process python-can bus for machines
without SocketCAN.

It is the relay of `isg_hil.bus.relay` in a process of its own, bound to 127.0.0.1 only. A client
opens it with `can.Bus(interface="embedded", channel="127.0.0.1:PORT")` (a python-can interface
this package registers) exactly as it would open vcan0, so the HCU process needs nothing special:
`CAN_INTERFACE`/`CAN_CHANNEL` in its environment do.

It replaced python-can-remote's websocket server, which relayed every frame through Python-level
websocket (un)masking and cost more CPU than the plant itself (measured: 50 % of a core at time
scale 3); docs/bus.md has the figures of both.

It also serves socketcand's raw mode (`isg_hil.bus.socketcand`) on a port of its own, so a client
with only python-can (`interface="socketcand"`) or any socketcand client (a firmware HCU built for
the host) joins the same bus:

    python -m isg_hil.bus.embedded [--port N] [--socketcand-port N]   # serve until SIGINT/SIGTERM
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from isg_hil.errors import UserError
from isg_hil.processes import end

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 54701
DEFAULT_SOCKETCAND_PORT = 29536      # socketcand's own default port, 29536
READY_PREFIX = "embedded bus ready: "
SOCKETCAND_MARK = " socketcand "
HCU_VIA = ("embedded", "socketcand")    # the python-can interfaces by which a child HCU joins the embedded bus


class EmbeddedBusError(RuntimeError, UserError):
    """The embedded bus server did not start (one-line message)."""


def embedded_port() -> int:
    """The port of the embedded bus that `isg-hil plant` and `isg-hil hcu` meet on by default."""
    return int(os.environ.get("ISG_HIL_EMBEDDED_PORT", DEFAULT_PORT))


def port_is_free(port: int) -> bool:
    """True when nothing listens on 127.0.0.1:`port` and it can be bound (checked by binding it)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return False
    return True


def socketcand_port_default(port: int) -> int:
    """The socketcand port beside embedded port `port`: socketcand's own 29536 next to the
    well-known embedded port, any free port next to a free one (0)."""
    return int(os.environ.get("ISG_HIL_SOCKETCAND_PORT", DEFAULT_SOCKETCAND_PORT)) if port else 0


def channel_url(port: int) -> str:
    return f"{LOOPBACK}:{port}"


@dataclass
class EmbeddedBus:
    """A running embedded bus server process."""

    process: subprocess.Popen
    port: int
    socketcand_port: int | None = None

    @property
    def config(self) -> dict:
        return {"interface": "embedded", "channel": channel_url(self.port)}

    def environment(self, via: str = "embedded") -> dict:
        """What a child process needs to join this bus through python-can's own configuration
        (`CAN_INTERFACE`, `CAN_CHANNEL`, `CAN_CONFIG`): by this package's interface (`embedded`),
        or by python-can's socketcand client (`socketcand`), with the endpoint also in
        `ISG_HIL_SOCKETCAND` (HOST:PORT) for clients that are not python-can."""
        if via == "embedded":
            return {"CAN_INTERFACE": "embedded", "CAN_CHANNEL": channel_url(self.port)}
        if via != "socketcand" or self.socketcand_port is None:
            raise EmbeddedBusError(f"the embedded bus on {channel_url(self.port)} has no {via} endpoint")
        from isg_hil.bus.socketcand import DEFAULT_BUS_NAME

        return {"CAN_INTERFACE": "socketcand", "CAN_CHANNEL": DEFAULT_BUS_NAME,
                # tcp_tune: python-can's client then sets TCP_NODELAY and TCP_QUICKACK; without them
                # Nagle's algorithm can hold a command frame until the relay's delayed ACK (40 ms)
                "CAN_CONFIG": json.dumps({"host": LOOPBACK, "port": self.socketcand_port, "tcp_tune": True}),
                "ISG_HIL_SOCKETCAND": channel_url(self.socketcand_port)}

    def stop(self) -> None:
        end(self.process)

    def __enter__(self) -> "EmbeddedBus":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_embedded_bus(port: int = 0, timeout_s: float = 20.0, socketcand_port: int | None = None) -> EmbeddedBus:
    """Start the server (port 0: any free port; socketcand beside it, `socketcand_port_default`)
    and wait until it accepts clients."""
    from isg_hil.processes import child_setup

    socketcand_port = socketcand_port_default(port) if socketcand_port is None else socketcand_port
    process = subprocess.Popen([sys.executable, "-m", "isg_hil.bus.embedded", "--port", str(port),
                                "--socketcand-port", str(socketcand_port)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, preexec_fn=child_setup())
    deadline = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.startswith(READY_PREFIX):
            native, _, other = line[len(READY_PREFIX):].strip().partition(SOCKETCAND_MARK.strip())
            return EmbeddedBus(process, int(native.strip().rsplit(":", 1)[1]),
                               int(other.strip().rsplit(":", 1)[1]) if other else None)
        if not line and process.poll() is not None:
            break
    process.kill()
    err = (process.stderr.read() or "").strip().splitlines()
    reason = err[-1] if err else "no ready line"
    raise EmbeddedBusError(f"the embedded bus did not start on {LOOPBACK}:{port}: {reason}")


def serve(port: int, socketcand_port: int | None = None) -> int:
    from isg_hil.bus.relay import RelayServer
    from isg_hil.realtime.loop import try_realtime_priority

    # the same priority as the plant and the HCU: one above them was measured worse at 10x (it
    # preempts them for every frame: 0-256 timeouts in NEDC 0-300 s against 0 in three runs)
    try_realtime_priority()

    try:
        server = RelayServer(port, socketcand_port)
    except OSError as exc:
        which = f"{port}" + (f" or {socketcand_port} (socketcand)" if socketcand_port else "")
        print(f"embedded bus: cannot listen on {LOOPBACK}:{which}: {exc.strerror}", file=sys.stderr)
        return 2

    def stop(signum, frame):
        server.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGHUP, stop)
    endpoint = "" if server.socketcand_port is None else f"{SOCKETCAND_MARK}{channel_url(server.socketcand_port)}"
    print(f"{READY_PREFIX}{channel_url(server.port)}{endpoint}", flush=True)
    try:
        server.serve_forever()
    finally:
        server.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m isg_hil.bus.embedded", description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=embedded_port())
    p.add_argument("--socketcand-port", type=int, default=None,
                   help="serve socketcand's raw mode on this port too (0: any free port; default: none)")
    args = p.parse_args(argv)
    return serve(args.port, args.socketcand_port)


if __name__ == "__main__":
    sys.exit(main())

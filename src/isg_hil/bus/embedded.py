"""The embedded bus: a lossless, loopback-only, cross-process python-can bus for machines
without SocketCAN.

It is the relay of `isg_hil.bus.relay` in a process of its own, bound to 127.0.0.1 only. A client
opens it with `can.Bus(interface="embedded", channel="127.0.0.1:PORT")` (a python-can interface
this package registers) exactly as it would open vcan0, so the HCU process needs nothing special:
`CAN_INTERFACE`/`CAN_CHANNEL` in its environment do.

It replaced python-can-remote's websocket server, which relayed every frame through Python-level
websocket (un)masking and cost more CPU than the plant itself (measured: 50 % of a core at time
scale 3); see the README for the figures of both.

    python -m isg_hil.bus.embedded [--port N]     # serve until SIGINT/SIGTERM; prints the channel
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from isg_hil.processes import end

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 54701
READY_PREFIX = "embedded bus ready: "


class EmbeddedBusError(RuntimeError):
    """The embedded bus server did not start (one-line message)."""


def embedded_port() -> int:
    """The port of the embedded bus that `isg-hil plant` and `isg-hil hcu` meet on by default."""
    return int(os.environ.get("ISG_HIL_EMBEDDED_PORT", DEFAULT_PORT))


def channel_url(port: int) -> str:
    return f"{LOOPBACK}:{port}"


@dataclass
class EmbeddedBus:
    """A running embedded bus server process."""

    process: subprocess.Popen
    port: int

    @property
    def config(self) -> dict:
        return {"interface": "embedded", "channel": channel_url(self.port)}

    def environment(self) -> dict:
        """What a child process needs to join this bus through python-can's own configuration."""
        return {"CAN_INTERFACE": "embedded", "CAN_CHANNEL": channel_url(self.port)}

    def stop(self) -> None:
        end(self.process)

    def __enter__(self) -> "EmbeddedBus":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_embedded_bus(port: int = 0, timeout_s: float = 20.0) -> EmbeddedBus:
    from isg_hil.processes import child_setup

    """Start the server (port 0: any free port) and wait until it accepts clients."""
    process = subprocess.Popen([sys.executable, "-m", "isg_hil.bus.embedded", "--port", str(port)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, preexec_fn=child_setup())
    deadline = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.startswith(READY_PREFIX):
            return EmbeddedBus(process, int(line[len(READY_PREFIX):].strip().rsplit(":", 1)[1]))
        if not line and process.poll() is not None:
            break
    process.kill()
    err = (process.stderr.read() or "").strip().splitlines()
    reason = err[-1] if err else "no ready line"
    raise EmbeddedBusError(f"the embedded bus did not start on {LOOPBACK}:{port}: {reason}")


def serve(port: int) -> int:
    from isg_hil.bus.relay import RelayServer
    from isg_hil.realtime.loop import try_realtime_priority

    # the same priority as the plant and the HCU: one above them was measured worse at 10x (it
    # preempts them for every frame: 0-256 timeouts in NEDC 0-300 s against 0 in three runs)
    try_realtime_priority()

    try:
        server = RelayServer(port)
    except OSError as exc:
        print(f"embedded bus: cannot listen on {LOOPBACK}:{port}: {exc.strerror}", file=sys.stderr)
        return 2

    def stop(signum, frame):
        server.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGHUP, stop)
    print(f"{READY_PREFIX}{channel_url(server.port)}", flush=True)
    try:
        server.serve_forever()
    finally:
        server.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m isg_hil.bus.embedded", description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=embedded_port())
    return serve(p.parse_args(argv).port)


if __name__ == "__main__":
    sys.exit(main())

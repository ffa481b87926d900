"""The embedded bus: a lossless, loopback-only, cross-process python-can bus for machines
without SocketCAN.

It is python-can-remote's server in a process of its own, bound to 127.0.0.1 only, over a
python-can `virtual` channel that every client connection joins. A client opens it with
`can.Bus(interface="remote", channel="ws://127.0.0.1:PORT/")` exactly as it would open vcan0, so
the HCU process needs nothing special (`CAN_INTERFACE`/`CAN_CHANNEL` in its environment do).
The server pins the interface and the channel itself: it merges a client's bus request with its
own configuration, and without the pin a client could ask it to open any interface.

    python -m isg_hil.bus.embedded [--port N]     # serve until SIGINT/SIGTERM; prints the channel
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 54701        # python-can-remote's default port
VIRTUAL_CHANNEL = "isg-hil"
READY_PREFIX = "embedded bus ready: "


class EmbeddedBusError(RuntimeError):
    """The embedded bus server did not start (one-line message)."""


def embedded_port() -> int:
    """The port of the embedded bus that `isg-hil plant` and `isg-hil hcu` meet on by default."""
    return int(os.environ.get("ISG_HIL_EMBEDDED_PORT", DEFAULT_PORT))


def channel_url(port: int) -> str:
    return f"ws://{LOOPBACK}:{port}/"


@dataclass
class EmbeddedBus:
    """A running embedded bus server process."""

    process: subprocess.Popen
    port: int

    @property
    def config(self) -> dict:
        return {"interface": "remote", "channel": channel_url(self.port)}

    def environment(self) -> dict:
        """What a child process needs to join this bus through python-can's own configuration."""
        return {"CAN_INTERFACE": "remote", "CAN_CHANNEL": channel_url(self.port)}

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> "EmbeddedBus":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_embedded_bus(port: int = 0, timeout_s: float = 20.0) -> EmbeddedBus:
    """Start the server (port 0: any free port) and wait until it accepts clients."""
    process = subprocess.Popen([sys.executable, "-m", "isg_hil.bus.embedded", "--port", str(port)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    deadline = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.startswith(READY_PREFIX):
            return EmbeddedBus(process, int(line[len(READY_PREFIX):].strip().rsplit(":", 1)[1].strip("/")))
        if not line and process.poll() is not None:
            break
    process.kill()
    err = (process.stderr.read() or "").strip().splitlines()
    reason = err[-1] if err else "no ready line"
    raise EmbeddedBusError(f"the embedded bus did not start on {LOOPBACK}:{port}: {reason}")


def serve(port: int) -> int:
    import can
    from can_remote.server import RemoteServer

    logging.basicConfig(level=logging.WARNING, format="embedded bus: %(message)s")
    can.set_logging_level("warning")
    try:
        server = RemoteServer(LOOPBACK, port, interface="virtual", channel=VIRTUAL_CHANNEL,
                              receive_own_messages=False)
    except OSError as exc:
        print(f"embedded bus: cannot listen on {LOOPBACK}:{port}: {exc.strerror}", file=sys.stderr)
        return 2

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    print(f"{READY_PREFIX}{channel_url(server.server_port)}", flush=True)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m isg_hil.bus.embedded", description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, default=embedded_port())
    return serve(p.parse_args(argv).port)


if __name__ == "__main__":
    sys.exit(main())

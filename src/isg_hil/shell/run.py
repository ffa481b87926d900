"""Start what a bench run needs (the bus, the HCU process), run the plant, stop everything.

`isg-hil run` is the plant process and the parent of the HCU process: ours by default
(`python -m isg_hil.cli hcu ...`), or any command given by `--hcu-cmd`, which finds the bus in
python-can's own environment variables (`CAN_INTERFACE`, `CAN_CHANNEL`, `CAN_CONFIG`) and the time
scale in `ISG_HIL_TIME_SCALE`. Without vcan0 the embedded bus is started first and stopped last;
a child joins it by this package's `embedded` interface or, with `hcu_via="socketcand"`, by
python-can's socketcand client, for an HCU that does not have isg-hil (docs/socketcand.md).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from isg_hil.bus.embedded import HCU_VIA, EmbeddedBusError, channel_url, embedded_port, start_embedded_bus
from isg_hil.bus.selection import describe, needs_embedded_server, open_bus, select_bus
from isg_hil.processes import child_setup, end
from isg_hil.realtime.schedclass import SchedulingClass, SchedulingClassError
from isg_hil.shell.common import ShellError


@dataclass
class BusHandle:
    config: dict            # what `can.Bus(**config)` opens
    environment: dict       # what a child process needs to join the same bus
    relay_pid: int | None = None   # the embedded bus server's process, if we started it
    socketcand: str | None = None  # its socketcand endpoint (HOST:PORT), if it serves one

    def where(self) -> str:
        """The bus as a user joins it, for the start-up line."""
        extra = f" (socketcand {self.socketcand}, bus vcan0)" if self.socketcand else ""
        return f"{describe(self.config)}{extra}"




def bring_up_bus(stack: ExitStack, interface: str | None, channel: str | None, port: int,
                 hcu_via: str = "embedded") -> BusHandle:
    """Select the bus; start the embedded bus (stopped when `stack` closes) if that is the choice.
    `hcu_via`: the python-can interface the child HCU's environment names (`HCU_VIA`)."""
    config = select_bus(interface, channel)
    if needs_embedded_server(config):
        try:
            embedded = stack.enter_context(start_embedded_bus(port))
        except EmbeddedBusError as exc:
            hint = " (is another plant running? pass --interface/--channel)" if port else ""
            raise ShellError(f"{exc}{hint}") from None
        endpoint = channel_url(embedded.socketcand_port) if embedded.socketcand_port else None
        return BusHandle(embedded.config, embedded.environment(hcu_via), embedded.process.pid, endpoint)
    if hcu_via != "embedded":
        raise ShellError(f"--hcu-via {hcu_via} joins the embedded bus, but this run is on {describe(config)}: "
                         "there an HCU opens that bus itself")
    env = {"CAN_INTERFACE": config["interface"]}
    if config.get("channel") is not None:
        env["CAN_CHANNEL"] = str(config["channel"])
    return BusHandle(config, env)


def join_bus(interface: str | None, channel: str | None):
    """The HCU side: the selected bus, or the embedded bus a plant already started."""
    config = select_bus(interface, channel)
    if needs_embedded_server(config):
        port = embedded_port()
        config = {"interface": "embedded", "channel": channel_url(port)}
        try:
            return open_bus(config), config
        except Exception:
            raise ShellError(f"no embedded bus on 127.0.0.1:{port} and no vcan0: start `isg-hil plant` "
                             "first, or pass --interface/--channel") from None
    return open_bus(config), config


READY_BANNER = "hcu: on "     # what our HCU (`isg-hil hcu`) prints once it is on the bus and about to run


class HcuProcess:
    """The HCU under test as a child process, its stderr kept in a log file."""

    def __init__(self, command: list[str], environment: dict, log_path: Path,
                 scheduling: SchedulingClass = SchedulingClass()):
        self.command = command
        self.log_path = log_path
        self.scheduling = scheduling
        try:
            scheduling.check_permitted()
        except SchedulingClassError as exc:
            raise ShellError(str(exc)) from None
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self.log = log_path.open("w")
        setup = child_setup()

        def in_child() -> None:
            if setup is not None:
                setup()
            scheduling.apply()

        try:
            self.process = subprocess.Popen(command, env={**os.environ, **environment}, stdout=self.log,
                                            stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=in_child)
        except OSError as exc:
            self.log.close()
            raise ShellError(f"cannot start the HCU ({shlex.join(command)}): {exc.strerror}") from None
        except subprocess.SubprocessError:
            self.log.close()
            raise ShellError(f"cannot start the HCU in scheduling class {scheduling} (refused by the OS)") from None

    @property
    def pid(self) -> int:
        return self.process.pid

    def died(self) -> str | None:
        """None while it runs; else a one-line reason with the last line it printed."""
        code = self.process.poll()
        if code is None:
            return None
        self.log.flush()
        lines = self.log_path.read_text(errors="replace").strip().splitlines()
        last = lines[-1] if lines else "no output"
        return f"the HCU process exited with status {code} before the run ended: {last} (log: {self.log_path})"

    def wait_ready(self, timeout_s: float, banner: str = READY_BANNER) -> bool:
        """Wait until the HCU's log shows `banner` (our HCU prints it once it is on the bus, after
        loading its compiled model); False if it did not within `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            reason = self.died()
            if reason:
                raise ShellError(reason)
            self.log.flush()
            try:
                if banner in self.log_path.read_text(errors="replace"):
                    return True
            except OSError:
                pass
            time.sleep(0.02)
        return False

    def stop(self, grace_s: float = 5.0) -> int | None:
        code = end(self.process, grace_s)
        self.log.close()
        return code


def our_hcu_command(variant: str, regen: str, time_scale: float, dbc: Path | None, ecus: Path | None,
                    strategy: str | None = None) -> list[str]:
    command = [sys.executable, "-m", "isg_hil.cli", "hcu", "--variant", variant, "--regen", regen,
               "--time-scale", repr(time_scale)]
    if strategy is not None:
        command += ["--strategy", strategy]
    if dbc is not None:
        command += ["--dbc", str(dbc)]
    if ecus is not None:
        command += ["--ecus", str(ecus)]
    return command


def hcu_command(hcu_cmd: str | None, default: list[str]) -> list[str]:
    if hcu_cmd is None:
        return default
    try:
        command = shlex.split(hcu_cmd)
    except ValueError as exc:
        raise ShellError(f"--hcu-cmd: {exc}") from None
    if not command:
        raise ShellError("--hcu-cmd is empty")
    return command

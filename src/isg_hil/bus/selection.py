"""Which bus to open: the user's choice, python-can's own configuration, vcan0, or the embedded bus.

Order, as python-can users expect:
1. `--interface` / `--channel` on the command line;
2. python-can's configuration: the `CAN_INTERFACE`, `CAN_CHANNEL`, `CAN_BITRATE`, `CAN_CONFIG`
   environment variables and the config files (`~/.canrc`, `can.ini`, ...), through
   `can.util.load_config`;
3. `socketcan` on `vcan0` when that network interface exists;
4. otherwise the embedded bus (`isg_hil.bus.embedded`), which the caller starts.

`embedded` is also a python-can interface (`isg_hil.bus.relay_client`): with a channel
(`127.0.0.1:PORT`) it joins that embedded bus; without one it means "the embedded bus" and the
caller starts it (`isg-hil run`, `plant`) or joins it on its well-known port (`isg-hil hcu`).

A SocketCAN channel is checked before it is opened, so that a missing or down interface gives a
one-line error that says what to do, not an errno from deep inside python-can.
"""

from __future__ import annotations

from pathlib import Path

import can

from isg_hil.errors import UserError

EMBEDDED = "embedded"
SYSFS_NET = Path("/sys/class/net")
ARPHRD_CAN = 280        # /sys/class/net/<if>/type of a CAN interface


class BusSelectionError(ValueError, UserError):
    """The requested bus cannot be used (one-line message)."""


def interface_state(channel: str, sysfs: Path = SYSFS_NET) -> str:
    """'missing', 'not-can', 'down' or 'up' for a network interface."""
    base = sysfs / channel
    if not base.exists():
        return "missing"
    try:
        if int((base / "type").read_text().strip()) != ARPHRD_CAN:
            return "not-can"
        flags = int((base / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return "missing"
    return "up" if flags & 0x1 else "down"


def check_socketcan_channel(channel: str, sysfs: Path = SYSFS_NET) -> None:
    state = interface_state(channel, sysfs)
    if state == "missing":
        hint = " (run tools/setup-vcan.sh)" if channel.startswith("vcan") else ""
        raise BusSelectionError(f"socketcan channel '{channel}' does not exist on this machine{hint}")
    if state == "not-can":
        raise BusSelectionError(f"'{channel}' is a network interface but not a CAN interface")
    if state == "down":
        raise BusSelectionError(f"socketcan channel '{channel}' is down (sudo ip link set up {channel})")


def python_can_config() -> dict | None:
    """python-can's configuration from its environment variables and files, if it names an interface."""
    try:
        config = can.util.load_config()
    except (can.CanInterfaceNotImplementedError, ValueError):
        return None
    return config if config.get("interface") else None


def select_bus(interface: str | None = None, channel: str | None = None,
               sysfs: Path = SYSFS_NET) -> dict:
    """The `can.Bus` keyword arguments to use, or {'interface': 'embedded'} (no channel) for the
    embedded bus that the caller starts or joins."""
    if interface == EMBEDDED:
        return {"interface": EMBEDDED, "channel": channel} if channel else {"interface": EMBEDDED}
    if interface:
        if interface not in can.VALID_INTERFACES:
            raise BusSelectionError(f"unknown python-can interface '{interface}' "
                                    f"(known here: {', '.join(sorted(can.VALID_INTERFACES))}, {EMBEDDED})")
        config = {"interface": interface}
        if channel is not None:
            config["channel"] = channel
        elif interface == "socketcan":
            config["channel"] = "vcan0"
    else:
        config = python_can_config()
        if config is None:
            if channel is not None:
                config = {"interface": "socketcan", "channel": channel}
            elif interface_state("vcan0", sysfs) == "up":
                config = {"interface": "socketcan", "channel": "vcan0"}
            else:
                return {"interface": EMBEDDED}
        elif channel is not None:
            config = {**config, "channel": channel}
        if config["interface"] == EMBEDDED and not config.get("channel"):
            return {"interface": EMBEDDED}
    if config["interface"] == "socketcan":
        check_socketcan_channel(str(config.get("channel")), sysfs)
    return config


def open_bus(config: dict) -> can.BusABC:
    """Open the selected bus; python-can's errors become one-line `BusSelectionError`s."""
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        where = f"{config.get('interface')} {config.get('channel', '')}".strip()
        raise BusSelectionError(f"cannot open {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def needs_embedded_server(config: dict) -> bool:
    """True for the embedded bus without a channel: the caller starts (or joins) the server."""
    return config["interface"] == EMBEDDED and not config.get("channel")


def describe(config: dict) -> str:
    return f"{config.get('interface')}:{config.get('channel', '')}"

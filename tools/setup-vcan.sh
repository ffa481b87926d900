#!/usr/bin/env bash
# Bring up a virtual CAN interface (default vcan0) on a Linux machine whose kernel has the vcan module.
# Usage: sudo tools/setup-vcan.sh [IFACE]
set -euo pipefail
IFACE=${1:-vcan0}
if [ "$(uname -s)" != "Linux" ]; then
    echo "setup-vcan: SocketCAN needs Linux; isg-hil uses its embedded bus here" >&2; exit 1
fi
if [ -e "/sys/class/net/$IFACE" ]; then
    ip link set up "$IFACE"
    echo "setup-vcan: $IFACE is up" >&2; exit 0
fi
if ! modprobe vcan 2>/dev/null && ! grep -qw vcan /proc/modules 2>/dev/null; then
    echo "setup-vcan: this kernel has no vcan module (modprobe vcan failed); isg-hil falls back to its embedded bus" >&2
    exit 1
fi
if ! ip link add dev "$IFACE" type vcan 2>/dev/null; then
    echo "setup-vcan: 'ip link add dev $IFACE type vcan' failed: this kernel has no SocketCAN/vcan support (or you are not root)" >&2
    exit 1
fi
ip link set up "$IFACE"
echo "setup-vcan: $IFACE is up" >&2

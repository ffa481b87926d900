"""Bus selection: explicit options, python-can's own configuration, vcan0, else the embedded bus."""

import pytest

from isg_hil.bus import selection
from isg_hil.bus.selection import BusSelectionError, interface_state, select_bus


def fake_netdev(root, name, kind=280, up=True):
    d = root / name
    d.mkdir(parents=True)
    (d / "type").write_text(f"{kind}\n")
    (d / "flags").write_text("0x1\n" if up else "0x0\n")


@pytest.fixture(autouse=True)
def no_python_can_config(monkeypatch, tmp_path):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))          # no ~/.canrc


def test_without_vcan0_the_default_is_the_embedded_bus(tmp_path):
    assert select_bus(sysfs=tmp_path) == {"interface": "embedded"}


def test_with_vcan0_up_the_default_is_socketcan(tmp_path):
    fake_netdev(tmp_path, "vcan0")
    assert select_bus(sysfs=tmp_path) == {"interface": "socketcan", "channel": "vcan0"}


def test_vcan0_down_is_not_chosen_by_default_and_is_refused_when_asked_for(tmp_path):
    fake_netdev(tmp_path, "vcan0", up=False)
    assert select_bus(sysfs=tmp_path) == {"interface": "embedded"}
    with pytest.raises(BusSelectionError, match=r"vcan0' is down \(sudo ip link set up vcan0\)"):
        select_bus("socketcan", "vcan0", sysfs=tmp_path)


def test_a_missing_channel_and_a_non_can_interface_give_one_line(tmp_path):
    with pytest.raises(BusSelectionError, match="'vcan1' does not exist.*setup-vcan.sh"):
        select_bus("socketcan", "vcan1", sysfs=tmp_path)
    fake_netdev(tmp_path, "eth0", kind=1)
    assert interface_state("eth0", tmp_path) == "not-can"
    with pytest.raises(BusSelectionError, match="not a CAN interface"):
        select_bus("socketcan", "eth0", sysfs=tmp_path)


def test_python_can_environment_wins_over_the_default(monkeypatch, tmp_path):
    fake_netdev(tmp_path, "vcan0")
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "bench")
    config = select_bus(sysfs=tmp_path)
    assert config["interface"] == "virtual" and config["channel"] == "bench"


def test_python_can_config_file_is_read(tmp_path):
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = fromfile\n")
    config = select_bus(sysfs=tmp_path)
    assert config["interface"] == "virtual" and config["channel"] == "fromfile"


def test_command_line_wins_over_everything(monkeypatch, tmp_path):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    assert select_bus("embedded", sysfs=tmp_path) == {"interface": "embedded"}
    fake_netdev(tmp_path, "vcan3")
    assert select_bus("socketcan", "vcan3", sysfs=tmp_path) == {"interface": "socketcan", "channel": "vcan3"}


def test_an_unknown_interface_is_named(tmp_path):
    with pytest.raises(BusSelectionError, match="unknown python-can interface 'nosuch'"):
        select_bus("nosuch", sysfs=tmp_path)


def test_opening_a_bus_that_fails_gives_one_line():
    with pytest.raises(BusSelectionError, match="cannot open embedded 127.0.0.1:9: no embedded bus at 127.0.0.1:9"):
        selection.open_bus({"interface": "embedded", "channel": "127.0.0.1:9"})


def test_the_embedded_bus_is_loopback_only():
    with pytest.raises(BusSelectionError, match="loopback-only"):
        selection.open_bus({"interface": "embedded", "channel": "10.0.0.1:54701"})


def test_embedded_with_a_channel_joins_that_bus(tmp_path):
    assert select_bus("embedded", "127.0.0.1:6000", sysfs=tmp_path) == {"interface": "embedded", "channel": "127.0.0.1:6000"}

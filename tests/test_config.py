import shutil
from pathlib import Path

import pytest

from isg_hil import config

REPO_ECUS = Path(__file__).resolve().parents[1] / "ecus"


@pytest.fixture
def ecus(tmp_path):
    for f in REPO_ECUS.glob("*.toml"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def error_of(ecus) -> str:
    with pytest.raises(config.ConfigError) as exc:
        config.load_calibration(ecus)
    message = str(exc.value)
    assert "\n" not in message
    return message


def test_repository_calibration_loads():
    cal = config.load_calibration(REPO_ECUS)
    assert cal.vehicle.mass_kg == 1564.0
    assert cal.ems.engine_1300.inertia_kgm2 + cal.mcu.inertia_kgm2 == pytest.approx(0.15)   # J_e of the paper


def test_missing_key_names_file_and_key(ecus):
    edit(ecus / "vehicle.toml", "drag_coefficient = 0.31", "")
    message = error_of(ecus)
    assert "vehicle.toml" in message and "'drag_coefficient'" in message and "missing" in message


def test_wrong_type(ecus):
    edit(ecus / "mcu.toml", "power_max_W = 10000.0", 'power_max_W = "ten kW"')
    message = error_of(ecus)
    assert "mcu.toml" in message and "'power_max_W'" in message and "expected a number" in message


def test_out_of_physical_range(ecus):
    edit(ecus / "bms.toml", "capacity_Ah = 6.5", "capacity_Ah = -6.5")
    message = error_of(ecus)
    assert "'capacity_Ah'" in message and "physical range" in message


def test_nested_key_and_list_element(ecus):
    edit(ecus / "ems.toml", "full_load_torque_Nm = [80.0,", "full_load_torque_Nm = [-80.0,")
    message = error_of(ecus)
    assert "'engine_1300.full_load_torque_Nm[0]'" in message


def test_unknown_key_is_reported(ecus):
    (ecus / "tcu.toml").write_text((ecus / "tcu.toml").read_text().replace("final_drive_ratio", "final_drive_ration"))
    assert "unknown key" in error_of(ecus)


def test_malformed_toml(ecus):
    (ecus / "hcu.toml").write_text("[pedal\nreleased_below = ")
    message = error_of(ecus)
    assert "hcu.toml" in message and "not valid TOML" in message


def test_missing_file(ecus):
    (ecus / "driver.toml").unlink()
    assert "driver.toml: file not found" in error_of(ecus)


def test_cross_key_rule(ecus):
    edit(ecus / "hcu.toml", "high = 0.60", "high = 0.50")
    assert "'soc.high'" in error_of(ecus)


def test_cli_prints_one_line_and_exits_2(ecus, capsys):
    from isg_hil.cli import main

    edit(ecus / "vehicle.toml", "mass_kg = 1564.0", "mass_kg = true")
    assert main(["simulate", "--ecus", str(ecus), "--quiet", "--to", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "mass_kg" in err

"""What the bench's driver is told of the HCU under test (--hcu-knowledge): ours, linear, or a file."""

import pytest

from isg_hil import config
from isg_hil.run_inputs import hcu_knowledge
from isg_hil.sim import SimulationError

CAL = config.load_calibration()


def test_ours_is_the_calibration_and_linear_knows_nothing():
    assert hcu_knowledge(CAL, None) is CAL and hcu_knowledge(CAL, "ours") is CAL
    linear = hcu_knowledge(CAL, "linear")
    assert linear.driver.common.knows_pedal_map is False
    assert set(linear.hcu.regen.phase1_Nm) == set(linear.hcu.regen.phase2_Nm) == {0.0}
    assert linear.hcu.pedal == CAL.hcu.pedal and linear.vehicle == CAL.vehicle      # nothing else changes


def test_a_description_file_sets_the_pedal_map_and_the_regeneration_torques(tmp_path):
    f = tmp_path / "theirs.toml"
    f.write_text("[pedal]\nlinear = true\n[regen]\nspeed_rpm = [1000.0, 1100.0, 6500.0]\n"
                 "phase1_Nm = [0.0, 0.0, 0.0]\nphase2_Nm = [0.0, 20.0, 20.0]\n")
    theirs = hcu_knowledge(CAL, f)
    assert theirs.driver.common.knows_pedal_map is False
    assert theirs.hcu.regen.speed_rpm == [1000.0, 1100.0, 6500.0] and theirs.hcu.regen.phase2_Nm == [0.0, 20.0, 20.0]


@pytest.mark.parametrize("text, words", [
    ("[pedal]\nlinear = 1\n", "linear: must be true or false"),
    ("[pedal]\nmap_gain = 2.0\n", "[pedal] map_gain: not part of an HCU description"),
    ("[engine]\nx = 1\n", "an HCU description has only [pedal] and [regen] tables"),
    ("[regen]\nphase2_Nm = [0.0, 20.0]\n", "key 'hcu.regen.phase2_Nm': must have one value per regen.speed_rpm"),
    ("[regen]\nphase2_Nm = [0.0, 20.0, 20.0, 20.0, 20.0, 20.0, -5.0]\n", "phase2_Nm"),
    ("[pedal\n", "not valid TOML"),
])
def test_a_bad_description_is_one_line_naming_the_file_and_the_key(tmp_path, text, words):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises((SimulationError, config.ConfigError)) as info:
        hcu_knowledge(CAL, f)
    message = str(info.value)
    assert words in message and str(f) in message and "\n" not in message, message


def test_a_missing_description_names_the_choices(tmp_path):
    with pytest.raises(SimulationError, match="no such HCU description \\(or pass ours, learn, linear\\)"):
        hcu_knowledge(CAL, tmp_path / "nope.toml")

"""The DBC as the bus contract: it loads cleanly, every field rides on a signal, E2E works."""

import dataclasses
import re
import subprocess
import sys
import warnings

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from isg_hil.bus.codec import BusContract, ContractError, default_dbc
from isg_hil.bus.packing import FramePacker
from isg_hil.bus.supervision import MessageSupervisor
from isg_hil.signals import HcuCommands, VehicleStatus

CONTRACT = BusContract()


def test_cantools_dump_loads_the_dbc_without_warnings():
    done = subprocess.run([sys.executable, "-W", "error", "-m", "cantools", "dump", str(default_dbc())],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "warning" not in (done.stdout + done.stderr).lower()


def test_every_message_has_cycle_time_send_type_and_start_values():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        db = BusContract().db
    # signals without their own GenSigStartValue start at the attribute's default, 0
    assert db.dbc.attribute_definitions["GenSigStartValue"].default_value == 0
    diagnostic = set(CONTRACT.diagnostic_names.values())
    assert diagnostic == {"HCU_DiagRequest", "HCU_DiagResponse", "OBD_DiagFunctionalRequest"}
    for m in db.messages:
        if m.name in diagnostic:              # ISO-TP frames: sent on request, no signals, no E2E
            assert not m.cycle_time and m.send_type == "Spontaneous" and not m.signals, m.name
            continue
        assert m.cycle_time and m.send_type == "Cyclic", m.name
        assert m.dbc.attributes["E2EDataID"].value > 0, m.name
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, s.name
            assert s.comment or s.name.endswith(("_CRC", "_Counter")) or s.choices, s.name


def test_the_uds_ids_come_from_the_dbc():
    ids = CONTRACT.diagnostics
    assert (ids.request, ids.response, ids.functional) == (0x7E2, 0x7EA, 0x7DF)
    assert not set(CONTRACT.diagnostic_names) & set(CONTRACT.by_id)


def test_every_field_of_both_dataclasses_rides_on_exactly_one_signal():
    carried = [b.field for c in CONTRACT.commands + CONTRACT.status for b in c.bindings]
    assert set(carried) == {f.name for f in dataclasses.fields(VehicleStatus)} | {f.name for f in dataclasses.fields(HcuCommands)}
    assert len(carried) == len(set(carried))
    assert {c.sender for c in CONTRACT.commands} == {"HCU"}


def test_round_trip_is_within_the_resolution_of_each_signal():
    status = VehicleStatus(accel_pedal=0.2285, brake_pedal=0.0123, brake_switch=True, vehicle_speed=13.9,
                           gear_select=3, engine_speed=251.3, engine_torque=-12.34, engine_torque_max=112.0,
                           engine_torque_min=-21.0, engine_state=3, fuel_rate=1.234, isg_speed=251.3,
                           isg_torque=-33.3, isg_motor_limit=39.8, isg_generator_limit=40.1, gear_actual=3,
                           clutch_state=1, clutch_slip=-4.2, soc=0.6123, battery_voltage=191.2,
                           battery_current=-41.5, charge_power_limit=9876.0, discharge_power_limit=10000.0)
    decoded = VehicleStatus()
    for codec in CONTRACT.status:
        codec.decode_into(codec.encode(status, 7), decoded)
    for codec in CONTRACT.status:
        for b in codec.bindings:
            step = codec.message.get_signal_by_name(b.signal).conversion.scale * b.to_si
            assert abs(getattr(decoded, b.field) - getattr(status, b.field)) <= step / 2 + 1e-9, b.field
            assert type(getattr(decoded, b.field)) is type(getattr(status, b.field)), b.field


def test_out_of_range_values_saturate_instead_of_wrapping():
    codec = CONTRACT.by_name["HCU_McuCommand"]
    out = HcuCommands()
    codec.decode_into(codec.encode(HcuCommands(isg_torque_request=-5000.0), 0), out)
    assert out.isg_torque_request == pytest.approx(-200.0)


def test_crc_detects_a_flipped_bit_and_the_counter_is_in_bits_8_to_11():
    codec = CONTRACT.by_name["HCU_EmsCommand"]
    payload = codec.encode(HcuCommands(engine_torque_request=42.0), 13)
    assert codec.crc_ok(payload) and codec.counter(payload) == 13
    corrupt = bytearray(payload)
    corrupt[3] ^= 0x10
    assert not codec.crc_ok(bytes(corrupt))


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(CONTRACT.status + CONTRACT.commands), st.data())
def test_the_table_crc_is_the_cantools_profile_2_crc(codec, data):
    payload = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
    assert codec.crc(payload) == compute_profile2_crc(payload, codec.data_id)
    encoded = codec.encode(VehicleStatus() if codec.sender != "HCU" else HcuCommands(), data.draw(st.integers(0, 15)))
    assert encoded[0] == compute_profile2_crc(encoded, codec.data_id)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(CONTRACT.status + CONTRACT.commands), st.binary(min_size=0, max_size=12))
def test_random_payloads_never_pass_as_valid_unless_their_crc_is_right(codec, payload):
    supervisor = MessageSupervisor(codec)
    accepted = supervisor.frame(payload)
    assert accepted == (len(payload) == codec.length and codec.crc_ok(payload))
    if accepted:       # a frame that passes E2E must also decode
        codec.decode_into(payload, VehicleStatus() if codec.sender != "HCU" else HcuCommands())


def test_safe_values_are_the_dbc_start_values():
    safe = CONTRACT.command_defaults()
    assert safe.isg_torque_request == 0.0 and safe.isg_mode == 0
    assert safe.engine_torque_request == 0.0 and safe.engine_mode == 1   # torque mode, idle governor
    assert safe.clutch_request == 0 and safe.gear_request == 0           # clutch opened, neutral
    assert CONTRACT.by_name["HCU_BmsCommand"].hold_last_on_timeout


def test_a_malformed_dbc_gives_one_line(tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text("VERSION \"\"\nBO_ 100 X: 8 HCU\n SG_ broken\n")
    with pytest.raises(ContractError) as err:
        BusContract(bad)
    assert "bad.dbc" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ContractError, match="no such DBC"):
        BusContract(tmp_path / "missing.dbc")


def test_a_dbc_without_the_e2e_layout_is_refused(tmp_path):
    text = default_dbc().read_text().replace("SG_ EMS_Status_Counter : 8|4@1+", "SG_ EMS_Status_Counter : 8|8@1+")
    path = tmp_path / "x.dbc"
    path.write_text(text)
    with pytest.raises(ContractError, match="EMS_Status_Counter at bit 8, 4 bits"):
        BusContract(path)


def test_a_message_with_an_extended_frame_id_is_refused(tmp_path):
    extended = str(0x80000000 | 192)             # the DBC's mark of a 29-bit ID on EMS_Status (192)
    text = re.sub(r"\b(BO_|SG_|VAL_) 192 ", rf"\1 {extended} ", default_dbc().read_text())
    path = tmp_path / "x.dbc"
    path.write_text(text)
    with pytest.raises(ContractError, match="EMS_Status: has an extended") as err:
        BusContract(path)
    assert "\n" not in str(err.value)


def _fields_from(codec, data, target=None):
    """A dataclass instance (`target`, or a new one) with random values (in range and beyond) on
    the codec's fields."""
    target = target if target is not None else VehicleStatus() if codec.sender != "HCU" else HcuCommands()
    for b in codec.bindings:
        span = b.maximum - b.minimum
        physical = data.draw(st.floats(b.minimum - 0.2 * span, b.maximum + 0.2 * span, allow_nan=False))
        value = physical * b.to_si
        setattr(target, b.field, value if b.kind is float else b.kind(round(value)))
    return target


@settings(max_examples=600, deadline=None)
@given(st.sampled_from(CONTRACT.status + CONTRACT.commands), st.data())
def test_the_shift_codec_encodes_the_bytes_cantools_encodes(codec, data):
    source = _fields_from(codec, data)
    counter = data.draw(st.integers(0, 40))
    assert codec.encode(source, counter) == _cantools_payload(codec, source, counter)


def _cantools_payload(codec, source, counter: int) -> bytes:
    """What cantools encodes for `source`'s fields (clamped into the DBC range), with the E2E CRC."""
    values = {codec.crc_signal: 0, codec.counter_signal: counter % 16}
    for b in codec.bindings:
        value = getattr(source, b.field) / b.to_si
        values[b.signal] = min(max(value, b.minimum), b.maximum)
    expected = bytearray(codec.message.encode(values, scaling=True, padding=False, strict=False))
    expected[0] = compute_profile2_crc(expected, codec.data_id)
    return bytes(expected)


def _all_fields_from(codecs, data, target):
    for codec in codecs:
        _fields_from(codec, data, target)
    return target


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["status", "commands"]), st.data())
def test_one_packing_call_encodes_any_subset_of_messages_in_any_order_as_cantools_does(group, data):
    """`FramePacker.encode`, as the plant (status frames due at one instant) and the HCU (its four
    commands) call it: the chosen messages, each with its own counter, in the order asked."""
    codecs = getattr(CONTRACT, group)
    source = _all_fields_from(codecs, data, VehicleStatus() if group == "status" else HcuCommands())
    chosen = data.draw(st.lists(st.sampled_from(range(len(codecs))), min_size=1, max_size=len(codecs), unique=True))
    counters = [data.draw(st.integers(0, 10**6)) for _ in chosen]
    payloads = FramePacker(codecs).encode(source, chosen, counters)
    assert payloads == [_cantools_payload(codecs[m], source, n) for m, n in zip(chosen, counters)]


def test_a_signal_with_an_integer_scale_is_packed_as_cantools_packs_it(tmp_path):
    """cantools converts a signal with an integer scale and offset by its own rule (it divides only
    where `divmod` leaves a remainder); a user's DBC may have one."""
    text = default_dbc().read_text().replace('SG_ ChargePowerLimit : 16|16@1+ (0.001,0) [0|60]',
                                              'SG_ ChargePowerLimit : 16|16@1+ (2,-100) [-100|60]')
    assert text != default_dbc().read_text()
    path = tmp_path / "integer_scale.dbc"
    path.write_text(text)
    codec = BusContract(path).by_name["BMS_Limits"]
    kinds = {type(codec.message.get_signal_by_name(b.signal).conversion).__name__ for b in codec.bindings}
    assert "LinearIntegerConversion" in kinds
    status = VehicleStatus()
    for kw in (0.0, 1.0, 2.0, 3.0, 7.5, 58.0, 59.0, 60.0, -100.0, -99.0, -33.3, 1e6, -1e6):
        status.charge_power_limit = kw * 1000.0
        assert codec.encode(status, 5) == _cantools_payload(codec, status, 5), kw


def test_a_value_that_is_not_finite_is_named_in_one_line():
    status = CONTRACT.status_defaults()
    status.soc = float("nan")
    with pytest.raises(ValueError, match=r"BMS_Status\.Soc: soc = nan is not a finite value"):
        FramePacker(CONTRACT.status).encode(status, list(range(len(CONTRACT.status))), [0] * len(CONTRACT.status))


@settings(max_examples=600, deadline=None)
@given(st.sampled_from(CONTRACT.status + CONTRACT.commands), st.data())
def test_the_shift_codec_decodes_the_values_cantools_decodes(codec, data):
    payload = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
    expected = codec.message.decode(payload, decode_choices=False, scaling=True)
    in_range = all(b.minimum <= expected[b.signal] <= b.maximum for b in codec.bindings)
    target = VehicleStatus() if codec.sender != "HCU" else HcuCommands()
    before = dataclasses.replace(target)
    assert codec.decode_plausible_into(payload, target) == in_range
    if not in_range:
        assert target == before                                   # an implausible frame is not used
    codec.decode_into(payload, target)
    for b in codec.bindings:
        value = expected[b.signal] * b.to_si
        want = value if b.kind is float else b.kind(round(value))
        got = getattr(target, b.field)
        assert type(got) is type(want) and (got == want or got != got and want != want), b.field

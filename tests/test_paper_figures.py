"""The reference paper's results, reproduced by the offline closed loop (docs/results.md)."""

from pathlib import Path

import pytest
from conftest import summary_of

from isg_hil.studies import paper_tables

pytestmark = pytest.mark.slow


KNOWLEDGE = pytest.mark.parametrize("knowledge", ["ours", "learn"])   # told our HCU's maps, or learning them


@KNOWLEDGE
def test_figures_9_10_21_pi_driver_oscillates_only_with_reg3(knowledge):
    pi_reg3 = summary_of(t_to=100, driver="pi", regen="reg3")
    pi_off = summary_of(t_to=100, driver="pi", regen="off")
    lookahead = summary_of(t_to=100, driver="lookahead", regen="reg3", knowledge=knowledge)
    assert pi_reg3["pedal"]["switches"] >= 20
    assert pi_off["pedal"]["switches"] <= 10
    assert lookahead["pedal"]["switches"] <= 10


@KNOWLEDGE
def test_whole_nedc_lookahead_reg3_tracks_the_cycle(knowledge):
    s = summary_of(knowledge=knowledge)
    cycle_length_s = s["duration_s"]          # simulated, not a timing
    assert cycle_length_s == pytest.approx(1180.0)
    assert s["speed_error_kmh"]["outside_tolerance_s"] <= 0.02 * cycle_length_s
    assert s["pedal"]["switches_per_min"] <= 5.0
    assert s["distance_km"] == pytest.approx(11.013, rel=0.01)
    assert s["engine_stalls"] == 0


def test_table_1_energy_split_without_regeneration():
    e = summary_of(regen="off")["energy_kJ"]
    assert e["air"] == pytest.approx(1511, rel=0.05)
    assert e["roll"] == pytest.approx(2705, rel=0.05)
    assert e["kinetic"] == pytest.approx(1918, rel=0.10)
    assert e["engine_loss"] == pytest.approx(2832, rel=0.25)
    assert e["mech_brake"] == pytest.approx(950, rel=0.25)


@KNOWLEDGE
def test_figure_7_reg3_recovers_40_to_75_percent_of_the_brake_energy(knowledge):
    brake_off = summary_of(regen="off", knowledge=knowledge)["energy_kJ"]["mech_brake"]
    reg3 = summary_of(regen="reg3", knowledge=knowledge)["energy_kJ"]["regen"]
    assert 0.40 * brake_off <= reg3 <= 0.75 * brake_off


def test_figure_7_reg1_recovers_at_least_reg2():
    assert summary_of(regen="reg1")["energy_kJ"]["regen"] >= summary_of(regen="reg2")["energy_kJ"]["regen"] > 0


def test_figure_7_reg2_recovers_at_least_reg3():
    assert summary_of(regen="reg2")["energy_kJ"]["regen"] >= summary_of(regen="reg3")["energy_kJ"]["regen"]


@pytest.mark.parametrize("driver", ["lookahead", "pi"])
def test_brake_travel_regeneration_without_a_speed_fade_never_stalls_the_engine(driver):
    """REG1 is limited by the ISG capacity only; regenerating only with the clutch locked keeps
    the engine from stalling (the PI driver brakes hardest and most often)."""
    assert summary_of(regen="reg1", driver=driver)["engine_stalls"] == 0


def test_soc_balance_over_five_nedcs(cal):
    s = summary_of(repeat=5)
    assert abs(s["soc"]["last_cycle_delta"]) <= 0.01
    assert cal.bms.soc_hard_min < s["soc"]["min"] and s["soc"]["max"] < cal.bms.soc_hard_max


@KNOWLEDGE
def test_table_3_fuel_ordering_and_savings(knowledge):
    base16 = summary_of(variant="base16", knowledge=knowledge)["fuel"]["l_per_100km"]
    base13 = summary_of(variant="base13", knowledge=knowledge)["fuel"]["l_per_100km"]
    stopstart = summary_of(variant="stopstart", knowledge=knowledge)["fuel"]["l_per_100km"]
    torquesplit = summary_of(repeat=5, knowledge=knowledge)["fuel"]["last_cycle_l_per_100km"]   # SoC-balanced, as the paper
    assert base16 > base13 > stopstart > torquesplit
    for fuel, paper in ((base13, 6.4), (stopstart, 9.0), (torquesplit, 13.1)):
        assert 100 * (1 - fuel / base16) == pytest.approx(paper, abs=3.0)


def test_numerics_half_step_agrees_within_one_percent():
    coarse = summary_of(t_to=200, dt=0.001)["energy_kJ"]
    fine = summary_of(t_to=200, dt=0.0005)["energy_kJ"]
    for key in ("air", "roll", "engine_loss", "kinetic", "mech_brake", "regen"):
        assert fine[key] == pytest.approx(coarse[key], rel=0.01), key


def test_numerics_a_10ms_plant_step_agrees_within_one_percent():
    """The plant step the sweeps use (BENCHMARKS.md): one step per controller cycle."""
    fine, coarse = summary_of(t_to=200, dt=0.001), summary_of(t_to=200, dt=0.01)
    for key in ("air", "roll", "engine_loss", "kinetic", "mech_brake", "regen", "clutch_slip"):
        assert coarse["energy_kJ"][key] == pytest.approx(fine["energy_kJ"][key], rel=0.01), key
    assert coarse["fuel"]["grams"] == pytest.approx(fine["fuel"]["grams"], rel=0.001)
    assert coarse["soc"]["end"] == pytest.approx(fine["soc"]["end"], abs=0.001)


@pytest.mark.parametrize("name", list(paper_tables.TABLES))
def test_the_tables_of_docs_results_md_are_what_the_code_computes(name):
    """Each generated table of docs/results.md (the paper's figures and tables, its open questions,
    the optimum) is what `python -m isg_hil.studies.paper_tables --write docs/results.md` writes now."""
    page = Path(__file__).resolve().parents[1] / "docs" / "results.md"
    committed = paper_tables.block(page.read_text(), name)
    assert committed is not None, f"docs/results.md has no markers for {name}"
    assert committed == paper_tables.TABLES[name](), "run: python -m isg_hil.studies.paper_tables --write docs/results.md"

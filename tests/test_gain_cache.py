"""The on-disk cache of designed gains: what it returns is the design, bit for bit, and a change of any
input is a different entry."""

import dataclasses
import json
import tomllib

import pytest

from perchbench.analysis import design, gain_cache
from perchbench.analysis.design import DESIGNED_KEYS, designed_gains
from perchbench.problem.vehicle import load_vehicle
from perchbench.registry import tracker_class


def _config() -> dict:
    """pd-geometric's shipped settings (gains = "design")."""
    return tomllib.loads(tracker_class("pd-geometric").config_file.read_text())


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(gain_cache.CACHE_ENV, str(tmp_path))
    design._designed.cache_clear()
    yield tmp_path / "gains"
    design._designed.cache_clear()


def _fresh(config, vehicle) -> dict:
    """The gains of a design run now, without the cache."""
    from perchbench.problem.scenario import load_scenario

    base = dict(config, **{k: [0.0] * 3 for k in DESIGNED_KEYS})
    result = design.design_pd_geometric(base, vehicle, load_scenario(config["design_scenario"]),
                                        design.DesignTargets.from_overrides(config.get("design")))
    return {k: [float(v) for v in result.gains[k]] for k in DESIGNED_KEYS}


@pytest.mark.parametrize("preset", ["default", "crazyflie"])
def test_cached_gains_are_the_designed_ones(cache, preset, monkeypatch):
    vehicle, config = load_vehicle(preset), _config()
    first = designed_gains(config, vehicle)
    assert first == _fresh(config, vehicle)
    assert len(list(cache.glob("*.json"))) == 1

    # a new process (memo cleared) reads the entry and designs nothing
    design._designed.cache_clear()
    monkeypatch.setattr(design, "design_pd_geometric", lambda *a, **k: pytest.fail("designed again"))
    assert designed_gains(config, vehicle) == first


def test_any_changed_input_is_another_entry(cache):
    vehicle, config = load_vehicle("default"), _config()
    designed_gains(config, vehicle)
    heavier = dataclasses.replace(vehicle, mass_kg=vehicle.mass_kg * (1 + 1e-12))
    designed_gains(config, heavier)
    slower = dict(config, rate_hz=config["rate_hz"] / 2)
    designed_gains(slower, vehicle)
    assert len(list(cache.glob("*.json"))) == 3
    # a label is not an input: a renamed vehicle shares the entry
    designed_gains(config, dataclasses.replace(vehicle, name="renamed"))
    assert len(list(cache.glob("*.json"))) == 3


def test_key_names_the_design_code(monkeypatch):
    inputs = {"vehicle": load_vehicle("default"), "rate_hz": 500.0}
    key = gain_cache.cache_key("pd-geometric-gains", inputs)
    assert key == gain_cache.cache_key("pd-geometric-gains", dict(inputs))
    monkeypatch.setattr(gain_cache, "code_fingerprint", lambda: "other code")
    assert gain_cache.cache_key("pd-geometric-gains", inputs) != key


@pytest.mark.parametrize("content", ["not json", json.dumps({"kind": "pd-geometric-gains", "value": {"k_x": [1.0]}}),
                                     json.dumps({"kind": "pd-geometric-gains", "value": None})])
def test_malformed_entry_is_designed_again_and_rewritten(cache, content):
    vehicle, config = load_vehicle("default"), _config()
    good = designed_gains(config, vehicle)
    (entry,) = cache.glob("*.json")
    entry.write_text(content)
    design._designed.cache_clear()
    assert designed_gains(config, vehicle) == good
    assert json.loads(entry.read_text())["value"] == good


def test_empty_cache_dir_turns_the_cache_off(tmp_path, monkeypatch):
    monkeypatch.setenv(gain_cache.CACHE_ENV, "")
    monkeypatch.chdir(tmp_path)
    assert gain_cache.cache_dir() is None
    calls = []
    assert gain_cache.cached("k", {"a": 1.0}, lambda: calls.append(1) or [1.0]) == [1.0]
    assert gain_cache.cached("k", {"a": 1.0}, lambda: calls.append(1) or [1.0]) == [1.0]
    assert len(calls) == 2 and not list(tmp_path.iterdir())


def test_unwritable_folder_only_costs_the_saving(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(gain_cache.CACHE_ENV, str(blocker))  # a file where the folder should be
    assert gain_cache.cached("k", {"a": 1.0}, lambda: {"x": [2.0]}) == {"x": [2.0]}


def test_floats_round_trip_exactly(cache):
    value = {"k": [0.1 + 0.2, 1e-300, 57.261320843941334]}
    assert gain_cache.cached("exact", {"a": 1.0}, lambda: value) == value
    assert gain_cache.cached("exact", {"a": 1.0}, lambda: pytest.fail("recomputed")) == value

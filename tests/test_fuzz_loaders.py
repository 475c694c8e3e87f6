"""Fuzzing the input readers with hypothesis: random TOML documents built from the loaders' own field
names, and random mutations (cuts, byte flips, insertions) of the shipped presets and of a real
results folder. Whatever the input, a reader returns a value or raises ``UserInputError``: never
another exception. More than 10 000 inputs in all (``slow``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perchbench.errors import UserInputError
from perchbench.problem.launches import load_launch_set
from perchbench.results_schema import read_config, read_results
from perchbench.problem.scenario import load_scenario
from perchbench.problem.vehicle import load_vehicle

pytestmark = pytest.mark.slow

PRESETS = Path(__file__).parents[1] / "perchbench" / "presets"
KEYS = ["vehicle", "scenario", "launches", "target", "env", "train", "dt_s", "integrator", "n_envs", "total_steps",
        "learning_rate", "hidden_sizes", "mass_scale_range", "domain_randomization", "name", "description", "mass_kg", "inertia_kgm2",
        "arm_length_m", "torque_coefficient_m", "thrust_min_n", "thrust_max_n", "motor_time_constant_s",
        "body_rate_max_radps", "mass_scale", "inertia_scale", "actuation_delay_s", "thrust_scale", "wind_mps",
        "gust_sd_mps", "gust_time_constant_s", "drag_coefficient_nspm", "position_noise_m", "position_min",
        "position_max", "velocity_min", "velocity_max", "tilt_max_deg", "point", "floor_z", "x"]

numbers = st.one_of(st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0, 1, -1, 0.5, 1e-300, 1e300, 0.0023, 6.5, 9.81]))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.sampled_from(KEYS), inner, max_size=4)),
                      max_leaves=12)
documents = st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=6)), values, max_size=8)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml(doc: dict) -> str:
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in doc.items())


def _load_training_config(path: str) -> None:
    from perchbench.learning.train import load_config  # needs the 'train' extra (torch)
    load_config(path)


LOADERS = {"vehicle": load_vehicle, "scenario": load_scenario, "launches": load_launch_set,
           "training": _load_training_config}


def _load(kind: str, path: Path) -> None:
    if kind == "training":
        pytest.importorskip("torch")
    try:
        LOADERS[kind](str(path))
    except UserInputError as err:
        assert str(err)


@pytest.mark.parametrize("kind", sorted(LOADERS))
@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(doc=documents, wrap=st.booleans())
def test_random_documents(kind, doc, wrap, tmp_path_factory):
    path = tmp_path_factory.getbasetemp() / f"fuzz-{kind}.toml"
    path.write_bytes(_toml({kind: doc} if wrap else doc).encode("utf-8", "surrogatepass"))
    _load(kind, path)


def _mutations(base: bytes):
    op = st.sampled_from(["cut", "flip", "insert", "delete", "duplicate"])
    return st.lists(st.tuples(op, st.integers(0, max(len(base) - 1, 0)), st.binary(min_size=1, max_size=8)),
                    min_size=1, max_size=4)


def _mutate(base: bytes, ops) -> bytes:
    data = bytearray(base)
    for op, at, blob in ops:
        at = min(at, len(data))
        if op == "cut":
            data = data[:at]
        elif op == "flip" and data:
            data[min(at, len(data) - 1)] ^= blob[0] or 1
        elif op == "insert":
            data[at:at] = blob
        elif op == "delete":
            del data[at:at + len(blob)]
        else:
            data[at:at] = data[at:at + 16]
    return bytes(data)


PRESET_FILES = {"vehicle": PRESETS / "vehicles" / "default.toml", "scenario": PRESETS / "scenarios" / "severe.toml"
                if (PRESETS / "scenarios" / "severe.toml").is_file() else PRESETS / "scenarios" / "mismatch.toml",
                "launches": PRESETS / "launches" / "paper.toml",
                "training": PRESETS.parent / "learning" / "train_robust.toml"}


@pytest.mark.parametrize("kind", sorted(LOADERS))
@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_mutated_presets(kind, data, tmp_path_factory):
    base = PRESET_FILES[kind].read_bytes()
    path = tmp_path_factory.getbasetemp() / f"mutated-{kind}.toml"
    path.write_bytes(_mutate(base, data.draw(_mutations(base))))
    _load(kind, path)


@pytest.fixture(scope="module")
def results_folder(tmp_path_factory) -> Path:
    from perchbench.cli import main
    out = tmp_path_factory.mktemp("fuzz-results") / "run"
    assert main(["compare", "--planners", "minsnap", "--trackers", "pd-geometric", "--scenarios", "nominal",
                 "--n", "4", "--quiet", "--workers", "1", "--out", str(out)]) == 0
    return out


@settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_mutated_results_and_config(results_folder, data, tmp_path_factory):
    for name, reader in (("results.csv", read_results), ("config.json", read_config)):
        base = (results_folder / name).read_bytes()
        path = tmp_path_factory.getbasetemp() / f"mutated-{name}"
        path.write_bytes(_mutate(base, data.draw(_mutations(base))))
        try:
            reader(path)
        except UserInputError as err:
            assert str(err)

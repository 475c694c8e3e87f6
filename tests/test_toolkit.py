"""The toolkit around the benchmark: CLI conventions, figures that scale, the animation, timing records."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from perchbench.cli import main
from perchbench.results import write_flight
from perchbench.simulation import FlightLog
from perchbench.reports.figures import MAX_PIXELS, PANELS_PER_FIGURE, contacts_figure, pitch_figure


def test_bare_command_prints_help(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "usage: perchbench" in out and "compare" in out and "example" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("perchbench ")


@pytest.mark.parametrize("command", ["run", "compare", "sweep", "report", "list", "analyze", "animate", "train"])
def test_every_command_has_an_example(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "-h"])
    assert "examples:\n  perchbench " + command in capsys.readouterr().out


def test_list_shows_the_sweep_parameters(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "sweep --param (plant): mass_scale" in out and "SCOPE.KEY" in out


def test_incompatible_pairs_are_an_error_or_a_note(capsys, tmp_path):
    assert main(["compare", "--planners", "minsnap", "--trackers", "policy", "--n", "1", "--quiet",
                 "--out", str(tmp_path / "a")]) == 2
    assert "no planner x tracker pair of this run can fly: minsnap x policy" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    assert main(["compare", "--planners", "minsnap,rl", "--trackers", "policy", "--n", "1", "--quiet",
                 "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err
    assert "perchbench: note: skipping minsnap x policy" in err and err.count("\n") <= 2


def test_run_records_cpu_time_and_the_machine(tmp_path):
    import perchbench
    out = tmp_path / "run"
    assert main(["run", "--planner", "minsnap", "--n", "2", "--quiet", "--out", str(out)]) == 0
    df = perchbench.load(out)
    assert (df.plan_cpu_ms > 0).all() and (df.plan_cpu_ms < 10 * df.plan_time_ms + 5).all()
    timing = json.loads((out / "config.json").read_text())["timing"]
    assert timing["threads_per_worker"] == 1 and timing["cpu_count"] >= 1 and timing["cpu_model"]
    assert "load_average_1min_end" in timing
    summary = (out / "summary.md").read_text()
    assert "thread(s) on" in summary and "nan" not in summary and "[" in summary


def test_warnings_are_one_line_once(capsys, tmp_path):
    import warnings

    from perchbench.cli import _WarningPrinter
    printer = _WarningPrinter()
    for _ in range(3):
        printer(UserWarning("policy trained for 'default'\nused on 'crazyflie'"), UserWarning, "/x/site-packages/y.py", 7)
    err = capsys.readouterr().err
    assert err == "perchbench: warning: policy trained for 'default' used on 'crazyflie'\n"
    del warnings


def _rows(combos: int, n: int = 5) -> list[dict]:
    rows = []
    rng = np.random.default_rng(0)
    for c in range(combos):
        for k in range(n):
            ok = k < n - 1
            rows.append({"planner": f"p{c % 3}", "tracker": "t", "scenario": f"s{c}", "launch": k,
                         "success": "True" if ok else "False", "reason": "perched" if ok else "missed",
                         "contact_y_cm": f"{rng.normal(0, 0.3) if ok else 40.0}", "contact_z_cm": f"{rng.normal(0, 0.3)}"})
    return rows


@pytest.mark.parametrize("combos", [1, 12, 36])
def test_contact_figures_stay_small_and_paged(combos, tmp_path):
    paths = contacts_figure(tmp_path, _rows(combos))
    assert len(paths) == -(-combos // PANELS_PER_FIGURE)
    for path in paths:
        assert max(Image.open(path).size) <= MAX_PIXELS


def _flight(path: Path, pitch_end_deg: float) -> None:
    k = 400
    t = np.arange(k) * 0.005
    state = np.zeros((k, 22))
    state[:, 0] = np.linspace(-1.0, 0.0, k)
    angle = np.radians(np.linspace(0.0, pitch_end_deg, k))
    for i, a in enumerate(angle):  # rotation about body y by a
        r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        state[i, 6:15] = r.reshape(-1)
    write_flight(path, FlightLog(t, state, np.full((k, 4), 2.45), state[:, 0:3].copy(), np.zeros(k)))


def test_pitch_figures_are_unwrapped_and_paged(tmp_path):
    (tmp_path / "flights").mkdir()
    grouped = {}
    for c in range(14):
        path = tmp_path / "flights" / f"p-t-s{c}-0.csv"
        _flight(path, 90.0)
        grouped[("p", "t", f"s{c}")] = [(0, path)]
    paths = pitch_figure(tmp_path, grouped)
    assert [p.name for p in paths] == ["pitch.png", "pitch-2.png"]
    assert all(max(Image.open(p).size) <= MAX_PIXELS for p in paths)


def test_animate_writes_a_gif_quickly(tmp_path, capsys):
    (tmp_path / "flights").mkdir()
    _flight(tmp_path / "flights" / "minsnap-pd-geometric-nominal-0.csv", 90.0)
    (tmp_path / "results.csv").write_text("")
    started = time.monotonic()
    assert main(["animate", str(tmp_path), "--launch", "0"]) == 0
    assert time.monotonic() - started < 30
    gif = tmp_path / "animation-minsnap-pd-geometric-nominal-0.gif"
    assert gif.is_file() and Image.open(gif).n_frames > 10
    assert main(["animate", str(tmp_path), "--launch", "5"]) == 2
    assert "no traced flight of launch 5" in capsys.readouterr().err


def test_first_run_says_it_compiles(capsys, tmp_path, monkeypatch):
    from perchbench.planners import rl_rollout
    monkeypatch.setattr(rl_rollout, "is_compiled", lambda: False)
    assert main(["run", "--planner", "rl", "--n", "1", "--quiet", "--out", str(tmp_path / "rl")]) == 0
    assert "perchbench: note: compiling kernels (first run only)..." in capsys.readouterr().err
    monkeypatch.setattr(rl_rollout, "is_compiled", lambda: True)
    assert main(["run", "--planner", "rl", "--n", "1", "--quiet", "--out", str(tmp_path / "rl2")]) == 0
    assert "compiling" not in capsys.readouterr().err

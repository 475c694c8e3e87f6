"""The ``perchbench`` command line: ``run``, ``compare``, ``sweep``, ``report``, ``list``, ``suite``,
``analyze``, ``animate``, ``train``.

Bad input (unknown names, bad numbers, malformed or missing files, an existing output folder without
``--force``, a torn or edited results folder given to ``--resume`` or ``report``) prints one line
``perchbench: error: ...`` naming the problem and what is allowed, and exits with status 2, without a
traceback. A fault during a run (a full disk, a worker that died) prints one line saying where the rows
computed so far are and how to resume, and exits with status 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from perchbench.config import load_settings_file, parse_assignment
from perchbench.errors import RunFault, UserInputError

RETIME_METHODS = ("none", "toppra")
"""perchbench.retime.RETIME_METHODS, spelled out so that the CLI starts without importing numpy."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        sys.stderr.write(f"perchbench: error: {message}\n")
        sys.exit(2)


def _csv_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return items


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    from perchbench.results_schema import SEED_MAX

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative whole number, got '{text}'") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in [0, {SEED_MAX}] (18 digits at most), got {value}")
    return value


def _replan_hz(text: str) -> float:
    from perchbench.replanning import ReplanSettings

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of replans per second (0: off), got {text!r}") from None
    try:
        ReplanSettings(hz=value)
    except UserInputError as err:
        raise argparse.ArgumentTypeError(str(err).split(": ", 1)[-1]) from None
    return value


def _replan_latency(text: str) -> str:
    from perchbench.replanning import parse_latency

    try:
        return parse_latency(text)
    except UserInputError as err:
        raise argparse.ArgumentTypeError(str(err).split(": ", 1)[-1]) from None


RUN_DEFAULTS = {"n": 50, "seed": 0, "launches": "paper", "vehicle": "default", "surface": "wall", "retime": "none"}


def _common(p: argparse.ArgumentParser) -> None:
    # defaults are None here and filled in later, so that --resume can tell which flags were given
    p.add_argument("--n", type=_positive_int, default=None, help="number of launches (default 50)")
    p.add_argument("--seed", type=_seed, default=None, help="seed of the launch set (default 0)")
    p.add_argument("--launches", default=None, metavar="FILE",
                   help="launch set: 'paper' or a TOML file (default paper)")
    p.add_argument("--vehicle", default=None, metavar="PRESET|FILE",
                   help="vehicle preset (default, crazyflie) or a TOML file (default: default)")
    p.add_argument("--surface", default=None, metavar="PRESET|FILE",
                   help="perch surface: wall (default), floor, incline-30, incline-60, overhang-120, overhang-150, "
                        "ceiling or a TOML file (docs/surfaces.md); the launches are drawn in front of it")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="results folder (default runs/<UTC time>-<planner>)")
    p.add_argument("--save-flights", action="store_true", help="write flights/<...>.csv for every launch")
    p.add_argument("--force", action="store_true", help="overwrite an existing results folder")
    p.add_argument("--set", action="append", default=[], metavar="SCOPE.KEY=VALUE", dest="assignments",
                   help="override a parameter: a planner or tracker name, 'criteria', 'simulation', 'replan' or (with "
                        "--retime toppra) 'retime' as SCOPE (e.g. --set pd-geometric.epsilon_m=0.05; a key of a "
                        "table: --set pd-geometric.design.attitude_zeta=0.9); repeatable")
    p.add_argument("--settings", action="append", default=[], type=Path, metavar="FILE", dest="settings_files",
                   help="a TOML file of settings, one table per SCOPE ([rl], [pd-geometric], [criteria], ...), "
                        "as if each key were given with --set (e.g. benchmarks/settings/rl_robust.toml); "
                        "repeatable, a later file and any --set win")
    p.add_argument("--retime", choices=RETIME_METHODS, default=None,
                   help="toppra: re-parameterise every plan in time before tracking, as fast as the --vehicle's "
                        "collective thrust allows (a fraction of it, retime.thrust_fraction) and never faster "
                        "than the plan, on the plan's own path (docs/retime.md); none (default): fly plans as planned")
    p.add_argument("--replan", type=_replan_hz, default=None, metavar="HZ",
                   help="replan every 1/HZ s of flight from the measured state (default 0: one plan per launch; "
                        "docs/replanning.md); same as --set replan.hz=HZ")
    p.add_argument("--replan-latency", type=_replan_latency, default=None, metavar="period|SECONDS|measured",
                   help="when a replan takes over: one replan period after its measurement (period, the default), "
                        "a fixed time in seconds, or its measured planning time (measured: not deterministic)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help=f"worker processes (default: the number of cores, {os.cpu_count()}); results do not depend on it")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where tasks run: local worker processes (default) or a Ray cluster")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --executor ray: an existing cluster (e.g. ray://head:10001 or auto); "
                        "default a local Ray instance with --workers CPUs")
    p.add_argument("--batch-size", type=_positive_int, default=64, metavar="N",
                   help="launches per task: planned together, flown as one batch (default 64)")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="finish the run in DIR: its settings come from DIR/config.json, only missing rows are computed")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


EXAMPLES = {
    "run": "perchbench run --planner minsnap --n 50 --seed 0\n"
           "  perchbench run --planner rl --tracker se3 --scenario mismatch --set se3.epsilon_m=0.03\n"
           "  perchbench run --planner minsnap --scenario severe --replan 50",
    "compare": "perchbench compare --planners minsnap,collocation,rl --trackers pd-geometric,se3 "
               "--scenarios nominal,mismatch --n 200\n"
               "  perchbench compare --planners rl --scenarios nominal,mismatch --settings benchmarks/settings/rl_robust.toml\n"
               "  perchbench compare --resume runs/<folder>",
    "sweep": "perchbench sweep --planners minsnap --param motor_time_constant_s=0:0.05:6\n"
             "  perchbench sweep --scenario severe --planners rl,minsnap --param replan_hz=0:100:5\n"
             "  perchbench sweep --scenario mismatch --planners collocation --param collocation.weight_time=0.05:0.2:4",
    "report": "perchbench report runs/<folder>",
    "list": "perchbench list",
    "analyze": "perchbench analyze --tracker pd-geometric --scenario mismatch\n"
               "  perchbench analyze --tracker pd-geometric --design --vehicle crazyflie",
    "train": "perchbench train --seed 0 --out runs/train0\n  perchbench train --resume runs/train0",
    "suite": "perchbench suite list\n"
             "  perchbench suite run paper-v1 --planners minsnap,collocation,rl --trackers pd-geometric,se3 --out runs/paper-v1\n"
             "  perchbench suite report runs/paper-v1 runs/my-planner-paper-v1\n"
             "  perchbench suite table docs/results/paper-v1/leaderboard.csv",
    "animate": "perchbench animate runs/<folder> --launch 0\n"
               "  perchbench animate runs/<folder> --launch 2 --planner rl --tracker se3 --scenario mismatch",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("perchbench")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree that is not installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="perchbench", description="Benchmark perching planners and trackers.",
                     epilog="example: " + EXAMPLES["compare"].split("\n")[0] + "\nhelp on a command: perchbench COMMAND -h",
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"perchbench {_version()}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    def command(name: str, **kwargs) -> argparse.ArgumentParser:
        return sub.add_parser(name, epilog="examples:\n  " + EXAMPLES[name],
                              formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs)

    run = command("run", help="fly one planner over a seeded launch set")
    run.add_argument("--planner", default=None, help="planner name (see `perchbench list`); required")
    run.add_argument("--tracker", default=None, help="tracker name (default pd-geometric)")
    run.add_argument("--scenario", default=None, help="scenario: a preset (nominal, mismatch, ...) or a TOML file")
    _common(run)

    cmp_ = command("compare", help="every planner x tracker x scenario on the same launches")
    cmp_.add_argument("--planners", type=_csv_list, default=None, help="comma-separated (default: all)")
    cmp_.add_argument("--trackers", type=_csv_list, default=None,
                      help="comma-separated (default: every tracker that needs no specific planner)")
    cmp_.add_argument("--scenarios", type=_csv_list, default=None, help="comma-separated (default nominal)")
    _common(cmp_)

    swp = command("sweep", help="robustness sweep over plant parameters the planners do not know, "
                                       "or over planner / tracker settings")
    swp.add_argument("--param", action="append", default=[], metavar="NAME=START:STOP:COUNT", dest="params",
                     help="a plant parameter, or a planner / tracker setting SCOPE.KEY (e.g. "
                          "minsnap.body_rate_max_radps=4:20:5), and its values (repeat for a grid); plant names: "
                          "see `perchbench list`")
    swp.add_argument("--planners", type=_csv_list, default=None, help="comma-separated (default: all)")
    swp.add_argument("--trackers", type=_csv_list, default=None,
                     help="comma-separated (default: every tracker that needs no specific planner)")
    swp.add_argument("--scenario", default=None, help="the scenario the sweep varies (default nominal)")
    _common(swp)

    rep = command("report", help="rebuild summary.md and the figures of a results folder")
    rep.add_argument("dir", type=Path)

    command("list", help="registered planners and trackers, presets, sweepable parameters")

    anim = command("animate", help="a GIF of one traced flight of a results folder (launches 0-3, or all "
                                   "with --save-flights)")
    anim.add_argument("dir", type=Path)
    anim.add_argument("--launch", type=_seed, default=0, metavar="K", help="launch index (default 0)")
    anim.add_argument("--planner", default=None, help="planner of the flight (default: the first traced)")
    anim.add_argument("--tracker", default=None, help="tracker of the flight (default: the first traced)")
    anim.add_argument("--scenario", default=None, help="scenario of the flight (default: the first traced)")
    anim.add_argument("--surface", default=None, metavar="PRESET|FILE",
                      help="the surface to draw (default: the run's, from its config.json)")
    anim.add_argument("--out", type=Path, default=None, metavar="FILE",
                      help="GIF to write (default DIR/animation-<planner>-<tracker>-<scenario>-<launch>.gif)")

    ana = command("analyze", help="margins and Bode plots of a tracker's linearised loops (python-control)")
    ana.add_argument("--tracker", required=True, help="tracker name (pd-geometric, se3)")
    ana.add_argument("--vehicle", default="default", metavar="PRESET|FILE",
                     help="vehicle preset (default, crazyflie) or a TOML file (default: default)")
    ana.add_argument("--scenario", default=None, metavar="NAME|FILE",
                     help="plant scenario: lag, delay, mass/inertia error (default nominal; mismatch with --design)")
    ana.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output folder (default runs/<UTC time>-analyze-<tracker>)")
    ana.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    ana.add_argument("--design", action="store_true",
                     help="derive pd-geometric gains from the design targets and print them as TOML")
    ana.add_argument("--set", action="append", default=[], metavar="NAME.KEY=VALUE", dest="assignments",
                     help="override a tracker parameter, or 'analysis.KEY' (pade_order, zoh) / 'design.KEY' "
                          "(design targets); repeatable")

    ste = command("suite", help="benchmark suites: list them, run one, build the leaderboard")
    ste_sub = ste.add_subparsers(dest="suite_command", parser_class=_Parser)
    ste_sub.add_parser("list", help="the suites, their versions and hashes")
    srun = ste_sub.add_parser("run", help="fly a suite (resumable: run it again to finish it)")
    srun.add_argument("name", help="a suite preset (perchbench suite list) or a suite TOML file")
    srun.add_argument("--planners", type=_csv_list, default=None, help="comma-separated (default: all)")
    srun.add_argument("--trackers", type=_csv_list, default=None,
                      help="comma-separated (default: every tracker that needs no specific planner)")
    srun.add_argument("--out", type=Path, default=None, metavar="DIR", help="suite folder (default runs/suite-<name>)")
    srun.add_argument("--n", type=_positive_int, default=None,
                      help="launches per seed other than the suite's: the run is marked unofficial")
    srun.add_argument("--set", action="append", default=[], metavar="SCOPE.KEY=VALUE", dest="assignments",
                      help="a planner or tracker setting (the rows are marked with the settings' hash); repeatable")
    srun.add_argument("--settings", action="append", default=[], type=Path, metavar="FILE", dest="settings_files",
                      help="a TOML file of planner / tracker settings, as --set; repeatable")
    srun.add_argument("--workers", type=_positive_int, default=None, help="worker processes (default: the cores)")
    srun.add_argument("--executor", choices=("local", "ray"), default="local")
    srun.add_argument("--ray-address", default=None, metavar="ADDR")
    srun.add_argument("--batch-size", type=_positive_int, default=64, metavar="N")
    srun.add_argument("--quiet", action="store_true", help="no progress bars")
    srun.set_defaults(replan=None, replan_latency=None)  # a suite does not replan unless it says so
    srep = ste_sub.add_parser("report", help="the leaderboard of one or more suite runs (merged)")
    srep.add_argument("dirs", type=Path, nargs="+", metavar="DIR")
    srep.add_argument("--out", type=Path, default=None, metavar="DIR",
                      help="where leaderboard.md and leaderboard.csv go (default: the first DIR)")
    srep.add_argument("--markdown", action="store_true", help="print the Markdown only, write nothing")
    stab = ste_sub.add_parser("table", help="the ranked table of a leaderboard.csv as Markdown (the README's), "
                                            "from that file alone")
    stab.add_argument("file", type=Path, metavar="FILE",
                      help="a leaderboard.csv that `suite report` wrote, or the folder holding one")

    tr = command("train", help="train the RL perching policy (needs the 'train' extra: torch)")
    tr.add_argument("--config", default=None, metavar="FILE",
                    help="training config TOML with [env] and [train] tables (default: the committed one)")
    tr.add_argument("--seed", type=_seed, default=0, help="training seed (default 0)")
    tr.add_argument("--steps", type=_positive_int, default=None, metavar="N",
                    help="total vehicle-steps to train for (default: the config's total_steps)")
    tr.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="output folder (default runs/<UTC time>-train)")
    tr.add_argument("--resume", type=Path, default=None, metavar="DIR",
                    help="continue the run in DIR exactly where it stopped")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _train(args) -> int:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise UserInputError("perchbench train needs torch; install the extra: pip install 'perchbench[train]'") from None
    from perchbench.learning.train import main as train_main
    return train_main(args.config, args.seed, args.steps, args.out, args.resume,
                      command=" ".join(["perchbench"] + sys.argv[1:]), progress=not args.quiet)


def _overrides(assignments: list[str]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for text in assignments:
        scope, key, value = parse_assignment(text)
        node = out.setdefault(scope, {})
        *tables, leaf = key.split(".")  # pd-geometric.design.attitude_zeta=0.9: a key of a nested table
        for table in tables:
            node = node.setdefault(table, {})
            if not isinstance(node, dict):
                raise UserInputError(f"--set {text}: '{table}' is a value, not a table")
        node[leaf] = value
    return out


def _run_overrides(args) -> dict[str, dict]:
    """``--settings`` files, then ``--set`` assignments, with ``--replan`` and ``--replan-latency`` as
    ``replan.hz`` and ``replan.latency`` (each later source wins for the same key)."""
    from perchbench.run_spec import merge_overrides

    out: dict[str, dict] = {}
    for path in args.settings_files:
        out = merge_overrides(out, load_settings_file(path))
    out = merge_overrides(out, _overrides(args.assignments))
    flags = {"hz": args.replan, "latency": args.replan_latency}
    for key, value in flags.items():
        if value is not None:
            out.setdefault("replan", {})[key] = value
    return out


def _given(args, planners, trackers, scenarios) -> dict:
    """The run settings the user gave on the command line (None: not given)."""
    return {"planners": planners, "trackers": trackers, "scenarios": scenarios, "n": args.n,
            "seed": args.seed, "launches": args.launches, "vehicle": args.vehicle, "surface": args.surface,
            "save_flights": True if args.save_flights else None, "retime": args.retime,
            "overrides": _run_overrides(args) or None}


def _run(args, planners, trackers, scenarios, extra_config=None, point_overrides=None) -> int:
    from perchbench.harness import Harness, RunSpec, resume_spec
    from perchbench.results import read_results
    from perchbench.reports.markdown import build_report
    from perchbench.reports.tables import format_text_table, summarize, summary_table

    workers = args.workers or os.cpu_count() or 1
    command = " ".join(["perchbench"] + sys.argv[1:])
    if args.resume is not None:
        if args.out is not None and args.out != args.resume:
            raise UserInputError("--resume DIR writes into DIR; leave --out out")
        stored = resume_spec(args.resume, _given(args, planners, trackers, scenarios))
        spec = RunSpec(**stored, out=args.resume, resume=True, workers=workers, progress=not args.quiet,
                       batch_size=args.batch_size, executor=args.executor, ray_address=args.ray_address,
                       command=command, skip_incompatible=args.command != "run")
    else:
        if not planners:
            raise UserInputError("the following argument is required: --planner")
        spec = RunSpec(planners=planners, trackers=trackers or ["pd-geometric"],
                       scenarios=scenarios or ["nominal"], n=args.n or RUN_DEFAULTS["n"],
                       seed=RUN_DEFAULTS["seed"] if args.seed is None else args.seed,
                       launches=args.launches or RUN_DEFAULTS["launches"],
                       vehicle=args.vehicle or RUN_DEFAULTS["vehicle"],
                       surface=args.surface or RUN_DEFAULTS["surface"], out=args.out,
                       save_flights=args.save_flights, force=args.force, overrides=_run_overrides(args),
                       progress=not args.quiet, command=command, skip_incompatible=args.command != "run",
                       workers=workers, extra_config=extra_config or {}, batch_size=args.batch_size,
                       executor=args.executor, ray_address=args.ray_address,
                       retime=args.retime or RUN_DEFAULTS["retime"], point_overrides=point_overrides or {})
    harness = Harness(spec)
    for note in harness.notes:
        sys.stderr.write(f"perchbench: note: {note}\n")
    out = harness.run()
    build_report(out)
    rows = read_results(out / "results.csv")
    print(format_text_table(summary_table(summarize(rows))))
    print(f"\nresults: {out}")
    return 0


def _suite(args) -> int:
    from perchbench.suites import SuiteRun, load_suite, run_suite, suite_presets

    if args.suite_command is None:
        raise UserInputError("suite needs a command: list, run, report or table")
    if args.suite_command == "list":
        for name in suite_presets():
            s = load_suite(name)
            print(f"{s.name}  (hash {s.hash}; n {s.n}, seeds {list(s.seeds)}; scenarios {', '.join(s.scenarios)}; "
                  f"vehicles {', '.join(s.vehicles)}; surfaces {', '.join(s.surfaces)})\n    {s.description}")
        return 0
    if args.suite_command == "table":
        from perchbench.reports.leaderboard import read_leaderboard, results_table

        print(results_table(read_leaderboard(args.file)), end="")
        return 0
    if args.suite_command == "report":
        from perchbench.reports.leaderboard import (build_leaderboard, committed_leaderboard, read_leaderboard,
                                                    results_table, write_leaderboard)

        committed = [committed_leaderboard(d) for d in args.dirs]
        if any(committed):
            if not (args.markdown and len(args.dirs) == 1):
                raise UserInputError(f"{args.dirs[0]} holds a committed leaderboard, not a suite run: render it alone "
                                     f"with `perchbench suite report {args.dirs[0]} --markdown`")
            print(results_table(read_leaderboard(committed[0])), end="")
            return 0
        if args.markdown:
            print(build_leaderboard(args.dirs)[1], end="")
            return 0
        out = args.out or args.dirs[0]
        print(write_leaderboard(args.dirs, out), end="")
        print(f"\nleaderboard: {out / 'leaderboard.md'}, {out / 'leaderboard.csv'}")
        return 0
    from perchbench.registry import default_tracker_names, planner_names
    from perchbench.reports.leaderboard import write_leaderboard

    suite = load_suite(args.name)
    overrides = _run_overrides(args)
    bad = sorted(set(overrides) & {"criteria", "simulation", "replan", "retime"})
    if bad:
        raise UserInputError(f"suite run: --set {bad[0]}.* would change the suite's protocol; only planner and tracker "
                             "settings may be set (a changed protocol is a new suite)")
    run = SuiteRun(suite=suite, planners=args.planners or planner_names(),
                   trackers=args.trackers or default_tracker_names(),
                   out=args.out or Path("runs") / f"suite-{suite.name}", n=args.n, overrides=overrides,
                   workers=args.workers or os.cpu_count() or 1, executor=args.executor, ray_address=args.ray_address,
                   batch_size=args.batch_size, progress=not args.quiet, command=" ".join(["perchbench"] + sys.argv[1:]))
    out = run_suite(run)
    print(write_leaderboard([out], out), end="")
    print(f"\nsuite run: {out}")
    return 0


def _sweep(args, planners, trackers) -> int:
    from perchbench.sweep import parse_param, setting_overrides, sweep_scenarios

    if args.resume is not None:
        return _run(args, planners, trackers, None)
    if not args.params:
        raise UserInputError("sweep needs at least one --param NAME=START:STOP:COUNT")
    from perchbench.problem.scenario import load_scenario
    params = [parse_param(text) for text in args.params]
    base = load_scenario(args.scenario or "nominal")
    scenarios, points = sweep_scenarios(base, params)
    extra = {"sweep": {"base_scenario": base.name, "params": [p.to_dict() for p in params], "points": points}}
    settings = {p["scenario"]: setting_overrides(p["values"]) for p in points}
    return _run(args, planners, trackers, scenarios, extra_config=extra,
                point_overrides={k: v for k, v in settings.items() if v})


def _analyze(args) -> int:
    command = " ".join(["perchbench"] + sys.argv[1:])
    if args.design:
        if args.tracker != "pd-geometric":
            raise UserInputError(f"--design derives pd-geometric gains only, not '{args.tracker}'")
        from perchbench.analysis.report import print_design
        print_design(args.vehicle, args.scenario, _overrides(args.assignments), command)
        return 0
    from perchbench.analysis.report import analyze
    out = analyze(args.tracker, args.vehicle, args.scenario or "nominal", args.out, args.force,
                  _overrides(args.assignments), command)
    print(_margins_text(out / "analysis.md"))
    print(f"\nanalysis: {out / 'analysis.md'}")
    return 0


def _animate(args) -> int:
    if not args.dir.is_dir():
        raise UserInputError(f"results folder not found: {args.dir}")
    from perchbench.results_schema import read_config
    from perchbench.reports.animation import animate, find_flight
    flight = find_flight(args.dir, args.launch, args.planner, args.tracker, args.scenario)
    out = args.out or args.dir / f"animation-{flight.stem}.gif"
    if out.suffix.lower() != ".gif":
        raise UserInputError(f"--out {out}: expected a .gif file")
    from perchbench.problem.surface import Surface, load_surface
    config = read_config(args.dir / "config.json", required=False)
    point = config.get("launch_set", {}).get("target", {}).get("point", [0.0, 0.0, 0.0])
    stored = config.get("surface") or {}
    given = (config.get("spec") or {}).get("surface")
    if args.surface is not None:
        surface = load_surface(args.surface)
    elif "motion" in stored and isinstance(given, str):  # a moving surface: its file, for the motion
        surface = load_surface(given)
    else:
        plate = stored.get("plate_size")
        surface = Surface(str(stored.get("name", "wall")), float(stored.get("incline_deg", 90.0)),
                          float(stored.get("heading_deg", 180.0)), None if plate is None else tuple(plate))
    seed = int(config.get("seed", 0) or 0)
    print(f"animation: {animate(flight, out, point=tuple(point), surface=surface, seed=seed, launch=args.launch)}")
    return 0


def _margins_text(analysis_md: Path) -> str:
    """The margins table of ``analysis.md`` as a terminal table (the main columns)."""
    from perchbench.reports.tables import format_text_table
    text = analysis_md.read_text(encoding="utf-8")
    section = text.split("## Margins", 1)[-1].split("\n## ", 1)[0]
    rows = [[c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]
            for line in section.splitlines() if line.startswith("|") and not line.startswith("|---")]
    keep = [0, 1, 2, 4, 5, 6, 7, 12]  # point, loop, axis, w_c, GM, PM, disk alpha, closed loop
    return format_text_table([[r[i] for i in keep] for r in rows]) if rows else "(no loops)"

def _one_line(err: BaseException) -> str:
    """The message on one line (a file name or a TOML key may hold line breaks)."""
    return " ".join(str(err).split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command in ("run", "compare", "sweep") and argv is None:
        # the perchbench command itself (not a call from Python): before numpy, scipy, CasADi load
        from perchbench.timing import limit_threads_in_environment
        limit_threads_in_environment(1)
    with warnings.catch_warnings():
        warnings.showwarning = _WarningPrinter()
        return _main(parser, args)


class _WarningPrinter:
    """Shows each warning as one line ``perchbench: warning: ...``, once per run (no file paths)."""

    def __init__(self):
        self.seen: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = _one_line(message)
        if text not in self.seen:
            self.seen.add(text)
            sys.stderr.write(f"perchbench: warning: {text}\n")


def _main(parser: argparse.ArgumentParser, args) -> int:
    try:
        if args.command == "list":
            from perchbench.problem.launches import launch_set_presets
            from perchbench.registry import planner_names, tracker_names
            from perchbench.problem.scenario import scenario_presets
            from perchbench.problem.surface import load_surface, surface_presets
            from perchbench.problem.vehicle import vehicle_presets
            print("planners:   " + ", ".join(planner_names()))
            print("trackers:   " + ", ".join(tracker_names()))
            print("scenarios:  " + ", ".join(scenario_presets()))
            print("vehicles:   " + ", ".join(vehicle_presets()))
            print("launch sets: " + ", ".join(launch_set_presets()))
            moving = {name for name in surface_presets() if load_surface(name).moves}
            print("surfaces:   " + ", ".join(f"{name} (moving)" if name in moving else name for name in surface_presets()))
            from perchbench.sweep import SWEEP_PARAMS
            print("sweep --param (plant): " + ", ".join(SWEEP_PARAMS))
            print("sweep --param (settings): SCOPE.KEY, any numeric setting of a planner or tracker of the run "
                  "(e.g. collocation.weight_time, pd-geometric.design.attitude_zeta), and replan_hz")
            return 0
        if args.command == "report":
            from perchbench.reports.markdown import build_report
            if not args.dir.is_dir():
                raise UserInputError(f"results folder not found: {args.dir}")
            print(build_report(args.dir))
            return 0
        if args.command == "analyze":
            return _analyze(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "train":
            return _train(args)
        if args.command == "suite":
            return _suite(args)
        if args.command == "run":
            return _run(args, [args.planner] if args.planner else None, [args.tracker] if args.tracker else None,
                        [args.scenario] if args.scenario else None)
        from perchbench.registry import default_tracker_names, planner_names
        resuming = args.resume is not None
        planners = args.planners or (None if resuming else planner_names())
        trackers = args.trackers or (None if resuming else default_tracker_names())
        if args.command == "sweep":
            return _sweep(args, planners, trackers)
        return _run(args, planners, trackers, args.scenarios)
    except UserInputError as err:
        sys.stderr.write(f"perchbench: error: {_one_line(err)}\n")
        return 2
    except RunFault as err:
        sys.stderr.write(f"perchbench: error: {_one_line(err)}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("perchbench: interrupted; rows written so far are in results.csv\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

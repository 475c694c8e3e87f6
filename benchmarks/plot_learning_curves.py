"""Learning curves of several `perchbench train` runs on one figure (e.g. the paper's algorithm against PPO).

    python benchmarks/plot_learning_curves.py --run "V-trace + hinge=runs/rl-scratch" \
        --run "PPO=runs/rl-ppo" --out docs/rl_vtrace_vs_ppo.png

Each ``--run LABEL=DIR`` reads DIR/log.csv (split at the last "="). Panels: held-out success against vehicle-steps, the same
against wall time, and the training episodes' mean return against vehicle-steps; for surface-conditioned runs
a second row, held-out success per incline against vehicle-steps (up to three runs). Prints, per run, when
held-out success first reached 95 % and its best and final values.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


BY_INCLINE = "eval_success_by_incline"
"""The log column of a surface-conditioned run: ``"incline:rate ..."`` (read into a dict)."""
SMOOTH_EVALUATIONS = 10
"""The per-incline curves are running means over this many evaluations (37 launches per incline each)."""


def read_log(folder: Path) -> list[dict]:
    rows = []
    with open(folder / "log.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            text = row.pop(BY_INCLINE, None) or ""
            out = {k: float(v) if v not in ("", "nan") else math.nan for k, v in row.items()}
            out[BY_INCLINE] = {float(a): float(r) for a, r in (item.split(":") for item in text.split())}
            rows.append(out)
    return rows


WITHIN_MIN = 30
"""The training time the printed summary reads the best held-out success within (min)."""


def _by_incline(row: dict) -> str:
    """``" (0°: 84, 30°: 97, ... %)"`` for a row with per-incline success, else ""."""
    items = row[BY_INCLINE]
    return " (" + ", ".join(f"{a:g}°: {100 * r:.0f}" for a, r in sorted(items.items())) + " %)" if items else ""


def plot_by_incline(ax, label: str, ev: list[dict]) -> None:
    """Held-out success per incline against vehicle-steps (running means of ``SMOOTH_EVALUATIONS``)."""
    inclines = sorted(ev[-1][BY_INCLINE])
    steps = [r["env_steps"] / 1e6 for r in ev]
    for incline in inclines:
        values = [100 * r[BY_INCLINE].get(incline, math.nan) for r in ev]
        smooth = [sum(values[max(0, i - SMOOTH_EVALUATIONS + 1):i + 1]) / len(values[max(0, i - SMOOTH_EVALUATIONS + 1):i + 1])
                  for i in range(len(values))]
        ax.plot(steps, smooth, lw=1.0, label=f"{incline:g}°")
    ax.set_title(f"{label}: held-out perched by incline (mean of {SMOOTH_EVALUATIONS} evaluations)", fontsize=9)
    ax.set_xlabel("vehicle-steps (millions)")
    ax.set_ylabel("held-out perched (%)")
    ax.set_ylim(-2, 102)
    ax.axhline(95, color="grey", lw=0.6, ls="--")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", action="append", required=True, metavar="LABEL=DIR")
    ap.add_argument("--out", default="learning_curves.png")
    args = ap.parse_args()
    runs = []
    for spec in args.run:
        label, _, folder = spec.rpartition("=")  # the last "=": a label may contain one
        log = read_log(Path(folder))
        runs.append((label, log, [r for r in log if not math.isnan(r["eval_success"])]))
    conditioned = [(label, ev) for label, _, ev in runs if ev and ev[-1][BY_INCLINE]]
    rows = 1 + (1 if conditioned else 0)
    fig, axes = plt.subplots(rows, 3, figsize=(14, 3.8 * rows), squeeze=False)
    ax = axes[0]
    for j, (label, ev) in enumerate(conditioned[:3]):
        plot_by_incline(axes[1][j], label, ev)
    for j in range(len(conditioned[:3]), 3 if conditioned else 0):
        axes[1][j].axis("off")
    for label, log, ev in runs:
        steps = [r["env_steps"] / 1e6 for r in ev]
        ax[0].plot(steps, [100 * r["eval_success"] for r in ev], "-", lw=1.2, label=label)
        ax[1].plot([r["wall_s"] / 60 for r in ev], [100 * r["eval_success"] for r in ev], "-", lw=1.2, label=label)
        ax[2].plot([r["env_steps"] / 1e6 for r in log], [r["train_return"] for r in log], lw=0.8, label=label)
        first = next((r for r in ev if r["eval_success"] >= 0.95), None)
        best = max(ev, key=lambda r: r["eval_success"]) if ev else None
        print(f"{label}: first >= 95 % held-out: "
              + (f"iteration {first['iteration']:.0f} ({first['env_steps'] / 1e6:.1f} M steps, {first['wall_s'] / 60:.1f} min)"
                 if first else "never")
              + (f"; best {100 * best['eval_success']:.1f} % at {best['env_steps'] / 1e6:.1f} M steps" if best else "")
              + (f"; final {100 * ev[-1]['eval_success']:.1f} % ({ev[-1]['env_steps'] / 1e6:.1f} M steps, "
                 f"{ev[-1]['wall_s'] / 60:.1f} min)" if ev else ""))
        within = [r for r in ev if r["wall_s"] <= WITHIN_MIN * 60]
        if within:
            early = max(within, key=lambda r: r["eval_success"])
            print(f"  within {WITHIN_MIN} min ({within[-1]['env_steps'] / 1e6:.0f} M steps): best "
                  f"{100 * early['eval_success']:.1f} % at {early['env_steps'] / 1e6:.1f} M steps" + _by_incline(early))
        if best is not None and best[BY_INCLINE]:
            print("  best overall" + _by_incline(best))
    ax[0].set_xlabel("vehicle-steps (millions)")
    ax[1].set_xlabel("training wall time (min)")
    for a in ax[:2]:
        a.set_ylabel("held-out perched (%)")
        a.set_ylim(-2, 102)
        a.axhline(95, color="grey", lw=0.6, ls="--")
    ax[2].set_xlabel("vehicle-steps (millions)")
    ax[2].set_ylabel("mean training episode return")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()

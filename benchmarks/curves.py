"""Training curves of runs side by side: a run's logged iterations (`warpkick.learn`'s metrics.jsonl),
their means over windows of env steps, and one figure of panels, run beside run."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path
from typing import Annotated, TypeVar

import numpy as np
import tyro

T = TypeVar("T")
Repeated = Annotated[T, tyro.conf.UseAppendAction]
"""A CLI option given once per item (`--run A a.jsonl --run B b.jsonl`), not the last one kept."""


@dataclasses.dataclass
class RunsArgs:
    """The command line of a figure of runs side by side: its folder, the runs and the curves' window."""

    out: str
    run: Repeated[list[tuple[str, str]]]
    """NAME METRICS_JSONL, once per run."""
    window: float = 2e6
    """Env steps per curve point."""
LOG_SCALE = ("policy/learning_rate", "loss/value")


def read_metrics(path: str | Path) -> list[dict]:
    """A run's metrics.jsonl (or its gzip, as the results folders keep them)."""
    path = Path(path)
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    rows = [json.loads(line) for line in text.splitlines() if line.strip()]
    if not rows:
        raise ValueError(f"{path} holds no iterations")
    return rows


def windowed(rows: list[dict], key: str, window: float) -> tuple[np.ndarray, np.ndarray]:
    """(window end [env steps], mean of `key` over the iterations in it); windows without it are left out."""
    steps = np.array([r["env_steps"] for r in rows], dtype=float)
    values = np.array([r.get(key, np.nan) for r in rows], dtype=float)
    bins = np.floor((steps - 1) / window).astype(int)
    ends, means = [], []
    for b in np.unique(bins):
        v = values[(bins == b) & np.isfinite(values)]
        if v.size:
            ends.append((b + 1) * window)
            means.append(v.mean())
    return np.array(ends), np.array(means)


def curves_of(runs: dict[str, list[dict]], panels: dict[str, str], window: float) -> dict:
    """Run -> panel title -> [window ends, means] (JSON-ready)."""
    return {name: {title: [list(map(float, a)) for a in windowed(rows, key, window)] for title, key in panels.items()}
            for name, rows in runs.items()}


def window_means(rows: list[dict], panels: dict[str, str], end: float, span: float) -> dict[str, float]:
    """Panel title -> the mean of its metric over the iterations in the `span` env steps ending at `end`
    (panels whose metric the run does not log are left out)."""
    chosen = [r for r in rows if end - span < r["env_steps"] <= end]
    return {title: float(np.nanmean([r.get(key, np.nan) for r in chosen])) for title, key in panels.items()
            if any(key in r for r in chosen)}


def write_curves(out: Path, runs: dict[str, list[dict]], panels: dict[str, str], window: float, title: str,
                 name: str = "runs", lines: dict[str, list[tuple[float, str]]] | None = None) -> None:
    """`out`/curves.json (`{"window_env_steps", name: curves_of(...)}`) and `out`/curves.png."""
    (out / "curves.json").write_text(json.dumps({"window_env_steps": window, name: curves_of(runs, panels, window)})
                                     + "\n")
    plot(runs, panels, window, title, out / "curves.png", lines=lines)


def plot(runs: dict[str, list[dict]], panels: dict[str, str], window: float, title: str, path: Path,
         columns: int = 3, lines: dict[str, list[tuple[float, str]]] | None = None) -> None:
    """One panel per logged metric (title -> key), every run in each; `lines`: panel -> (value, label) of
    each dashed reference line (a limit)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows_of_panels = len(panels) // columns + 1  # at least one slot left for the runs' legend
    fig, axes = plt.subplots(rows_of_panels, columns, figsize=(5 * columns, 3.7 * rows_of_panels), squeeze=False)
    run_handles = []
    for ax, (panel, key) in zip(axes.flat, panels.items()):
        run_handles = []
        for name, rows in runs.items():
            x, y = windowed(rows, key, window)
            run_handles += ax.plot(x / 1e6, y, label=name)
        limits = [ax.axhline(value, color=f"{0.6 * i / max(len(lines[panel]) - 1, 1):.2f}", linestyle="--",
                             linewidth=1, label=label)
                  for i, (value, label) in enumerate((lines or {}).get(panel, []))]
        if limits:
            ax.legend(handles=limits, fontsize=7, loc="upper right")
        ax.set_title(panel)
        ax.set_xlabel("env steps [M]")
        if key in LOG_SCALE:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_axis_off()
    # one legend of the runs, in the first free slot: per-panel legends of many runs hide the curves
    list(axes.flat)[len(panels)].legend(handles=run_handles, loc="upper left", fontsize=9, title="runs")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)

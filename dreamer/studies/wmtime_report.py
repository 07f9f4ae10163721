"""The report of `dreamer.studies.wmtime`: results.csv, tables.md and figures from its rows.

Tables give mean ± std over seeds (n in brackets) of image MSE x 10^3 (pixels in [0, 1])
and reward MSE x 10^3 (per physics step), per task: the open loop against the test repeat
for each training, and the missing-frame errors against the fraction dropped; then paired
differences between lines (the same task, training, seed and test point).
"""
from __future__ import annotations

import pathlib
from typing import Sequence

import numpy as np

from dreamer.common.checkpoint import atomic_write
from dreamer.studies.wmdata import write_csv

SCALE = 1e3  # tables show MSE x 10^3
ORDER = {"gru": 0, "gru_dt": 1, "ode": 2, "copy_last": 3, "mean_image": 4}
INTERVAL_METRICS = (("mse_h1", "one step at the test interval"),
                    ("mse_p24", "24 physics steps ahead"),
                    ("mse_p48", "48 physics steps ahead"),
                    ("reward_mse", "reward per physics step, over the predicted steps"))
GAP_METRICS = (("gap_mse", "at the dropped context frames"),
               ("filter_mse", "over context frames 1.."),
               ("mse_p24", "open loop, 24 physics steps after the context"))


def line_of(row: dict) -> str:
    """A table line's name: the cell and how it was stepped (or bridged)."""
    return row["cell"] if row["mode"] == "-" else f"{row['cell']} ({row['mode']})"


def _sort_key(name: str) -> tuple:
    cell = name.split(" ")[0]
    return (ORDER.get(cell, 9), name)


def cell_text(values: Sequence[float]) -> str:
    values = np.array([v for v in values if v == v], dtype=float) * SCALE  # NaN dropped
    if not len(values):
        return "-"
    if len(values) == 1:
        return f"{values[0]:.3g}"
    return f"{values.mean():.3g} ± {values.std():.2g} ({len(values)})"


def pivot(rows: list[dict], column: str, metric: str, columns: Sequence, label) -> str:
    """A markdown table: one line per `line_of`, one column per value of `column`."""
    lines = {}
    for row in rows:
        lines.setdefault(line_of(row), {}).setdefault(row[column], []).append(row[metric])
    head = "| | " + " | ".join(label(c) for c in columns) + " |"
    out = [head, "|---" * (len(columns) + 1) + "|"]
    for name in sorted(lines, key=_sort_key):
        out.append(f"| {name} | " + " | ".join(cell_text(lines[name].get(c, []))
                                                 for c in columns) + " |")
    return "\n".join(out) + "\n"


def repeat_label(train: str):
    trained = {int(r) for r in train.split("+")}
    def label(repeat: int) -> str:
        if repeat in trained:
            return f"repeat {repeat} (trained)"
        if len(trained) == 1:
            return f"repeat {repeat} (new)"
        inside = min(trained) < repeat < max(trained)
        return f"repeat {repeat} ({'interpolation' if inside else 'extrapolation'})"
    return label


# Paired contrasts (a - b over the same task, training, seed and test point): what the
# interval is worth to a cell, and the ODE against the GRU told the same interval.
INTERVAL_CONTRASTS = (("ode (dt)", "gru_dt (dt)"), ("ode (dt)", "ode (as_trained)"),
                      ("gru_dt (dt)", "gru_dt (as_trained)"), ("ode (dt)", "gru (as_trained)"),
                      ("gru_dt (dt)", "gru (as_trained)"))
GAP_CONTRASTS = (("ode (one_step)", "gru_dt (one_step)"), ("ode (one_step)", "ode (per_frame)"),
                 ("gru_dt (one_step)", "gru_dt (per_frame)"),
                 ("ode (per_frame)", "gru (per_frame)"))


def contrasts(rows: list[dict], pairs: Sequence[tuple[str, str]], column: str, metric: str,
              columns: Sequence, label) -> str:
    """A markdown table of paired differences a - b of `metric` (x 10^3): mean ± std over
    seeds, and in how many seeds a is lower."""
    by = {(line_of(r), r["seed"], r[column]): r[metric] for r in rows}
    out = ["| a - b | " + " | ".join(label(c) for c in columns) + " |",
           "|---" * (len(columns) + 1) + "|"]
    for a, b in pairs:
        cells = []
        for value in columns:
            seeds = sorted({k[1] for k in by if k[0] == a and k[2] == value})
            diffs = np.array([by[(a, s, value)] - by[(b, s, value)] for s in seeds
                              if (b, s, value) in by], float) * SCALE
            if not len(diffs):
                cells.append("-")
                continue
            lower = int((diffs < 0).sum())
            cells.append(f"{diffs.mean():+.3g} ± {diffs.std():.2g} ({lower}/{len(diffs)} lower)")
        if any(cell != "-" for cell in cells):
            out.append(f"| {a} - {b} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def tables(rows: list[dict]) -> str:
    """tables.md: per task, the interval tables of each training, then the gap tables."""
    text = []
    for task in sorted({r["task"] for r in rows}):
        task_rows = [r for r in rows if r["task"] == task]
        text.append(f"## {task}\n")
        for train in sorted({r["train"] for r in task_rows if r["kind"] == "interval"},
                            key=len):
            chosen = [r for r in task_rows if r["kind"] == "interval" and r["train"] == train]
            repeats = sorted({r["test_repeat"] for r in chosen})
            for metric, words in INTERVAL_METRICS:
                text.append(f"### trained at repeat {train.replace('+', ' and ')}: "
                            f"{metric} x 10^3 ({words})\n")
                text.append(pivot(chosen, "test_repeat", metric, repeats,
                                  repeat_label(train)))
            for metric in ("mse_h1", "mse_p24"):
                text.append(f"### trained at repeat {train.replace('+', ' and ')}: paired "
                            f"differences of {metric} x 10^3\n")
                text.append(contrasts(chosen, INTERVAL_CONTRASTS, "test_repeat", metric,
                                      repeats, repeat_label(train)))
        chosen = [r for r in task_rows if r["kind"] == "gap"]
        if chosen:
            drops = sorted({r["drop"] for r in chosen})
            for metric, words in GAP_METRICS:
                text.append(f"### missing frames (trained at repeat 2, test at 2): {metric} "
                            f"x 10^3 ({words})\n")
                text.append(pivot(chosen, "drop", metric, drops,
                                  lambda d: f"{100 * d:.0f} % dropped"))
            for metric in ("gap_mse", "mse_p24"):
                text.append(f"### missing frames: paired differences of {metric} x 10^3\n")
                text.append(contrasts(chosen, GAP_CONTRASTS, "drop", metric, drops,
                                      lambda d: f"{100 * d:.0f} % dropped"))
    return "\n".join(text)


def plot(rows: list[dict], x: str, metric: str, path: pathlib.Path, title: str,
         xlabel: str) -> None:
    """Mean over seeds of `metric` against `x`, a line per `line_of`, a std band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axis = plt.subplots(figsize=(5.5, 3.8))
    names = sorted({line_of(r) for r in rows}, key=_sort_key)
    for index, name in enumerate(names):
        mine = [r for r in rows if line_of(r) == name]
        xs = sorted({r[x] for r in mine})
        values = [np.array([r[metric] for r in mine if r[x] == v], float) * SCALE for v in xs]
        mean = np.array([v.mean() for v in values])
        std = np.array([v.std() for v in values])
        style = "--" if name.split(" ")[0] in ("copy_last", "mean_image") else "-"
        marker = "s" if "as_trained" in name else "o"
        axis.plot(xs, mean, style, marker=marker, color=f"C{index}", label=name)
        axis.fill_between(xs, mean - std, mean + std, color=f"C{index}", alpha=0.15)
    axis.set_xlabel(xlabel)
    axis.set_ylabel(f"{metric} x 10^3")
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def report(rows: list[dict], out: pathlib.Path) -> None:
    """results.csv, tables.md (printed) and the figures into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "results.csv")
    text = tables(rows)
    atomic_write(out / "tables.md", text)
    print(text)
    for task in sorted({r["task"] for r in rows}):
        short = task.removeprefix("dmc_")
        for train in sorted({r["train"] for r in rows if r["task"] == task
                             and r["kind"] == "interval"}):
            chosen = [r for r in rows if r["task"] == task and r["kind"] == "interval"
                      and r["train"] == train]
            name = train.replace("+", "and")
            for metric in ("mse_p24", "mse_h1"):
                plot(chosen, "test_repeat", metric, out / f"{short}_train{name}_{metric}.png",
                     f"{task}, trained at repeat {train.replace('+', ' and ')}: {metric}",
                     "test action repeat")
        chosen = [r for r in rows if r["task"] == task and r["kind"] == "gap"]
        if chosen:
            for metric in ("gap_mse", "mse_p24"):
                plot(chosen, "drop", metric, out / f"{short}_gaps_{metric}.png",
                     f"{task}, missing frames: {metric}", "fraction of context frames dropped")

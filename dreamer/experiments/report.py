"""Table-1 style report of a sweep: eval return at a step, mean +- std over seeds, and curves.

    python -m dreamer.experiments.report runs/table1 --out results/ [--step 200000]

Reads every run folder below the root (one with `config.yaml` and `metrics.jsonl`), takes
each run's evaluation at `--step` (the last one at or before it, within one `eval_every`),
and writes `table.md`, `table.csv`, `holds.md` and `curves.png` to `--out`. std is over
seeds (ddof 0). `holds.md` is the hold rule per run (`dreamer.experiments.holds`): does the mean of its last three
evaluations (up to `--step`) reach `--hold` (0.8) of its best evaluation? Beside it, the
noise floor: the ratio a flat curve at the run's last-three level would have, given the run's
own evaluation noise (std over its episodes), since the best of many noisy evaluations lies
above the level the curve holds, and the chance that such a flat curve passes the rule
(flat passes). A run that holds with a best under `--rise` (1.25) times its
first evaluation is marked flat: the rule passes a run that never rose (a locked one).
The paper's reported 200k values (`dreamer/experiments/data/paper_table1.csv`) appear as markers, and
DreamerV1's published scores (`dreamer/experiments/data/dreamerv1_scores.csv`: ~100k, 500k, 1M env steps)
as black diamonds and, where one lies within a factor 1.25 of `--step`, a table row.
Published learning curves of state tasks (MBPO's Hopper, `data/mbpo_hopper.csv`; Spinning
Up's SAC on Hopper and HalfCheetah, `data/spinningup_sac.csv`) are grey lines with std bands.
Runs of the state variants on gym_* tasks (the paper's model-free half) get a second table
in `table.md` in the paper's layout (TD3, SAC, AE-SAC, NODA-SAC x InvertedPendulum,
HalfCheetah, Hopper, Ant, then any other gym task), each cell beside the paper's value
(`dreamer/experiments/data/paper_table1_mf.csv`), which also marks the curves.
`--keep-runs` copies each run's small files (`config.yaml`, `metrics.jsonl` gzipped, `done.json`; not
checkpoints or event files) into `<out>/runs` in the same layout: the report can be rebuilt
from that copy alone, and a sweep over it skips the finished runs.
"""
from __future__ import annotations

import argparse
import csv
import itertools
import pathlib
import sys
from collections import defaultdict
from typing import Sequence

import numpy as np

from dreamer import registry
from dreamer.common.checkpoint import atomic_write
from dreamer.common.logger import zip_metrics
from dreamer.experiments.holds import holds_table
from dreamer.experiments.runs import RunCurve, load_runs

PAPER = pathlib.Path(__file__).resolve().parent / "data" / "paper_table1.csv"
PAPER_MF = PAPER.with_name("paper_table1_mf.csv")
DREAMERV1 = PAPER.with_name("dreamerv1_scores.csv")  # published at ~100k, 500k, 1M env steps
PUBLISHED_CURVES = {"MBPO": PAPER.with_name("mbpo_hopper.csv"),  # learning curves, state tasks
                    "Spinning Up SAC": PAPER.with_name("spinningup_sac.csv")}
VARIANT_NAMES = {v: registry.label(v) for v in registry.PIXEL_VARIANTS}
MF_NAMES = {**{v: registry.label(v) for v in registry.STATE_VARIANTS},
            "sb3_sac": "SB3 SAC", "sb3_td3": "SB3 TD3"}  # sb3_*: bench/sb3_compare.py
MF_TASKS = {"gym_inverted_pendulum": "InvertedPendulum", "gym_half_cheetah": "HalfCheetah",
            "gym_hopper": "Hopper", "gym_ant": "Ant", "gym_pendulum": "Pendulum"}


def summarise(runs: list[RunCurve], step: int) -> tuple[dict, list[str]]:
    """{task: {variant: (mean, std, n)}} at `step`, and what was left out and why."""
    values: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    left_out = []
    for run in runs:
        value = run.at(step)
        if value is None:
            last = int(run.steps[-1]) if len(run.steps) else None
            left_out.append(f"{run.task}/{run.variant}/s{run.seed}: no eval at step {step} "
                            f"(last eval: {last})")
            continue
        values[run.task][run.variant].append(value)
    table = {task: {variant: (float(np.mean(v)), float(np.std(v)), len(v))
                    for variant, v in by_variant.items()} for task, by_variant in values.items()}
    return table, left_out


def paper_values(path: pathlib.Path = PAPER) -> dict[tuple[str, str], tuple[float, float]]:
    with open(path) as f:
        return {(r["task"], r["variant"]): (float(r["mean"]), float(r["std"]))
                for r in csv.DictReader(f)}


def published_scores(path: pathlib.Path = DREAMERV1) -> dict[str, list[tuple[int, float]]]:
    """DreamerV1's published scores: {task: [(env step, mean over seeds), ...]}."""
    scores: dict[str, list[tuple[int, float]]] = defaultdict(list)
    with open(path) as f:
        for row in csv.DictReader(f):
            scores[row["task"]].append((int(row["step"]), float(row["mean"])))
    return dict(scores)


def published_curves(paths: dict[str, pathlib.Path] | None = None
                     ) -> dict[str, list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]]:
    """Published learning curves: {task: [(label, env steps, mean, std), ...]}. Each file has
    the columns task, env, env_steps, mean, std; lines starting with # give its source."""
    curves: dict[str, list] = defaultdict(list)
    for name, path in (PUBLISHED_CURVES if paths is None else paths).items():
        with open(path) as f:
            rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
        for task in dict.fromkeys(r["task"] for r in rows):
            mine = [r for r in rows if r["task"] == task]
            curves[task].append((f"{name}, published ({mine[0]['env']})",
                                 *(np.array([float(r[k]) for r in mine])
                                   for k in ("env_steps", "mean", "std"))))
    return dict(curves)


def published_near(task: str, step: int, scores: dict | None = None) -> tuple[int, float] | None:
    """DreamerV1's published (step, score) for `task` within a factor 1.25 of `step`."""
    near = [(s, m) for s, m in (published_scores() if scores is None else scores).get(task, [])
            if step / 1.25 <= s <= step * 1.25]
    return min(near, key=lambda p: abs(p[0] - step)) if near else None


def _steps(step: int) -> str:
    return f"{step / 1e6:g}M" if step >= 1_000_000 else f"{step // 1000}k"


def mf_table(table: dict, step: int) -> str:
    """The model-free half in the paper's layout: variants x tasks, ours beside the paper's."""
    paper = paper_values(PAPER_MF)
    tasks = sorted(table, key=lambda t: list(MF_TASKS).index(t) if t in MF_TASKS else 99)
    variants = [v for v in MF_NAMES if any(v in table[t] for t in tasks)]
    variants += sorted({v for t in tasks for v in table[t]} - set(variants))
    lines = [f"Model-free (state) tasks: eval return at {step} env steps, mean ± std over "
             f"seeds (n = seeds); [paper, 200k, 4 seeds]", "",
             "| variant | " + " | ".join(MF_TASKS.get(t, t) for t in tasks) + " |",
             "|---" * (len(tasks) + 1) + "|"]
    for variant in variants:
        cells = []
        for task in tasks:
            ref = paper.get((task, variant))
            ref_text = f" [{ref[0]:.1f} ± {ref[1]:.1f}]" if ref else ""
            if variant not in table[task]:
                cells.append("–" + ref_text)
                continue
            mean, std, n = table[task][variant]
            cell = f"{mean:.1f} ± {std:.1f} (n={n})"
            best = max(m for m, _, _ in table[task].values())
            cells.append((f"**{cell}**" if mean == best else cell) + ref_text)
        lines.append(f"| {MF_NAMES.get(variant, variant)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(table: dict, step: int, out: pathlib.Path) -> str:
    """table.csv (one row per task and variant) and table.md (variants x tasks, best bold)."""
    everything, table = table, {t: v for t, v in table.items() if t not in MF_TASKS}
    state = {t: v for t, v in everything.items() if t in MF_TASKS}
    tasks = sorted(everything)
    variants = sorted({v for by_variant in table.values() for v in by_variant},
                      key=lambda v: list(VARIANT_NAMES).index(v) if v in VARIANT_NAMES else 99)
    with open(out / "table.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "variant", "step", "mean", "std", "seeds"])
        for task in tasks:
            for variant, (mean, std, n) in everything[task].items():
                writer.writerow([task, variant, step, f"{mean:.1f}", f"{std:.1f}", n])
    tasks = sorted(table)
    lines = [f"Eval return at {step} env steps, mean ± std over seeds (n = seeds)", "",
             "| variant | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for variant in variants:
        cells = []
        for task in tasks:
            if variant not in table[task]:
                cells.append("–")
                continue
            mean, std, n = table[task][variant]
            cell = f"{mean:.1f} ± {std:.1f} (n={n})"
            best = max(m for m, _, _ in table[task].values())
            cells.append(f"**{cell}**" if mean == best else cell)
        lines.append(f"| {VARIANT_NAMES.get(variant, variant)} | " + " | ".join(cells) + " |")
    scores = published_scores()
    published = {task: published_near(task, step, scores) for task in tasks}
    if any(published.values()):
        lines.append("| DreamerV1, published (scores.json) | " + " | ".join(
            f"{p[1]:.1f} (at {_steps(p[0])})" if p else "–" for p in published.values()) + " |")
    text = "\n".join(lines) + "\n" if tasks else ""
    if state:
        text += ("\n" if text else "") + mf_table(state, step)
    (out / "table.md").write_text(text)
    return text


def plot_curves(runs: list[RunCurve], out: pathlib.Path) -> pathlib.Path:
    """One panel per task, one line per variant: mean over the seeds that reached each step,
    with a std band; solid while all seeds are in, dotted (n in the legend) after. A variant
    has one colour in every panel; returns `out / "curves.png"`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r.task for r in runs})
    paper = {**paper_values(), **paper_values(PAPER_MF)}
    scores = published_scores()
    reference_curves = published_curves()
    colors = {v: f"C{i}" for i, v in enumerate(sorted({r.variant for r in runs}))}
    figure, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.5), squeeze=False)
    for axis, task in zip(axes[0], tasks):
        by_variant: dict[str, list[RunCurve]] = defaultdict(list)
        for run in runs:
            if run.task == task and len(run.steps):
                by_variant[run.variant].append(run)
        for variant, curves in sorted(by_variant.items()):
            color = colors[variant]
            steps = np.unique(np.concatenate([c.steps for c in curves]))
            stats = [[c.returns[c.steps == s][0] for c in curves if s in c.steps] for s in steps]
            mean = np.array([np.mean(v) for v in stats])
            std = np.array([np.std(v) for v in stats])
            count = np.array([len(v) for v in stats])  # seeds that reached each step
            name = VARIANT_NAMES.get(variant, MF_NAMES.get(variant, variant))
            full = count == len(curves)  # solid while every seed is in the mean
            last = int(np.nonzero(full)[0].max()) + 1 if full.any() else 0
            axis.plot(steps[:last], mean[:last], color=color,
                      label=f"{name} (n = {len(curves)} seeds)")
            if last < len(steps):  # dotted where fewer seeds have reached the step
                axis.plot(steps[max(last - 1, 0):], mean[max(last - 1, 0):], color=color,
                          linestyle=":", label=f"{name} (n = {count[last:].min()}-"
                                               f"{count[last:].max()} after {steps[last - 1] if last else 0:,})")
            axis.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2)
            if (task, variant) in paper:
                value, spread = paper[(task, variant)]
                axis.errorbar([200_000], [value], yerr=[spread], color=color, marker="*",
                              markersize=10, capsize=3, linestyle="none")
        reach = max((r.steps.max() for r in runs if r.task == task and len(r.steps)), default=0)
        published = [(s, m) for s, m in scores.get(task, []) if s <= reach * 1.05]
        if published:
            axis.plot(*zip(*published), color="black", marker="D", linestyle="none",
                      label="DreamerV1, published")
        for style, (label, steps, mean, std) in zip(itertools.cycle(("--", "-.", ":")),
                                                     reference_curves.get(task, [])):
            shown = steps <= reach * 1.05
            axis.plot(steps[shown], mean[shown], color="gray", linestyle=style, label=label)
            axis.fill_between(steps[shown], (mean - std)[shown], (mean + std)[shown],
                              color="gray", alpha=0.1)
        axis.set_title(task)
        axis.set_xlabel("env steps")
        axis.set_ylabel("eval return")
        axis.legend(fontsize=7)
    figure.suptitle("Eval return, mean ± std over seeds\nstars: the NODA paper's Table 1 (200k)\n"
                    "diamonds: DreamerV1, published; grey: published curves", fontsize=8)
    figure.tight_layout()
    path = out / "curves.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


KEPT_FILES = ("config.yaml", "metrics.jsonl", "done.json", "final_eval.json")


def keep_runs(root: pathlib.Path, dest: pathlib.Path) -> int:
    """Copy every run's `KEPT_FILES` below `root` to the same place below `dest` (each file
    written atomically); returns the number of runs copied."""
    count = 0
    for config in sorted(root.rglob("config.yaml")):
        run = config.parent
        target = dest / run.relative_to(root)
        if target.resolve() == run.resolve():
            continue
        target.mkdir(parents=True, exist_ok=True)
        for name in KEPT_FILES:
            if name == "metrics.jsonl" and (run / name).exists():  # kept gzipped
                atomic_write(target / "metrics.jsonl.gz", zip_metrics((run / name).read_bytes()))
            elif (run / name).exists():
                atomic_write(target / name, (run / name).read_bytes())
            elif (run / f"{name}.gz").exists():
                atomic_write(target / f"{name}.gz", (run / f"{name}.gz").read_bytes())
        count += 1
    return count


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"))
    parser.add_argument("--step", type=int, default=None,
                        help="env step of the table (default: the largest evaluated step)")
    parser.add_argument("--hold", type=float, default=0.8,
                        help="holds.md: the fraction of its best a run's last three evals must reach")
    parser.add_argument("--rise", type=float, default=1.25,
                        help="holds.md: a held run whose best is under this times its first "
                             "eval is marked flat (it never learned)")
    parser.add_argument("--keep-runs", action="store_true",
                        help="also copy each run's config, metrics and done.json to <out>/runs")
    args = parser.parse_args(argv)
    if not 0.0 < args.hold <= 1.0:
        parser.error(f"--hold {args.hold}: must be in (0, 1]")
    if not args.rise >= 1.0:
        parser.error(f"--rise {args.rise}: must be >= 1")
    runs = load_runs(args.root)
    if not runs:
        print(f"error: no runs (config.yaml + metrics.jsonl) under {args.root}", file=sys.stderr)
        return 2
    step = args.step or int(max((r.steps[-1] for r in runs if len(r.steps)), default=0))
    table, left_out = summarise(runs, step)
    args.out.mkdir(parents=True, exist_ok=True)
    print(write_tables(table, step, args.out))
    holds = holds_table(runs, step, args.hold, args.rise)
    (args.out / "holds.md").write_text(holds)
    print(holds)
    print(f"curves: {plot_curves(runs, args.out)}")
    for line in left_out:
        print(f"left out: {line}")
    if args.keep_runs:
        print(f"kept {keep_runs(args.root, args.out / 'runs')} runs' files in {args.out / 'runs'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

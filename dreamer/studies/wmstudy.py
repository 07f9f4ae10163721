"""World-model study: offline dynamics learning from random-policy pixel episodes.

    python -m dreamer.studies.wmstudy --task dmc_pendulum_swingup --cells gru ode ode_hamiltonian \
        --train-episodes 5 10 20 40 --seeds 0 1 2 --out results/wm/
    ... --deter 16 32 64 128 200          # latent-size sweep (ode_hamiltonian: --dof K ...)
    ... --transfer-from dmc_cartpole_balance --task dmc_cartpole_swingup   # transfer
    ... --batch_size 8                    # any other config key, as in train.py
    python -m dreamer.studies.wmstudy --merge results/wm/a results/wm/b:ode+noda_authors --out results/wm/all

Only the world model (encoder, RSSM with the chosen cell, decoder, reward head) is trained,
for `--updates` updates on the first N training episodes. It is evaluated on a test split
collected with other seeds: open-loop image MSE (pixels in [0, 1], mean per frame) at
horizons 1, 5, 15, 45 after 5 context frames, reward MSE over the predicted steps, the
posterior KL, the parameter count and the training time. Writes results.csv, results.md and
PNG plots to --out. Datasets are cached under --cache and reused.
"""
from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys
from typing import Any, Sequence

import numpy as np
import torch

from dreamer import config as configuration
from dreamer.common.torch_setup import resolve_device
from dreamer.common.memory import keep_freed_memory
from dreamer.common.checkpoint import atomic_write
from dreamer.pixel.offline import to_device, train_world_model
from dreamer.pixel.world_model import WorldModel, preprocess
from dreamer.studies.wmdata import eval_windows, load_dataset, write_csv
from models.rssm import gaussian_kl

HORIZONS = (1, 5, 15, 45)
CONTEXT = 5
BASELINES = ("copy_last", "mean_image")  # see baseline_errors


def prediction_errors(pred_image: torch.Tensor, true_image: torch.Tensor,
                      pred_reward: torch.Tensor, true_reward: torch.Tensor,
                      context: int = CONTEXT, horizons: Sequence[int] = HORIZONS) -> dict[str, float]:
    """Images [W, T, 3, 64, 64] in [-0.5, 0.5], rewards [W, T]; predictions start at `context`.

    mse_h{h}: mean squared pixel error of the h-th predicted frame (pixels in [0, 1]);
    reward_mse: over all predicted steps.
    """
    per_frame = (pred_image - true_image).square().mean((-3, -2, -1)).mean(0)  # [T]
    out = {f"mse_h{h}": float(per_frame[context + h - 1]) for h in horizons}
    out["reward_mse"] = float((pred_reward - true_reward)[:, context:].square().mean())
    return out


@torch.no_grad()
def evaluate(model: WorldModel, windows: dict[str, torch.Tensor]) -> dict[str, float]:
    pred_image, pred_reward = model.predict(windows, CONTEXT)
    metrics = prediction_errors(pred_image, preprocess(windows["image"]), pred_reward,
                                windows["reward"])
    post, prior = model.rssm.observe(model.encoder(preprocess(windows["image"])), windows["action"])
    metrics["kl"] = float(gaussian_kl(post, prior).mean())
    return metrics


def baseline_errors(train: list[dict], windows: dict[str, torch.Tensor]) -> dict[str, dict]:
    """Errors of two models that learn no dynamics, the bar a world model must clear:
    `copy_last` repeats the last context frame, `mean_image` predicts the training
    episodes' mean frame; both predict the mean training reward."""
    truth = preprocess(windows["image"])
    mean_reward = float(np.mean([e["reward"][1:].mean() for e in train]))
    reward = torch.full_like(windows["reward"], mean_reward)
    mean_image = preprocess(torch.from_numpy(np.mean([e["image"].mean(0) for e in train], 0)).float())
    predictions = {"copy_last": truth[:, CONTEXT - 1:CONTEXT].expand_as(truth),
                   "mean_image": mean_image.to(truth.device).expand_as(truth)}
    return {name: {**prediction_errors(image, truth, reward, windows["reward"]),
                   "kl": float("nan")} for name, image in predictions.items()}


def make_config(args: argparse.Namespace, cell: str, task: str, **overrides: Any) -> Any:
    return configuration.compose(args.configs, cell,
                                 {**args.overrides, "task": task, **overrides})


def write_markdown(rows: list[dict], group: Sequence[str], path: pathlib.Path) -> str:
    """Mean +- std over seeds per group, for each error metric."""
    metrics = [m for m in [f"mse_h{h}" for h in HORIZONS] + ["reward_mse", "kl", "params",
                                                            "train_seconds"] if m in rows[0]]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[g] for g in group), []).append(row)
    lines = ["| " + " | ".join(group) + " | seeds | " + " | ".join(metrics) + " |",
             "|---" * (len(group) + 1 + len(metrics)) + "|"]
    for key, members in groups.items():
        cells = []
        for metric in metrics:
            values = np.array([m[metric] for m in members], dtype=float)
            cells.append(f"{values.mean():.4g} ± {values.std():.2g}")
        lines.append("| " + " | ".join(map(str, key)) + f" | {len(members)} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    atomic_write(path, text)
    return text


def plot_lines(rows: list[dict], x: str, y: str, line: str, path: pathlib.Path, title: str) -> None:
    """Mean over seeds of `y` against `x`, one line per value of `line`, with a std band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axis = plt.subplots(figsize=(5, 3.5))
    for index, name in enumerate(dict.fromkeys(r[line] for r in rows)):
        xs = sorted({r[x] for r in rows if r[line] == name})
        values = [[r[y] for r in rows if r[line] == name and r[x] == v] for v in xs]
        mean, std = np.array([np.mean(v) for v in values]), np.array([np.std(v) for v in values])
        axis.plot(xs, mean, marker="o", color=f"C{index}", label=str(name))
        axis.fill_between(xs, mean - std, mean + std, color=f"C{index}", alpha=0.2)
    axis.set_xlabel(x)
    axis.set_ylabel(y)
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def settings_of(args: argparse.Namespace) -> str:
    """What besides (cell, size, N, seed) determines a row: rows of other settings differ."""
    return (f"task={args.task} updates={args.updates} test_episodes={args.test_episodes} "
            f"configs={' '.join(args.configs)} overrides={sorted(args.overrides.items())}")


def sweep_rows(args: argparse.Namespace, device: torch.device) -> list[dict]:
    """One row per (cell, latent size, N, seed) on args.task, and the baselines' rows.

    Each trained row is saved at once as `--out/rows/<cell>_<key><size>_n<N>_s<seed>.json`
    (atomically) and reused by a rerun with the same settings, so a study survives a crash
    and can be split over processes (e.g. one per cell) that share `--out`. Returns every
    row in `--out/rows` of these settings, so the last process reports on all of them.
    """
    folder, settings = args.out / "rows", settings_of(args)
    folder.mkdir(parents=True, exist_ok=True)
    base = make_config(args, "gru", args.task)
    train = load_dataset(base, args.cache, "train", max(args.train_episodes))
    windows = to_device(eval_windows(load_dataset(base, args.cache, "test", args.test_episodes),
                                     CONTEXT + max(HORIZONS)), device)
    action_dim = train[0]["action"].shape[-1]
    sizes = [("deter", d) for d in args.deter] if args.deter else [("deter", base.deter)]
    for cell in args.cells:
        use_dof = args.dof and cell == "ode_hamiltonian"
        for key, size in [("ode_dof", k) for k in args.dof] if use_dof else sizes:
            config = make_config(args, cell, args.task, **{key: size})
            for count in args.train_episodes:
                for seed in args.seeds:
                    path = folder / f"{cell}_{key}{size}_n{count}_s{seed}.json"
                    if path.exists() and json.loads(path.read_text())["settings"] == settings:
                        continue
                    model, seconds = train_world_model(config, train[:count], args.updates, seed,
                                                       device, action_dim,
                                                       label=f"{cell} N={count} seed={seed}")
                    row = {"task": args.task, "cell": cell, "latent": model.rssm.deter_size,
                           "train_episodes": count, "seed": seed, **evaluate(model, windows),
                           "params": sum(p.numel() for p in model.parameters()),
                           "train_seconds": seconds}
                    print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                    for k, v in row.items()), flush=True)
                    atomic_write(path, json.dumps({**row, "settings": settings}))
    rows = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    rows = [{k: v for k, v in row.items() if k != "settings"} for row in rows
            if row["settings"] == settings]
    for count in args.train_episodes:  # one row per N: they are deterministic
        for name, errors in baseline_errors(train[:count], windows).items():
            rows.append({"task": args.task, "cell": name, "latent": 0, "train_episodes": count,
                         "seed": 0, **errors, "params": 0, "train_seconds": 0.0})
    return rows


def transfer_rows(args: argparse.Namespace, device: torch.device) -> list[dict]:
    """Error on task B over updates: from scratch vs starting from task A's parts."""
    rows = []
    for cell in args.cells:
        source_config = make_config(args, cell, args.transfer_from)
        target_config = make_config(args, cell, args.task)
        source = load_dataset(source_config, args.cache, "train", max(args.train_episodes))
        target = load_dataset(target_config, args.cache, "train", min(args.train_episodes))
        windows = to_device(eval_windows(load_dataset(target_config, args.cache, "test",
                                                      args.test_episodes), CONTEXT + max(HORIZONS)), device)
        action_dim = target[0]["action"].shape[-1]
        for seed in args.seeds:
            pretrained, _ = train_world_model(source_config, source, args.updates, seed, device, action_dim)
            for start, parts in (("scratch", ()), ("transfer", tuple(args.transfer_parts))):
                def probe(model: WorldModel, update: int) -> None:
                    rows.append({"cell": cell, "start": start, "seed": seed, "update": update,
                                 **evaluate(model, windows)})
                train_world_model(target_config, target, args.updates, seed, device, action_dim,
                                  pretrained, parts, probe, max(1, args.updates // 5))
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="dmc_pendulum_swingup")
    parser.add_argument("--cells", nargs="+", default=["gru", "ode", "ode_hamiltonian"],
                        choices=configuration.PIXEL_VARIANTS)
    parser.add_argument("--train-episodes", nargs="+", type=int, default=[5, 10, 20, 40])
    parser.add_argument("--test-episodes", type=int, default=5)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--updates", type=int, default=500)
    parser.add_argument("--configs", nargs="+", default=["defaults", "cpu"])
    parser.add_argument("--deter", nargs="+", type=int, default=[], help="latent-size sweep")
    parser.add_argument("--dof", nargs="+", type=int, default=[], help="ode_hamiltonian: K values")
    parser.add_argument("--transfer-from", default=None, help="source task of a transfer study")
    parser.add_argument("--transfer-parts", nargs="+", default=["rssm.cell"],
                        help="submodules copied from the source model (e.g. rssm.cell encoder)")
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("data/wm_cache"))
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/wm"))
    parser.add_argument("--device", default="auto")
    parser.add_argument("--merge", nargs="+", default=None, metavar="DIR[:LABEL]",
                        help="one table and plots in --out from these study folders' rows")
    args, rest = parser.parse_known_args(argv)
    if args.merge:
        try:
            rows = merged_rows(args.merge)
        except configuration.ConfigError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        report(rows, args.out, str(rows[0].get("task", args.task)))
        return 0
    try:
        args.overrides = configuration.parse_overrides(rest, configuration.load_blocks()["defaults"])
        device = resolve_device(args.device)
        config = make_config(args, "gru", args.task)
    except (configuration.ConfigError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if config.keep_freed_memory:
        keep_freed_memory()
    torch.set_flush_denormal(bool(config.flush_denormal))
    args.out.mkdir(parents=True, exist_ok=True)
    if args.transfer_from:
        rows = transfer_rows(args, device)
        write_csv(rows, args.out / "transfer.csv")
        for cell in args.cells:
            cell_rows = [r for r in rows if r["cell"] == cell]
            plot_lines(cell_rows, "update", "mse_h15", "start", args.out / f"transfer_{cell}.png",
                       f"{args.transfer_from} -> {args.task}, {cell}: open-loop MSE at h=15")
        print(write_markdown([r for r in rows if r["update"] == args.updates], ["cell", "start"],
                             args.out / "transfer.md"))
        return 0
    report(sweep_rows(args, device), args.out, args.task)
    return 0


def report(rows: list[dict], out: pathlib.Path, task: str) -> None:
    """results.csv, results.md (printed) and the plots of a study's rows into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "results.csv")
    group = ["cell", "latent", "train_episodes"]
    print(write_markdown(rows, group, out / "results.md"))
    plot_lines(rows, "train_episodes", "mse_h15", "cell", out / "error_vs_data.png",
               f"{task}: open-loop MSE at h=15 vs training episodes")
    largest = max(r["train_episodes"] for r in rows)
    horizon_rows = [{"cell": r["cell"], "seed": r["seed"], "horizon": h, "mse": r[f"mse_h{h}"]}
                    for r in rows if r["train_episodes"] == largest for h in HORIZONS]
    plot_lines(horizon_rows, "horizon", "mse", "cell", out / "error_vs_horizon.png",
               f"{task}: open-loop MSE vs horizon ({largest} episodes)")
    model_rows = [r for r in rows if r["cell"] not in BASELINES]
    if len({r["latent"] for r in model_rows}) > 1:
        plot_lines(model_rows, "latent", "mse_h15", "cell", out / "error_vs_latent.png",
                   f"{task}: open-loop MSE at h=15 vs latent size")


def _number(text: str) -> Any:
    """A CSV cell back as int, float or str."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def merged_rows(specs: Sequence[str]) -> list[dict]:
    """The rows of several study folders as one study: each spec is DIR or DIR:LABEL, and
    with a LABEL the folder's model rows are named LABEL (two settings of one cell, e.g.
    `ode` with and without `noda_authors`, get their own lines). Every folder must hold rows
    of one setting; the baselines (the same for a task and N) come from the first folder's
    results.csv."""
    rows: list[dict] = []
    baselines: list[dict] = []
    for index, spec in enumerate(specs):
        name, _, label = spec.partition(":")
        folder = pathlib.Path(name)
        saved = [json.loads(p.read_text()) for p in sorted((folder / "rows").glob("*.json"))]
        if not saved:
            raise configuration.ConfigError(f"--merge {spec}: no study rows in {folder / 'rows'}")
        if len({row["settings"] for row in saved}) > 1:
            raise configuration.ConfigError(f"--merge {spec}: {folder / 'rows'} holds rows of "
                                            "several settings; give each setting its own --out")
        rows += [{**{k: v for k, v in row.items() if k != "settings"},
                  "cell": label or row["cell"]} for row in saved]
        if index == 0 and (folder / "results.csv").exists():
            with open(folder / "results.csv", newline="") as file:
                baselines = [{k: _number(v) for k, v in row.items()}
                             for row in csv.DictReader(file) if row["cell"] in BASELINES]
    return rows + baselines


if __name__ == "__main__":
    sys.exit(main())

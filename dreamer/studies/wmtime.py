"""World models at other control intervals and through missing frames (gru, gru_dt, ode).

    python -m dreamer.studies.wmtime --task dmc_cartpole_swingup --seeds 0 1 2 --updates 600 \
        --out results/time_aware --batch_size 8     # any config key, as in train.py
    python -m dreamer.studies.wmtime --report-only --out results/time_aware

Offline, on random-policy pixel episodes (cached as .npz by `dreamer.studies.wmdata`'s
`load_dataset`, one folder per task and repeat), each cell's world model is trained twice,
at the configs' `action_repeat` (2: the unit of dt) on the same physical time of data:
  train "2": `--episodes` episodes at repeat 2 only;
  train "1+4": half as many episodes at repeat 1 and half at repeat 4 (dt 0.5 and 2).
Tested open loop (`dreamer.studies.time_eval.interval_errors`) on test episodes (other env
seeds) at repeats 1, 2, 3, 4 (train "2") and 1, 2 (interpolation), 4, 8 (extrapolation)
(train "1+4"). Modes: `dt`, the cell stepping over dt = repeat / 2 (the ODE integrates over
tau x dt, `gru_dt` is told dt); `as_trained`, every step taken as one training interval
(the plain GRU's only mode; for ode and gru_dt trained at 2, the ablation that shows what
being given the interval is worth). Missing frames: train "2" models on repeat-2 test
windows with 0, 10, 30, 50 % of the context frames dropped (`time_eval.gap_errors`;
bridges `per_frame` for every cell, `one_step` for ode and gru_dt). `copy_last` and
`mean_image` rows at every point.

With `--pretrain U`, every model's encoder and decoder start from those of one gru world
model trained U updates on the train "2" episodes (seed PERCEPTION_SEED, saved beside the
models): a shared perception warm start, so that a short training is spent on the dynamics
(from scratch, a few hundred updates learn little more than the background).

Each trained model's rows are saved at once as `--out/rows/<task>_<train>_<cell>_s<seed>.json`
(atomically) and reused by a rerun with the same settings, so a study survives a crash and
can run as one process per task sharing `--out`. The report (`dreamer.studies.wmtime_report`)
reads every saved row of these settings: results.csv, tables.md, figures.
"""
from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
from typing import Any, Sequence

import numpy as np
import torch

from dreamer import config as configuration
from dreamer.common.checkpoint import atomic_write
from dreamer.common.memory import keep_freed_memory
from dreamer.common.torch_setup import resolve_device
from dreamer.pixel.offline import to_device, train_world_model
from dreamer.pixel.world_model import WorldModel
from dreamer.studies import time_eval
from dreamer.studies.wmdata import eval_windows, load_dataset

CELLS = ("gru", "gru_dt", "ode")
TRAININGS = {"2": (2,), "1+4": (1, 4)}  # train name -> repeats, equal physical time each
TESTS = {"2": (1, 2, 3, 4), "1+4": (1, 2, 4, 8)}
INTERVAL_CONTEXT = 5
GAP_CONTEXT = 20  # a longer context: room for gaps
DROPS = (0.0, 0.1, 0.3, 0.5)
GAP_SEED = 7  # the drop masks: the same for every model
PERCEPTION = ("encoder", "decoder")  # what `--pretrain` warm-starts
PERCEPTION_SEED = 100  # the warm start's seed: apart from the models' seeds
EVAL_SEED = 11  # the RSSM's samples in every evaluation: the same draws for every line, so
                # that paired differences hold no sampling noise of their own


def modes(cell: str, train: str) -> tuple[str, ...]:
    """How a cell is stepped at a test interval (see the module docstring)."""
    if cell == "gru":
        return ("as_trained",)
    return ("dt", "as_trained") if train == "2" else ("dt",)


def bridges(cell: str) -> tuple[str, ...]:
    return ("per_frame",) if cell == "gru" else time_eval.BRIDGES


def settings_of(args: argparse.Namespace) -> str:
    """What besides (task, train, cell, seed) determines a row."""
    return (f"updates={args.updates} pretrain={args.pretrain} episodes={args.episodes} "
            f"test_episodes={args.test_episodes} "
            f"windows={args.windows} configs={' '.join(args.configs)} "
            f"overrides={sorted(args.overrides.items())}")


def config_for(args: argparse.Namespace, cell: str, **overrides: Any) -> Any:
    return configuration.compose(args.configs, cell, {**args.overrides, "task": args.task,
                                                      **overrides})


def dataset(args: argparse.Namespace, split: str, repeat: int, count: int) -> list[dict]:
    """`count` random-policy episodes of the split at `repeat` (cached, recorded repeat)."""
    config = config_for(args, "gru", action_repeat=repeat)
    episodes = load_dataset(config, args.cache, split, count)
    return [{**e, "repeat": np.full(len(e["reward"]), repeat, np.int32)} for e in episodes]


def test_windows(args: argparse.Namespace, repeat: int, context: int, device: torch.device
                 ) -> dict[str, torch.Tensor]:
    """Up to `--windows` windows of the repeat's test episodes, long enough for the
    largest physical horizon."""
    episodes = dataset(args, "test", repeat, args.test_episodes)
    windows = eval_windows([{k: v for k, v in e.items() if k != "repeat"} for e in episodes],
                           time_eval.window_length(context, repeat))
    return to_device(time_eval.pick_windows(windows, args.windows), device)


def model_rows(args: argparse.Namespace, model: WorldModel, cell: str, train: str,
               tests: dict[int, dict], gaps: dict[str, Any], base: dict) -> list[dict]:
    """Every evaluation row of one trained model."""
    action_repeat = model.action_repeat
    rows = []
    for repeat in TESTS[train]:
        for mode in modes(cell, train):
            dt = repeat / action_repeat if mode == "dt" else None
            torch.manual_seed(EVAL_SEED)
            rows.append({**base, "kind": "interval", "mode": mode, "test_repeat": repeat,
                         "dt": repeat / action_repeat if mode == "dt" else 1.0,
                         **time_eval.interval_errors(model, tests[repeat], repeat, dt,
                                                     INTERVAL_CONTEXT)})
    if train == "2":
        for drop, kept in gaps["masks"].items():
            for bridge in bridges(cell):
                torch.manual_seed(EVAL_SEED)
                rows.append({**base, "kind": "gap", "mode": bridge, "drop": drop,
                             **time_eval.gap_errors(model, gaps["windows"], kept, bridge,
                                                    GAP_CONTEXT, action_repeat)})
    return rows


def baseline_rows(args: argparse.Namespace, train_sets: dict[str, list[dict]],
                  tests: dict[str, dict[int, dict]], gaps: dict[str, Any]) -> list[dict]:
    """copy_last and mean_image at every test point (deterministic: seed 0 only)."""
    rows = []
    for train, episodes in train_sets.items():
        mean_image, mean_rate = time_eval.training_means(episodes)
        for repeat in TESTS[train]:
            errors = time_eval.baseline_interval_errors(mean_image, mean_rate,
                                                        tests[train][repeat], repeat,
                                                        INTERVAL_CONTEXT)
            for name, values in errors.items():
                rows.append({"task": args.task, "train": train, "cell": name, "seed": 0,
                             "kind": "interval", "mode": "-", "test_repeat": repeat,
                             "dt": float("nan"), **values})
        if train == "2":
            for drop, kept in gaps["masks"].items():
                errors = time_eval.baseline_gap_errors(mean_image, mean_rate, gaps["windows"],
                                                       kept, GAP_CONTEXT, 2)
                for name, values in errors.items():
                    rows.append({"task": args.task, "train": train, "cell": name, "seed": 0,
                                 "kind": "gap", "mode": "-", "drop": drop, **values})
    return rows


def study_rows(args: argparse.Namespace, device: torch.device) -> list[dict]:
    """Train and evaluate every (train, cell, seed) of args.task not saved yet; return the
    task's model rows of these settings and its baselines' rows."""
    folder, settings = args.out / "rows", settings_of(args)
    folder.mkdir(parents=True, exist_ok=True)
    half = max(1, args.episodes // 2)
    train_sets = {"2": dataset(args, "train", 2, args.episodes),
                  "1+4": dataset(args, "train", 1, half) + dataset(args, "train", 4, half)}
    tests = {train: {r: test_windows(args, r, INTERVAL_CONTEXT, device) for r in repeats}
             for train, repeats in TESTS.items()}
    gap_windows = to_device(time_eval.pick_windows(eval_windows(
        [{k: v for k, v in e.items() if k != "repeat"}
         for e in dataset(args, "test", 2, args.test_episodes)],
        time_eval.window_length(GAP_CONTEXT, 2)), args.windows), device)
    count = len(gap_windows["reward"])
    gaps = {"windows": gap_windows,
            "masks": {drop: torch.from_numpy(time_eval.drop_masks(count, GAP_CONTEXT, drop,
                                                                   GAP_SEED)).to(device)
                      for drop in DROPS}}
    perception = None
    if args.pretrain:  # one perception warm start per task, shared by every cell and seed
        perception, _ = trained_model(args, "gru", train_sets["2"], PERCEPTION_SEED, device,
                                      args.models / f"{args.task}_perception.pt", settings,
                                      f"{args.task} perception (gru, train 2)", args.pretrain)
    for seed in args.seeds:  # seeds outermost: a cut-off study has whole seeds
        for train in args.trains:
            for cell in args.cells:
                name = f"{args.task}_{train.replace('+', 'and')}_{cell}_s{seed}"
                path = folder / f"{name}.json"
                if (not args.reevaluate and path.exists()
                        and json.loads(path.read_text())["settings"] == settings):
                    continue
                model, seconds = trained_model(args, cell, train_sets[train], seed, device,
                                               args.models / f"{name}.pt", settings,
                                               f"{args.task} train {train} {cell} seed={seed}",
                                               perception=perception)
                base = {"task": args.task, "train": train, "cell": cell, "seed": seed,
                        "params": sum(p.numel() for p in model.parameters()),
                        "train_seconds": seconds}
                rows = model_rows(args, model, cell, train, tests[train], gaps, base)
                atomic_write(path, json.dumps({"settings": settings, "rows": rows}))
                print(f"saved {path.name} ({seconds:.0f} s of training)", flush=True)
    baselines = baseline_rows(args, train_sets, tests, gaps)
    atomic_write(folder / f"{args.task}_baselines.json",
                 json.dumps({"settings": settings, "rows": baselines}))
    return saved_rows(args.out, settings)


def trained_model(args: argparse.Namespace, cell: str, episodes: list[dict], seed: int,
                  device: torch.device, path: pathlib.Path, settings: str, label: str,
                  updates: int | None = None, perception: WorldModel | None = None
                  ) -> tuple[WorldModel, float]:
    """The world model of (cell, training set, seed): trained `updates` (default
    `--updates`), its encoder and decoder starting from `perception`'s if given, then saved
    to `path` (atomically, with its settings); or loaded from `path` if saved with these
    settings (`--reevaluate` evaluates anew without training anew)."""
    config = config_for(args, cell)
    action_dim = episodes[0]["action"].shape[-1]
    if path.exists():
        saved = torch.load(path, map_location=device, weights_only=True)
        if saved["settings"] == settings:
            model = WorldModel(config, action_dim).to(device)
            model.load_state_dict(saved["networks"])
            return model.eval(), float(saved["train_seconds"])
    model, seconds = train_world_model(config, episodes, updates or args.updates, seed, device,
                                       action_dim, perception, PERCEPTION if perception else (),
                                       label=label)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save({"settings": settings, "networks": model.state_dict(),
                "train_seconds": seconds}, buffer)
    atomic_write(path, buffer.getvalue())
    return model.eval(), seconds


def saved_rows(out: pathlib.Path, settings: str | None = None) -> list[dict]:
    """Every row saved under `out/rows` (of `settings`, or of the one setting there is)."""
    saved = [json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))]
    found = {s["settings"] for s in saved}
    if settings is None and len(found) > 1:
        raise configuration.ConfigError(f"{out / 'rows'} holds rows of {len(found)} settings; "
                                        "give each setting its own --out")
    return [row for s in saved if settings is None or s["settings"] == settings
            for row in s["rows"]]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="dmc_cartpole_swingup")
    parser.add_argument("--cells", nargs="+", default=list(CELLS), choices=CELLS)
    parser.add_argument("--trains", nargs="+", default=list(TRAININGS), choices=list(TRAININGS))
    parser.add_argument("--episodes", type=int, default=10,
                        help="training episodes at repeat 2 (train 1+4: half at 1, half at 4)")
    parser.add_argument("--test-episodes", type=int, default=5)
    parser.add_argument("--windows", type=int, default=32, help="test windows per repeat")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--updates", type=int, default=600)
    parser.add_argument("--pretrain", type=int, default=0,
                        help="updates of a gru world model (train 2) whose encoder and decoder "
                             "every model starts from (0: none)")
    parser.add_argument("--configs", nargs="+", default=["defaults", "cpu"])
    parser.add_argument("--cache", type=pathlib.Path, default=pathlib.Path("data/wm_cache"))
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/time_aware"))
    parser.add_argument("--models", type=pathlib.Path, default=pathlib.Path("data/wmtime_models"),
                        help="trained world models, kept for --reevaluate")
    parser.add_argument("--reevaluate", action="store_true",
                        help="evaluate anew (saved models are loaded, not retrained)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--report-only", action="store_true",
                        help="no training: the report from the rows saved under --out")
    args, rest = parser.parse_known_args(argv)
    from dreamer.studies.wmtime_report import report
    if args.report_only:
        try:
            rows = saved_rows(args.out)
        except configuration.ConfigError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        if not rows:
            print(f"error: no saved rows under {args.out / 'rows'}", file=sys.stderr)
            return 2
        report(rows, args.out)
        return 0
    for name, values in (("--updates", [args.updates]), ("--episodes", [args.episodes]),
                         ("--test-episodes", [args.test_episodes]), ("--windows", [args.windows]),
                         ("--threads", [args.threads])):
        if min(values) < 1:
            print(f"error: {name} {values[0]} must be >= 1", file=sys.stderr)
            return 2
    if args.pretrain < 0:
        print(f"error: --pretrain {args.pretrain} must be >= 0 (0: no warm start)",
              file=sys.stderr)
        return 2
    try:
        args.overrides = configuration.parse_overrides(rest, configuration.load_blocks()["defaults"])
        device = resolve_device(args.device)
        config = config_for(args, "ode")
        for repeat in {r for t in TESTS.values() for r in t}:  # every dataset's config
            config_for(args, "gru", action_repeat=repeat)
    except (configuration.ConfigError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if config.action_repeat != 2:
        print(f"error: action_repeat={config.action_repeat}: the study's unit of time is "
              f"repeat 2 (its trainings and tests are named by it); use 2", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    if config.keep_freed_memory:
        keep_freed_memory()
    torch.set_flush_denormal(bool(config.flush_denormal))
    rows = study_rows(args, device)
    report(rows, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluating a world model in time: open-loop prediction at another control interval, and
filtering through missing frames. The library of `dreamer.studies.wmtime`.

Shapes: W windows of T steps; images uint8 [W, T, 3, 64, 64] (errors on pixels in [0, 1],
mean per frame), actions [W, T, A], rewards [W, T] (a step's reward: the sum over its
physics steps). Intervals dt are in training intervals (a step at repeat r: r /
action_repeat). Times called physical are in physics steps (env steps).

Open loop (`interval_errors`): filter `context` frames, predict the rest from the actions.
Errors at equal physical times compare across repeats: `mse_p{P}` is the predicted frame P
physics steps after the last context frame (step P / r at repeat r), `mse_h1` the first
predicted step (one step of the new interval), `mse_mean` the mean over the predicted
steps. Rewards compare per physics step: the truth reward / r, the model's head / the
training repeat (the head predicts the reward per training interval, whatever the mode).

Missing frames (`gap_errors`): some context frames are dropped (`drop_masks`); the filter
bridges each gap with the prior. `per_frame`: one prior step per missing frame, with its
action (any cell). `one_step`: one step over the whole gap, dt = the gap's length, the
action held at the gap's mean (a continuous-time cell's bridge: the ODE integrates over
the gap; `gru_dt` is told its length); a dropped frame's prediction is the one step of dt =
its distance from the last frame seen. Errors: `filter_mse` over the context frames after
the first, `gap_mse` over the dropped ones, and the open loop after the context.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from dreamer.pixel.world_model import WorldModel, preprocess
from models.rssm import State, gaussian_kl, stack_states

PHYSICAL = (24, 48)  # physics steps ahead: multiples of every repeat tested (1, 2, 3, 4, 8)
BRIDGES = ("per_frame", "one_step")


def window_length(context: int, repeat: int, physical: int = max(PHYSICAL)) -> int:
    """Steps of a window at `repeat`: `context`, then `physical` physics steps ahead."""
    if physical % repeat:
        raise ValueError(f"physical horizon {physical} is not a multiple of repeat {repeat}")
    return context + physical // repeat


def pick_windows(windows: dict[str, np.ndarray], count: int) -> dict[str, np.ndarray]:
    """At most `count` windows, evenly spaced over those given (all test episodes)."""
    total = len(windows["reward"])
    picks = np.unique(np.linspace(0, total - 1, min(count, total)).round().astype(int))
    return {k: v[picks] for k, v in windows.items()}


def frame_errors(pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Images [W, T, 3, 64, 64] in [-0.5, 0.5] -> squared error per frame [W, T]."""
    return (pred - truth).square().mean((-3, -2, -1))


def open_loop_metrics(per_frame: torch.Tensor, reward_error: torch.Tensor, context: int,
                      repeat: int) -> dict[str, float]:
    """per_frame [T] (mean over windows) and reward_error [W, T] (squared, per physics
    step) -> mse_h1, mse_p{P}, mse_mean and reward_mse over the predicted steps."""
    out = {"mse_h1": float(per_frame[context])}
    out.update({f"mse_p{p}": float(per_frame[context + p // repeat - 1]) for p in PHYSICAL})
    out["mse_mean"] = float(per_frame[context:].mean())
    out["reward_mse"] = float(reward_error[:, context:].mean())
    return out


@torch.no_grad()
def interval_errors(model: WorldModel, windows: dict[str, torch.Tensor], repeat: int,
                    dt: float | None, context: int) -> dict[str, float]:
    """Open-loop errors on windows collected at `repeat`, the model stepping over `dt`
    training intervals per step (None: as trained, no interval given), and the posterior
    KL over the windows filtered at that interval (how far the prior's one step is off)."""
    batch = dict(windows)
    if dt is not None:
        batch["dt"] = torch.full_like(windows["reward"], float(dt))
    pred_image, pred_reward = model.predict(batch, context)
    truth = preprocess(windows["image"])
    per_frame = frame_errors(pred_image, truth).mean(0)
    rate = pred_reward / (dt or 1.0) / model.action_repeat  # per physics step
    reward_error = (rate - windows["reward"] / repeat).square()
    metrics = open_loop_metrics(per_frame, reward_error, context, repeat)
    embed = model.encoder(truth)
    post, prior = model.rssm.observe(embed, windows["action"], dt=batch.get("dt"))
    metrics["kl"] = float(gaussian_kl(post, prior).mean())
    return metrics


def baseline_interval_errors(mean_image: torch.Tensor, mean_rate: float,
                             windows: dict[str, torch.Tensor], repeat: int, context: int
                             ) -> dict[str, dict[str, float]]:
    """The no-dynamics bars at `repeat`: `copy_last` repeats the last context frame,
    `mean_image` predicts the training frames' mean [3, 64, 64] (in [-0.5, 0.5]); both
    predict the training reward per physics step `mean_rate`."""
    truth = preprocess(windows["image"])
    reward_error = (mean_rate - windows["reward"] / repeat).square()
    predictions = {"copy_last": truth[:, context - 1:context].expand_as(truth),
                   "mean_image": mean_image.to(truth.device).expand_as(truth)}
    return {name: {**open_loop_metrics(frame_errors(image, truth).mean(0), reward_error,
                                       context, repeat), "kl": float("nan")}
            for name, image in predictions.items()}


def drop_masks(windows: int, context: int, fraction: float, seed: int) -> np.ndarray:
    """kept [windows, context] bool: round(fraction x (context - 1)) of frames 1 ..
    context - 1 dropped per window, at random (seeded); frame 0 is always kept."""
    rng = np.random.default_rng(seed)
    kept = np.ones((windows, context), bool)
    dropped = int(round(fraction * (context - 1)))
    for row in kept:
        row[1 + rng.choice(context - 1, dropped, replace=False)] = False
    return kept


def _where(mask: torch.Tensor, a: State, b: State) -> State:
    """Per window [W]: a where mask, else b."""
    return State(*(torch.where(mask[:, None], x, y) for x, y in zip(a, b)))


@torch.no_grad()
def filter_with_gaps(model: WorldModel, image: torch.Tensor, action: torch.Tensor,
                     kept: torch.Tensor, bridge: str, dt_unit: float | None = None) -> State:
    """The filter's state at each of T frames [W, T, ...] when only the frames `kept`
    [W, T] (bool; frame 0 kept) are seen: the posterior at kept frames, the bridged prior at
    dropped ones (`bridge`, see the module docstring). `dt_unit`: the interval of one step
    (None: the training interval; `one_step` steps over gap x dt_unit)."""
    if bridge not in BRIDGES:
        raise ValueError(f"unknown bridge {bridge!r}; allowed: {', '.join(BRIDGES)}")
    rssm, count, steps = model.rssm, image.shape[0], image.shape[1]
    embed = model.encoder(preprocess(image))
    state = rssm.initial(count, image.device)
    unit = None if dt_unit is None else torch.full((count,), float(dt_unit), device=image.device)
    if bridge == "per_frame":
        states = []
        for t in range(steps):
            post = rssm.obs_step(state, action[:, t], embed[:, t], unit)
            state = post if t == 0 else _where(kept[:, t], post,
                                               rssm.img_step(state, action[:, t], unit))
            states.append(state)
        return stack_states(states)
    cumulative = torch.cumsum(action, 1)  # mean action over (last, t]: a difference of sums
    last_state = rssm.obs_step(state, action[:, 0], embed[:, 0], unit)
    last = torch.zeros(count, dtype=torch.long, device=image.device)
    states = [last_state]
    rows = torch.arange(count, device=image.device)
    for t in range(1, steps):
        gap = (t - last).float()
        mean_action = (cumulative[:, t] - cumulative[rows, last]) / gap[:, None]
        dt = gap * (1.0 if dt_unit is None else float(dt_unit))
        post = rssm.obs_step(last_state, mean_action, embed[:, t], dt)
        prior = rssm.img_step(last_state, mean_action, dt)
        states.append(_where(kept[:, t], post, prior))
        last_state = _where(kept[:, t], post, last_state)
        last = torch.where(kept[:, t], torch.full_like(last, t), last)
    return stack_states(states)


@torch.no_grad()
def gap_errors(model: WorldModel, windows: dict[str, torch.Tensor], kept: torch.Tensor,
               bridge: str, context: int, repeat: int, dt_unit: float | None = None
               ) -> dict[str, float]:
    """Filtering errors over the `context` frames with `kept` [W, context] seen, then the
    open loop from the last context state over the rest of the windows."""
    image, action = windows["image"], windows["action"]
    states = filter_with_gaps(model, image[:, :context], action[:, :context], kept, bridge,
                              dt_unit)
    start = states.map(lambda x: x[:, -1])
    unit = None if dt_unit is None else torch.full_like(windows["reward"][:, context:],
                                                       float(dt_unit))
    prior = model.rssm.imagine(action[:, context:], start, dt=unit)
    feat = torch.cat([model.rssm.feat(states), model.rssm.feat(prior)], 1)
    truth = preprocess(image)
    errors = frame_errors(model.decoder(feat).float(), truth)  # [W, T]
    rate = model.reward(feat).float() / model.action_repeat  # per physics step
    reward_error = (rate - windows["reward"] / repeat).square()
    return {**gap_summary(errors, kept, context),
            **open_loop_metrics(errors.mean(0), reward_error, context, repeat)}


def gap_summary(errors: torch.Tensor, kept: torch.Tensor, context: int) -> dict[str, float]:
    """filter_mse over context frames 1.. and gap_mse over the dropped ones (NaN if none)."""
    inside = errors[:, 1:context]
    dropped = ~kept[:, 1:context]
    gap = float(inside[dropped].mean()) if bool(dropped.any()) else float("nan")
    return {"filter_mse": float(inside.mean()), "gap_mse": gap}


def baseline_gap_errors(mean_image: torch.Tensor, mean_rate: float,
                        windows: dict[str, torch.Tensor], kept: torch.Tensor, context: int,
                        repeat: int) -> dict[str, dict[str, float]]:
    """`copy_last`: each frame predicted as the last frame seen (itself where kept), the
    open loop as the last frame seen in the context; `mean_image`: the training mean."""
    truth = preprocess(windows["image"])
    count, steps = truth.shape[:2]
    seen = torch.arange(context, device=truth.device).expand(count, context)
    seen = torch.where(kept, seen, torch.zeros_like(seen)).cummax(1).values  # last kept index
    index = torch.cat([seen, seen[:, -1:].expand(count, steps - context)], 1)
    copy = truth[torch.arange(count, device=truth.device)[:, None], index]
    reward_error = (mean_rate - windows["reward"] / repeat).square()
    out = {}
    for name, image in (("copy_last", copy),
                        ("mean_image", mean_image.to(truth.device).expand_as(truth))):
        errors = frame_errors(image, truth)
        out[name] = {**gap_summary(errors, kept, context),
                     **open_loop_metrics(errors.mean(0), reward_error, context, repeat)}
    return out


def training_means(episodes: Sequence[dict[str, np.ndarray]]) -> tuple[torch.Tensor, float]:
    """The training frames' mean image [3, 64, 64] in [-0.5, 0.5] and mean reward per
    physics step (each episode's rewards over its recorded repeat, 1 if none)."""
    image = np.mean([e["image"].mean(0) for e in episodes], 0)
    rates = [e["reward"][1:] / (e["repeat"][1:] if "repeat" in e else 1) for e in episodes]
    return preprocess(torch.from_numpy(image).float()), float(np.mean(np.concatenate(rates)))

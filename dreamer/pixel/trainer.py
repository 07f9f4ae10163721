"""The training loop: prefill, then alternate training phases, evaluation and collection.

Everything happens at episode boundaries, so a checkpoint never holds a half episode.
The replay on disk is the record of collected env steps: on restart, `step` is read from
it, and the updates and evaluations that the schedule owes at that step are run (so a
checkpoint older than the replay catches up instead of losing work).

Episodes are collected at the `train_repeats` in turn (the next one is picked by the number
of stored episodes, so a resume continues the cycle) and evaluated at `eval_repeat`; the
agent filters at each episode's interval (dt = repeat / action_repeat).
"""
from __future__ import annotations

import json
import pathlib
import sys
import time
from typing import Any

import numpy as np
import torch

from dreamer.common import checkpoint
from dreamer import config as configuration
from dreamer.common.torch_setup import NonFiniteError, resolve_device, slow_bf16_warning
from dreamer.pixel.agent import Dreamer, actor_lr_at
from dreamer.pixel.behavior import imagine_ahead
from envs.wrappers import set_action_repeat
from dreamer.common.crashpoints import crashpoint
from dreamer.common.memory import keep_freed_memory
from dreamer.common.logger import LoggedRun
from dreamer.pixel.replay import REPEAT, Replay, episode_frames
from dreamer.pixel.rollout import Policy, actor_policy, return_to_go, run_episode
from envs import make_env


def eval_rule(config: Any) -> str:
    """The evaluation action rule of a run, in words (logged and printed)."""
    if config.eval_action == "sample_mode":
        return f"sample_mode: the most likely of {config.eval_mode_samples} draws (DreamerV1)"
    return "tanh_mean: tanh of the action mean"


def updates_due(config: Any, step: int) -> int:
    """Updates the schedule owes by env step `step`: pretrain after the prefill, then
    `train_steps` every `train_every` env steps."""
    if step < config.prefill or config.train_steps == 0:
        return 0
    return config.pretrain + (step - config.prefill) // config.train_every * config.train_steps


class Trainer(LoggedRun):
    """Owns the envs, the agent, the replay and the logger of one run in `logdir`."""

    def __init__(self, config: Any, logdir: pathlib.Path) -> None:
        self.config, self.logdir = config, pathlib.Path(logdir)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.device = resolve_device(config.device)
        if config.keep_freed_memory:
            keep_freed_memory()
        torch.set_flush_denormal(bool(config.flush_denormal))
        self.env = make_env(config, config.seed)
        self.eval_env = make_env(config, config.seed + 10_000)
        self.repeats = configuration.training_repeats(config)
        if config.eval_repeat and config.eval_repeat != config.action_repeat:
            set_action_repeat(self.eval_env, config.eval_repeat, config.time_limit)
        self.env.reset()  # renders once: a broken GL setup fails here, before any write
        self.agent = Dreamer(config, self.env.action_dim, self.device)  # also before any write
        config["precision"] = self.agent.precision  # auto resolved: config.yaml says what ran
        if warning := slow_bf16_warning(config.precision, self.device):
            print(warning, file=sys.stderr)
        self.logdir.mkdir(parents=True, exist_ok=True)
        configuration.save(config, self.logdir / "config.yaml")
        self.replay = Replay(self.logdir / "replay", config.replay_ram_steps,
                             config.action_repeat)
        self.prepare_collection()
        self.counters = {"updates": 0, "last_eval": 0, "last_log": 0, "last_video": 0,
                         "last_checkpoint": 0}
        saved = checkpoint.load(self.logdir / "checkpoint.pt")
        if saved is not None:
            try:
                self.agent.load_training_state(saved["agent"])
            except RuntimeError as error:  # saved by other network code
                raise configuration.ConfigError(
                    f"{self.logdir / 'checkpoint.pt'} does not fit this code's networks "
                    f"({str(error).splitlines()[0]}); use another --logdir") from None
            self.counters.update(saved["counters"])
            checkpoint.restore_rngs(saved["rngs"], self.rng, self.envs())
        self.step = self.replay.total_frames
        self.apply_actor_lr()
        # Rows up to the checkpoint's step were logged before it was saved: keep them (a
        # finished run extended to more steps keeps its last evaluation). Rows after it came
        # from networks the resume discards, and the work they logged is redone: drop them.
        logger_step = self.counters["last_checkpoint"] + 1 if saved is not None else self.step
        self.start_logging(logger_step, self.step if saved is not None or self.step else None,
                           eval_rule(config))

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> None:
        config = self.config
        while self.step < config.steps:
            if self.step < config.prefill:
                self.collect(self.random_policy)
                continue
            self.train_phase()
            if self.step - self.counters["last_eval"] >= config.eval_every:
                self.evaluate()
            if self.step - self.counters["last_checkpoint"] >= config.checkpoint_every:
                self.save()
            self.collect(self.agent_policy(explore=True))
        self.train_phase()
        if self.counters["last_eval"] < self.step:
            self.evaluate()
        self.save()
        self.logger.close()
        checkpoint.atomic_write(self.logdir / "done.json",  # tells sweeps the run is finished
                                json.dumps({"step": self.step, "updates": self.counters["updates"]}))

    def collect(self, policy: Policy) -> None:
        start = time.time()
        episode = run_episode(self.env, policy)
        steps = episode_frames(episode, self.config.action_repeat)
        self._returns["collect_fps"] = steps / max(time.time() - start, 1e-9)
        crashpoint("collect")
        self.replay.add(episode)
        self.prepare_collection()
        self.step += steps
        self._returns["train_return"] = float(episode["reward"].sum())
        self._returns["train_length"] = float(len(episode["reward"]) - 1)
        self.log_if_due()

    def prepare_collection(self) -> None:
        """Set the training env to the repeat of the next episode: the `train_repeats` in
        turn, by the number of episodes stored (a no-op at a single repeat)."""
        repeat = self.repeats[self.replay.total_episodes % len(self.repeats)]
        if self.env.action_repeat != repeat:
            set_action_repeat(self.env, repeat, self.config.time_limit)

    def interval(self, repeat: int) -> float | None:
        """dt of a step at action repeat `repeat`, in training intervals (None: 1)."""
        action_repeat = self.config.action_repeat
        return None if repeat == action_repeat else repeat / action_repeat

    def train_phase(self) -> None:
        """Run the updates the schedule owes now; log their mean metrics at this step."""
        start, metrics = time.time(), []
        fresh = ({**self.fresh_model_losses(), **self.value_against_returns()}
                 if self.counters["updates"] < updates_due(self.config, self.step) else {})
        self.apply_actor_lr()
        while self.counters["updates"] < updates_due(self.config, self.step):
            metrics.append(self.agent.update(self.sample_batch()))
            self.counters["updates"] += 1
            crashpoint("update")
            if self.agent.nonfinite_updates >= self.config.max_nonfinite:
                raise NonFiniteError(
                    f"{self.agent.nonfinite_updates} consecutive updates had non-finite "
                    f"losses or gradients (max_nonfinite={self.config.max_nonfinite}); the "
                    f"last checkpoint (step {self.counters['last_checkpoint']}) is intact")
        if metrics:
            names = list(metrics[0])
            means = torch.stack([torch.stack([m[n].float() for n in names]) for m in metrics]).mean(0)
            row = dict(zip(names, means.tolist()))
            row["updates"] = self.counters["updates"]
            row["actor_lr"] = self.agent.optimizers["actor"].param_groups[0]["lr"]
            row["updates_per_second"] = len(metrics) / max(time.time() - start, 1e-9)
            row["nonfinite_updates"] = self.agent.nonfinite_updates
            self.logger.scalars(self.step, {**row, **fresh})

    def apply_actor_lr(self) -> None:
        """The actor's learning rate that the schedule (`actor_lr_at`) gives this env step."""
        self.agent.set_learning_rate("actor", actor_lr_at(self.config, self.step))

    @torch.no_grad()
    def fresh_model_losses(self) -> dict[str, float]:
        """The world model's losses on the newest episode, before it is trained on: against
        the same losses on replay batches, a gap shows the model failing on what the
        current policy does (`fresh_*` in the logs)."""
        config = self.config
        batch = self.replay.sample(config.batch_size, config.batch_length, self.rng, window=1)
        batch = {k: torch.from_numpy(v).to(self.device) for k, v in batch.items()}
        with self.agent.autocast():
            _, _, metrics = self.agent.world_model.loss(batch)
        return {f"fresh_{name}": float(metrics[name])
                for name in ("image_loss", "reward_loss", "kl")}

    @torch.no_grad()
    def value_against_returns(self, episode: dict[str, np.ndarray] | None = None,
                              context: int = 5) -> dict[str, float]:
        """The value net on an episode's posterior states (default: the newest in replay, an
        exploring one) against the discounted return that episode really got from there
        (`value_mc_*` in the logs): a growing positive gap is value over-estimation. The
        value estimates the actor's return without exploration noise, so on a noisy
        episode part of the gap is the noise's cost; `evaluate` logs the mean of the same
        over its episodes (`eval_value_mc_*`), which have no noise. States whose remaining
        horizon leaves more than 5% of the return's weight unseen (gamma^(L - t) > 0.05) and
        the first `context` (the filter's warm-up) are left out.

        The same states tell where a gap comes from: `reward_mc_bias` is the reward head on
        them less the reward each came with (the model's price of what was seen), and
        `imag_mc_bias` the discounted reward the model imagines over the next `horizon`
        steps from each under the actor less what the episode got over those steps (the
        price of what the policy does next, open loop). The actor's draws are taken on a
        forked RNG: the run's random stream is the same with or without this diagnostic."""
        config = self.config
        episode = self.replay.episodes[-1] if episode is None else episode
        # states 1..L with the rewards they came with: a state's own reward counts in its
        # value, as in imagination's lambda-return (value[t] ~ reward[t] + gamma value[t + 1])
        reward = episode["reward"][1:]
        # an episode at another repeat: its steps last dt training intervals (gamma^dt each)
        dt = self.interval(int(episode[REPEAT][-1])) if REPEAT in episode else None
        gamma, length = float(config.gamma) ** (dt or 1), len(reward)
        last = length - int(np.ceil(np.log(0.05) / np.log(gamma))) if gamma < 1 else length
        last = min(last, length - self.agent.behavior.horizon)  # room for the imagined steps
        if last <= context:
            return {}
        model = self.agent.world_model
        behavior = self.agent.behavior
        with self.agent.autocast():
            post = model.observe_episode(episode)
            feat = model.rssm.feat(post)[0, 1:][context:last]
            value = behavior.value(feat).float().cpu().numpy()
            priced = model.reward(feat).float().cpu().numpy() * (dt or 1)  # per step
            start = post.map(lambda x: x[0, 1:][context:last])
            with torch.random.fork_rng(devices=[]):
                imagined = imagine_ahead(model.rssm, behavior.actor, start, behavior.horizon,
                                         dt)[0]
            imagined_reward = model.reward(model.rssm.feat(imagined)).float().cpu().numpy()
            imagined_reward = imagined_reward if dt is None else imagined_reward * dt
        steps = imagined_reward.shape[0]  # [H, N]: the rewards of steps t + 1 .. t + H
        weights = gamma ** np.arange(steps)
        real = np.stack([reward[context + 1 + k:last + 1 + k] for k in range(steps)])
        returns = return_to_go(reward, gamma)[context:last]
        return {"value_mc_bias": float(np.mean(value - returns)),
                "value_mc_return": float(np.mean(returns)),
                "reward_mc_bias": float(np.mean(priced - reward[context:last])),
                "imag_mc_bias": float(np.mean(weights @ (imagined_reward - real)))}

    def sample_batch(self) -> dict[str, torch.Tensor]:
        config = self.config
        batch = self.replay.sample(config.batch_size, config.batch_length, self.rng,
                                   self.agent.objective.replay_window)
        return {k: torch.from_numpy(v).to(self.device, non_blocking=True) for k, v in batch.items()}

    def evaluate(self) -> None:
        episodes = []
        for _ in range(self.config.eval_episodes):
            episodes.append(run_episode(self.eval_env, self.agent_policy(explore=False)))
            crashpoint("eval")
        returns = [float(e["reward"].sum()) for e in episodes]
        metrics = {"eval_return": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
                   "eval_length": float(len(episodes[0]["reward"]) - 1)}
        with torch.random.fork_rng(devices=[]):  # a diagnostic: the run's stream stays as it was
            biases = [b for b in map(self.value_against_returns, episodes) if b]
        if biases:  # the mean over the evaluation's episodes
            metrics.update({f"eval_{name}": float(np.mean([b[name] for b in biases]))
                            for name in biases[0]})
        self.logger.scalars(self.step, metrics)
        self._last_eval = metrics["eval_return"]
        if self.config.video_every and self.step - self.counters["last_video"] >= self.config.video_every:
            self.logger.video("eval_policy", self.step, episodes[0]["image"])
            batch = {k: v[:6] for k, v in self.sample_batch().items()}
            with self.agent.autocast():
                video = self.agent.world_model.open_loop(batch)
            self.logger.video("openloop", self.step, video.cpu().numpy())
            self.counters["last_video"] = self.step
        self.counters["last_eval"] = self.step
        self.logger.flush()

    def save(self) -> None:
        """Checkpoint networks, optimisers, counters and RNGs (atomically); with
        `keep_checkpoints`, each also stays as `checkpoints/<env step>.pt`."""
        counters = {**self.counters, "last_checkpoint": self.step}
        state = {"agent": self.agent.training_state(), "counters": counters,
                 "rngs": checkpoint.capture_rngs(self.rng, self.envs()), "step": self.step}
        checkpoint.save(self.logdir / "checkpoint.pt", state)
        self.counters["last_checkpoint"] = self.step  # only once it is on disk
        if self.config.keep_checkpoints:
            checkpoint.keep(self.logdir / "checkpoint.pt",
                            checkpoint.run_checkpoint(self.logdir, self.step))

    # -- policies -------------------------------------------------------------------------
    def random_policy(self, image: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        return self.rng.uniform(-1, 1, self.env.action_dim).astype(np.float32), None

    def agent_policy(self, explore: bool) -> Policy:
        """The agent acting in the training env (exploring) or the evaluation env, at that
        env's current repeat."""
        env = self.env if explore else self.eval_env
        return actor_policy(self.agent, explore, self.interval(env.action_repeat))

    # -- logging --------------------------------------------------------------------------
    def log_if_due(self) -> None:
        """Returns and throughput every `log_every` env steps, and the console line."""
        if self.step - self.counters["last_log"] < self.config.log_every:
            return
        now, step0 = self._clock
        metrics = dict(self._returns)
        metrics["fps"] = (self.step - step0) / max(time.time() - now, 1e-9)
        self.logger.scalars(self.step, metrics)
        self.print_progress(metrics)
        self._clock = (time.time(), self.step)
        self.counters["last_log"] = self.step

"""One seed's run of a state agent on a gym_* task: its envs, agent, replays, simulator,
counters, metrics and checkpoints. The training loop (dreamer/state/trainer.py) drives one
member, or a population of them in lockstep; the update phase is dreamer/state/schedule.py.

Spinning Up's schedule: `mf_start_steps` uniform random actions, then the policy; from
`mf_update_after` on, every `mf_update_every` env steps an update phase runs
`mf_updates_per_step` updates per env step passed; every `mf_eval_every` env steps
`mf_eval_episodes` deterministic episodes on a separate env. Terminations (not time limits)
stop the bootstrap.

AE-SAC / NODA-SAC: the simulator (T2) trains on real batches; generations (G) step it from
real start states, the policy choosing the actions, into the imagined replay D_m, from
which SAC takes imagined batches as the schedule (`sim_schedule`) says. Imagined
transitions that reach the task's termination rule (envs/gym.py) end there. Before each
phase the simulator's prediction error on the newest, not yet trained-on real transitions
is logged (`heldout_*`), and its normaliser takes in the real states added since the last
phase. Each generation logs `imagined_off_data`: the fraction of its predicted next states
with a feature outside the range of every real state seen so far, where the critics'
bootstrap extrapolates.

Checkpoints (`checkpoint.pt`, atomic) are taken between episodes: networks, optimisers,
the real replay, counters and every RNG (torch, numpy, the replays', the envs'), so a
killed run resumes from its last checkpoint as if it had not stopped. The imagined replay
D_m is saved with `sim_checkpoint_imagined: true` (then a model-based resume is exact too);
by default it is not (at 1e6 transitions it would dominate every checkpoint): it is then
rebuilt by one generation right after the first (real-batch) update after a resume, before
any imagined update, and the resumed run draws its imagined batches from that generation
and the ones after it, not from the older ones the killed run held.
"""
from __future__ import annotations

import json
import pathlib
import time
from typing import Any

import numpy as np
import torch

from dreamer.common import checkpoint
from dreamer import config as configuration
from dreamer import registry
from dreamer.common.logger import LoggedRun
from dreamer.common.torch_setup import NonFiniteError, make_adam, resolve_device
from dreamer.state.replay import TransitionReplay
from envs import make_env
from envs.gym import task_dof

def eval_rule(config: Any) -> str:
    """The evaluation rule of the variant's agent, in words (its class's EVAL_RULE)."""
    return registry.load(registry.VARIANTS[config.variant].agent).EVAL_RULE


class Member(LoggedRun):
    """Owns the envs, the agent, the replays (and the simulator) of one run in `logdir`."""

    def __init__(self, config: Any, logdir: pathlib.Path) -> None:
        self.config, self.logdir = config, pathlib.Path(logdir)
        torch.set_num_threads(int(config.mf_threads))
        torch.set_flush_denormal(bool(config.flush_denormal))
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.device = resolve_device(config.device)
        self.env = make_env(config, config.seed)
        self.eval_env = make_env(config, config.seed + 10_000)
        obs_dim, action_dim = self.env.obs_dim, self.env.action_dim
        self.agent = registry.make_agent(config, obs_dim, action_dim, self.device,
                                         action_scale=self.env.action_scale)
        self.model_based = registry.VARIANTS[config.variant].simulator
        self.batch_size = config.model_batch_size if self.model_based else config.mf_batch_size
        self.replay = TransitionReplay(obs_dim, action_dim, config.mf_replay_size, config.seed,
                                       self.device)
        self.simulator = self.sim_opt = self.imagined = None
        self.real_low = self.real_high = None  # per-feature range of the real states so far
        if self.model_based:
            from models.noda import make_simulator
            with torch.random.fork_rng(devices=[]):  # the agent's random stream is SAC's
                torch.manual_seed(config.seed + 1)
                sim_config = configuration.Config({  # ode_dof 0: the task's K (envs/gym.py)
                    **config, "ode_hidden": config.sim_ode_hidden,
                    "ode_dof": config.ode_dof or task_dof(config.task)})
                self.simulator = make_simulator(sim_config, obs_dim, action_dim).to(self.device)
            self.sim_opt = make_adam(self.simulator.parameters(), config.sim_lr,
                                     weight_decay=config.sim_weight_decay)
            self.imagined = TransitionReplay(obs_dim, action_dim, config.sim_buffer_size,
                                             config.seed + 2, self.device)
        self.logdir.mkdir(parents=True, exist_ok=True)
        configuration.save(config, self.logdir / "config.yaml")
        self.step = 0
        self.counters = {"updates": 0, "imagined_updates": 0, "generations": 0, "episodes": 0,
                         "last_eval": 0, "last_log": 0, "last_checkpoint": 0, "normalized": 0}
        saved = checkpoint.load(self.logdir / "checkpoint.pt")
        if saved is not None:
            self.load(saved)
        # rows at the checkpoint's step were logged before it was saved: keep them
        self.start_logging(self.step + 1 if saved is not None else 0,
                           self.step if saved is not None else None, eval_rule(config))
        self.obs: np.ndarray | None = None  # None: the next step starts an episode
        self.episode = {"return": 0.0, "length": 0}
        self._pending: list[dict[str, torch.Tensor]] = []  # update metrics since the last log

    # -- one env step ---------------------------------------------------------------------
    def env_step(self) -> None:
        if self.obs is None:
            self.obs = self.env.reset()
            self.episode = {"return": 0.0, "length": 0}
        if self.step < self.config.mf_start_steps:
            action = self.rng.uniform(-1.0, 1.0, self.env.action_dim).astype(np.float32)
        else:
            action = self.agent.act(self.obs, explore=True)
        next_obs, reward, terminated, truncated = self.env.step(action)
        self.replay.add(self.obs, action, reward, next_obs, terminated)
        self.step += 1
        self.episode["return"] += reward
        self.episode["length"] += 1
        self.obs = next_obs
        if terminated or truncated:
            self._returns["train_return"] = self.episode["return"]
            self._returns["train_length"] = float(self.episode["length"])
            self.counters["episodes"] += 1
            self.obs = None

    def prepare_phase(self, n: int) -> None:
        """Before an update phase of `n` env steps: the simulator's held-out error on the
        newest `n` real transitions, then its normaliser and the real states' range take in
        the ones added since the last phase."""
        if not self.model_based:
            return
        self._pending.append(self.heldout_errors(n))
        fresh = self.replay.added - self.counters["normalized"]
        newest = self.replay.newest(fresh)
        self.simulator.update_normalizer(newest["obs"])
        self.track_real_range(newest["obs"], newest["next_obs"])
        self.counters["normalized"] = self.replay.added

    def finish(self) -> None:
        """The end of the run: a last evaluation and log if due, the final checkpoint, and
        `done.json` (which tells sweeps the run is finished)."""
        if self.counters["last_eval"] < self.step:
            self.evaluate()
        if self._pending or self.counters["last_log"] < self.step:
            self.log()
        self.save()
        self.logger.close()
        checkpoint.atomic_write(self.logdir / "done.json",
                                json.dumps({"step": self.step, "updates": self.counters["updates"]}))

    def maybe_checkpoint(self) -> None:
        """A checkpoint between episodes, every `checkpoint_every` env steps."""
        if self.obs is None and (self.step - self.counters["last_checkpoint"]
                                 >= self.config.checkpoint_every):
            self.save()

    def track_real_range(self, *states: torch.Tensor) -> None:
        """Widen the per-feature [real_low, real_high] to real states [N, obs_dim]."""
        states = [s for s in states if len(s)]
        if not states:
            return
        states = torch.cat(states)
        low, high = states.min(0).values, states.max(0).values
        if self.real_low is not None:
            low, high = torch.minimum(low, self.real_low), torch.maximum(high, self.real_high)
        self.real_low, self.real_high = low, high

    def train_simulator(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """T2 on SAC's real batch."""
        loss, metrics = self.simulator.loss(batch["obs"], batch["action"], batch["reward"],
                                            batch["next_obs"])
        self.sim_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.sim_opt.step()
        return metrics

    @torch.no_grad()
    def heldout_errors(self, n: int) -> dict[str, torch.Tensor]:
        """The simulator's losses on the newest `n` real transitions, not yet trained on."""
        batch = self.replay.newest(n)
        _, metrics = self.simulator.loss(batch["obs"], batch["action"], batch["reward"],
                                         batch["next_obs"])
        return {f"heldout_{k}": v for k, v in metrics.items()}

    @torch.no_grad()
    def imagine(self, length: int | None = None, starts: int | None = None,
                policy_first: bool = False) -> None:
        """G: `length` (sim_rollout) simulator steps from `starts` (model_batch_size) real
        start states into the imagined replay: the first action the replay's own (the
        authors'), or with `policy_first` the policy's (MBPO's branched rollouts); the
        policy's after."""
        config = self.config
        length = config.sim_rollout if length is None else length
        if length == 0:
            return
        start = self.replay.sample(config.model_batch_size if starts is None else starts)
        obs = start["obs"]
        action = self.agent.policy(obs) if policy_first else start["action"]
        cell = getattr(self.simulator, "transition", None)
        counts = hasattr(cell, "stats")
        if counts:
            cell.stats()
        added = off_data = 0
        for k in range(length):
            next_obs, reward = self.simulator.step(obs, action)
            done = torch.as_tensor(self.env.terminal(next_obs.cpu().numpy()), device=obs.device)
            done = done | ~torch.isfinite(next_obs).all(-1)
            next_obs = torch.nan_to_num(next_obs)
            self.imagined.add_batch({"obs": obs, "action": action, "reward": reward,
                                     "next_obs": next_obs, "done": done.float()})
            added += obs.shape[0]
            if self.real_low is not None:
                off_data = off_data + ((next_obs < self.real_low)  # no host sync here
                                       | (next_obs > self.real_high)).any(-1).sum()
            obs = next_obs[~done]
            if k + 1 == length or obs.shape[0] == 0:
                break
            action = self.agent.policy(obs)
        metrics = {"imagined_transitions": torch.tensor(float(added))}
        if self.real_low is not None:
            metrics["imagined_off_data"] = torch.as_tensor(off_data / added, dtype=torch.float32)
        if counts:
            metrics["imagine_nfe"] = torch.tensor(cell.stats()["ode_nfe"])
        self.counters["generations"] += 1
        self._pending.append(metrics)

    def evaluate(self) -> None:
        returns, lengths = [], []
        for _ in range(self.config.mf_eval_episodes):
            obs, total, length, done = self.eval_env.reset(), 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated = self.eval_env.step(
                    self.agent.act(obs, explore=False))
                total, length, done = total + reward, length + 1, terminated or truncated
            returns.append(total)
            lengths.append(length)
        metrics = {"eval_return": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
                   "eval_length": float(np.mean(lengths))}
        self.logger.scalars(self.step, metrics)
        self._last_eval = metrics["eval_return"]
        self.counters["last_eval"] = self.step
        self.logger.flush()

    # -- logging --------------------------------------------------------------------------
    def log(self) -> None:
        """Mean update metrics since the last log (one host sync), returns, throughput."""
        row: dict[str, float] = dict(self._returns)
        if self._pending:
            sums: dict[str, list[torch.Tensor]] = {}
            for metrics in self._pending:
                for name, value in metrics.items():
                    sums.setdefault(name, []).append(value.float())
            names = list(sums)
            means = torch.stack([torch.stack(sums[n]).mean() for n in names]).tolist()
            row.update(zip(names, means))
            self._pending = []
            bad = [n for n, v in zip(names, means) if not np.isfinite(v)]
            if bad:
                raise NonFiniteError(
                    f"non-finite {', '.join(bad)} by env step {self.step}; the last "
                    f"checkpoint (step {self.counters['last_checkpoint']}) is intact")
        now, step0 = self._clock
        row["fps"] = (self.step - step0) / max(time.time() - now, 1e-9)
        row["updates"] = float(self.counters["updates"])
        self.logger.scalars(self.step, row)
        self.print_progress(row)
        self._clock = (time.time(), self.step)
        self.counters["last_log"] = self.step

    # -- checkpoints ----------------------------------------------------------------------
    def save(self) -> None:
        counters = {**self.counters, "last_checkpoint": self.step}
        state = {"agent": self.agent.training_state(), "counters": counters, "step": self.step,
                 "replay": self.replay.state_dict(),
                 "rngs": {"torch": torch.get_rng_state(), "numpy": self.rng.bit_generator.state,
                          "envs": {k: e.rng_state() for k, e in self.envs().items()},
                          **checkpoint.cuda_rngs()},
                 "mid_episode": self.obs is not None}
        if self.model_based:
            state["simulator"] = self.simulator.state_dict()
            state["sim_opt"] = self.sim_opt.state_dict()
            if self.config.sim_checkpoint_imagined:
                state["imagined"] = self.imagined.state_dict()  # its generator included
            else:
                state["imagined_generator"] = self.imagined.generator.get_state()
        checkpoint.save(self.logdir / "checkpoint.pt", state)
        self.counters["last_checkpoint"] = self.step  # only once it is on disk

    def load(self, saved: dict[str, Any]) -> None:
        self.agent.load_training_state(saved["agent"])
        self.counters.update(saved["counters"])
        self.step = int(saved["step"])
        self.replay.load_state_dict(saved["replay"])
        torch.set_rng_state(saved["rngs"]["torch"])
        checkpoint.restore_cuda_rngs(saved["rngs"])
        self.rng.bit_generator.state = saved["rngs"]["numpy"]
        for name, env in self.envs().items():
            env.load_rng_state(saved["rngs"]["envs"][name])
        if self.model_based:
            self.simulator.load_state_dict(saved["simulator"])
            checkpoint.load_optimizer(self.sim_opt, saved["sim_opt"])
            if "imagined" in saved:
                self.imagined.load_state_dict(saved["imagined"])
            else:
                self.imagined.generator.set_state(saved["imagined_generator"])
            data, size = self.replay.data, len(self.replay)
            self.track_real_range(data["obs"][:size], data["next_obs"][:size])

"""The training loop of the state agents (sac, td3, ae_sac, noda_sac) on gym_* tasks: one run
(`StateTrainer`), or a population of seeds in one process (`PopulationTrainer`).

A population steps its members in lockstep: each member has its own envs, replays, RNG
streams, simulator, metrics folder and checkpoints, and writes what a separate run of its
seed writes; only the agents' updates are batched (one vmapped forward and backward for all
seeds, dreamer/state/population.py), so the members are statistically, not bitwise, the
separate runs (the agents' sampling noise comes from one generator, and batched matmuls sum
in another order). A population of one is the single run.
"""
from __future__ import annotations

import pathlib
import sys
from typing import Any, Sequence

from dreamer.common.torch_setup import resolve_device, resolve_precision, slow_bf16_warning
from dreamer.state import schedule
from dreamer.state.member import Member, eval_rule

__all__ = ["PopulationTrainer", "StateTrainer", "eval_rule", "train_members"]


def _due(member: Member) -> bool:
    config = member.config
    return member.step >= config.mf_update_after and member.step % config.mf_update_every == 0


def _after_step(member: Member) -> None:
    config = member.config
    if member.step % config.mf_eval_every == 0:
        member.evaluate()
    if member.step - member.counters["last_log"] >= config.log_every:
        member.log()
    member.maybe_checkpoint()


def train_members(members: Sequence[Member], update: schedule.Update) -> None:
    """Train every member to its config's `steps`. Members behind the others (resumed from
    older checkpoints) first catch up alone; then all step in lockstep, and the members
    whose update phase is due at a step run it together through `update`."""
    steps = members[0].config.steps
    while min(m.step for m in members) < steps:
        front = max(m.step for m in members)
        group = [m for m in members if m.step < steps and (m.step < front or front >= steps)]
        group = group or [m for m in members if m.step < steps]
        for member in group:
            member.env_step()
        due = [m for m in group if _due(m)]
        if due:
            schedule.update_phase(due, due[0].config.mf_update_every,
                                  update if len(due) > 1 else schedule.one_by_one)
        for member in group:
            _after_step(member)
    for member in members:
        member.finish()


def settle_precision(configs: Sequence[Any], batched: bool) -> None:
    """Set every config's `precision` to what its agent updates run in, before a member
    saves it: bf16 autocast only in a population's batched updates (`auto` resolved for
    the device, with a warning where bf16 is slow), fp32 in a single run's."""
    asked = configs[0].precision
    if batched:
        device = resolve_device(configs[0].device)
        ran = resolve_precision(asked, device)
        if warning := slow_bf16_warning(ran, device):
            print(warning, file=sys.stderr)
    else:
        if asked == "bf16":
            print("note: precision=bf16 applies to the batched updates of a seed population "
                  "(--seeds with two or more); this single run trains in fp32", file=sys.stderr)
        ran = "32"
    for config in configs:
        config["precision"] = ran


class StateTrainer(Member):
    """One run in `logdir`: `run()` trains it to `steps`; its agent updates in fp32, which
    its config.yaml records (`settle_precision`)."""

    def __init__(self, config: Any, logdir: pathlib.Path) -> None:
        settle_precision([config], batched=False)
        super().__init__(config, logdir)

    def run(self) -> None:
        train_members([self], schedule.one_by_one)

    def update_phase(self, n: int) -> None:
        """The update phase of the `n` env steps up to now (the loop's, for benches)."""
        schedule.update_phase([self], n)


class PopulationTrainer:
    """Several seeds of one state variant in one process: `configs[i]` (equal but for the
    seed) trains in `logdirs[i]`."""

    def __init__(self, configs: Sequence[Any], logdirs: Sequence[pathlib.Path]) -> None:
        from dreamer.state.population import batched_update
        varying = sorted(k for k in configs[0] if k != "seed"
                         and any(c[k] != configs[0][k] for c in configs))
        if varying:
            raise ValueError(f"a population's runs differ only in their seeds, not in "
                             f"{', '.join(varying)}")
        settle_precision(configs, batched=len(configs) > 1)  # one member: the single run
        self.members = [Member(c, d) for c, d in zip(configs, logdirs)]
        self._update = batched_update
        self.config = configs[0]

    @property
    def step(self) -> int:
        return min(m.step for m in self.members)

    @property
    def resumed_from(self) -> int | None:
        resumed = [m.resumed_from for m in self.members if m.resumed_from is not None]
        return min(resumed) if resumed else None

    @property
    def counters(self) -> dict[str, int]:
        """The members' counters summed (their last checkpoint: the oldest)."""
        out = {k: sum(m.counters[k] for m in self.members) for k in self.members[0].counters}
        out["last_checkpoint"] = min(m.counters["last_checkpoint"] for m in self.members)
        return out

    def run(self) -> None:
        train_members(self.members, self._update)

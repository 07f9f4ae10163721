"""`make bench` (state side): env steps per second of `sac`, `noda_sac` and SB3's SAC on Hopper.

The paper's settings (spinning up's: 256 x 256, lr 1e-3, alpha 0.2 fixed, batch 100 for
SAC and 256 for NODA-SAC, 50 updates every 50 env steps; NODA: dopri5 at rtol = atol =
1e-7 over tau = 0.1). Each contender first takes `--warmup` random env steps (untimed),
with updates from env step `--update-after` on as in a real run (so the timed rounds see
an optimiser that has already trained), then trains `--steps` env steps per round (policy actions, updates,
model training and imagined rollouts included; evaluation excluded), rounds interleaved
(sac, noda_sac, sb3, sac, ...) on one thread each, in this one process. Ratios are medians
of per-round ratios (absolute rates on a shared machine drift). `sac_batch256` (SAC alone
at NODA-SAC's batch) and `ae_sac` (the model without the ODE) show where noda_sac's
time goes. Each contender runs with its own denormal mode: ours as `flush_denormal` says
(`sac_no_flush`: off), SB3's as users run it (off) and, for an equal footing,
`sb3_sac_flush` (on). `noda_sac_torchode`: the ODE through torchode (a step size per sample).
`population_5_*` / `separate_5_fp32`: five SAC seeds as one population (batched updates, bf16
where the CPU has it) against five single runs on the same thread (rates count all five).
`--simulator`: the NFE per T2 solve of a saved trained simulator, and of the same network
untrained, at 1e-7, 1e-5 and 1e-3. Also reports the NODA
cell's function evaluations per ODE call (training forward and imagined steps) and, on
the trained model, per call at a few tolerances (NFE - 2 = 6 x accepted dopri5 steps,
plus rejected ones).

`--headline` (what `make bench` runs) times only the rows of HEADLINE and the population;
`make bench-full` times every row.

    python bench/bench_state.py [--headline] [--steps 500] [--warmup 3000] [--update-after 1000]
                                [--rounds 6] [--out bench/results_state.json]
"""
from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import sys
import tempfile
import time
from typing import Any

import torch

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dreamer import config as configuration  # noqa: E402
from dreamer.common.checkpoint import atomic_write  # noqa: E402

TASK, GYM_ID = "gym_hopper", "Hopper-v5"


class Ours:
    """A StateTrainer driven as its loop does, without evaluation and logging."""

    def __init__(self, variant: str, warmup: int, update_after: int, root: pathlib.Path,
                 name: str = "", **overrides: Any) -> None:
        from dreamer.state.trainer import StateTrainer
        config = configuration.compose(["defaults"], variant, {
            "task": TASK, "mf_start_steps": warmup, "mf_update_after": update_after,
            "checkpoint_every": 10**9, "device": "cpu", **overrides})
        self.name, self.config = name or variant, config
        self.flush = bool(config.flush_denormal)
        self.trainer = StateTrainer(config, root / self.name)
        self.advance(warmup)

    def advance(self, n: int) -> None:
        trainer, config = self.trainer, self.config
        target = trainer.step + n
        while trainer.step < target:
            trainer.env_step()
            if trainer.step >= config.mf_update_after and trainer.step % config.mf_update_every == 0:
                trainer.update_phase(config.mf_update_every)
            if len(trainer._pending) > 2000:  # the metrics the loop would log
                trainer._pending = []


class Population:
    """`count` seeds of SAC in one process (dreamer/state/trainer.PopulationTrainer), their
    updates batched, driven as the population's loop does (bf16 autocast where the CPU has
    fast bf16); its rate counts every member's env steps."""

    def __init__(self, count: int, warmup: int, update_after: int, root: pathlib.Path,
                 precision: str) -> None:
        from dreamer.state.trainer import PopulationTrainer
        configs = [configuration.compose(["defaults"], "sac", {
            "task": TASK, "seed": seed, "mf_start_steps": warmup, "mf_update_after": update_after,
            "checkpoint_every": 10**9, "device": "cpu", "precision": precision})
            for seed in range(count)]
        self.name = f"population_{count}_{'bf16' if precision == 'bf16' else 'fp32'}"
        self.config, self.count = configs[0], count
        self.flush = bool(self.config.flush_denormal)
        self.trainer = PopulationTrainer(configs, [root / f"{self.name}_s{s}" for s in range(count)])
        self.advance(warmup)

    def advance(self, n: int) -> None:
        from dreamer.state import schedule
        from dreamer.state.population import batched_update
        members, config = self.trainer.members, self.config
        target = members[0].step + n
        while members[0].step < target:
            for member in members:
                member.env_step()
            step = members[0].step
            if step >= config.mf_update_after and step % config.mf_update_every == 0:
                schedule.update_phase(members, config.mf_update_every, batched_update)
            for member in members:
                if len(member._pending) > 2000:
                    member._pending = []


class Separate:
    """`count` single SAC runs stepped one after another (on the same thread): the work of
    `count` separate runs sharing a core."""

    def __init__(self, count: int, warmup: int, update_after: int, root: pathlib.Path) -> None:
        self.name, self.count = f"separate_{count}_fp32", count
        self.runs = [Ours("sac", warmup, update_after, root, f"{self.name}_s{s}", seed=s)
                     for s in range(count)]
        self.flush = self.runs[0].flush

    def advance(self, n: int) -> None:
        for run in self.runs:
            run.advance(n)


SIMULATOR_KEYS = ("sim_transition", "ode_dof", "sim_hidden", "sim_layers", "ode_field",
                  "ode_method", "ode_rtol", "ode_atol", "ode_tau", "ode_hidden", "ode_layers",
                  "ode_act", "ode_init", "sim_mu", "ode_backend", "ode_steps", "ode_adjoint",
                  "ode_damping", "ode_reg_kinetic", "ode_reg_jacobian")


def keep_simulator(run: pathlib.Path, out: pathlib.Path) -> None:
    """Keep a NODA-SAC run's trained simulator and 256 of its newest real transitions in
    `out` (a few hundred kB), for the NFE rows."""
    from dreamer.common import checkpoint
    from envs.gym import task_dof
    config = {**configuration.load_blocks()["defaults"], **configuration.load(run / "config.yaml")}
    saved = checkpoint.load(run / "checkpoint.pt")
    if saved is None or "simulator" not in saved:
        raise SystemExit(f"error: {run}: no checkpoint.pt with a simulator")
    keys = {k: config[k] for k in SIMULATOR_KEYS if k in config}
    keys.update(ode_hidden=config["sim_ode_hidden"],
                ode_dof=config["ode_dof"] or task_dof(config["task"]))
    replay = saved["replay"]["data"]
    atomic_write(out, _tensor_bytes({
        "source": f"{config['task']} {config['variant']} seed {config['seed']}",
        "step": int(saved["step"]), "config": keys, "simulator": saved["simulator"],
        "obs": replay["obs"][-256:].clone(), "action": replay["action"][-256:].clone()}))


def _tensor_bytes(state: dict[str, Any]) -> bytes:
    import io
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()


def saved_simulator_nfe(path: pathlib.Path) -> dict[str, Any]:
    """Function evaluations per T2 solve of a trained simulator kept in `path` (a NODA-SAC
    run's simulator and 256 of its real states), and of the same network at its start
    (initialised, untrained), at the authors' dopri5 1e-7 and looser tolerances."""
    from models.noda import make_simulator
    saved = torch.load(path, weights_only=True)
    keys = configuration.Config(saved["config"])
    out: dict[str, Any] = {"source": saved["source"], "trained_env_steps": int(saved["step"])}
    for state in ("trained", "untrained"):
        torch.manual_seed(0)
        sim = make_simulator(keys, saved["obs"].shape[-1], saved["action"].shape[-1])
        if state == "trained":
            sim.load_state_dict(saved["simulator"])
        cell = sim.transition
        u = sim.encoder(sim.normalize(saved["obs"])).detach()
        row = {}
        for tol in (1e-7, 1e-5, 1e-3):
            cell.solver.update(rtol=tol, atol=tol)
            cell.stats()
            with torch.no_grad():
                cell(saved["action"], u)
            row[f"{tol:.0e}"] = cell.stats()["ode_nfe"]
        out[state] = row
    return out


class SB3:
    """Stable-Baselines3's SAC at the same settings (ent_coef 0.2 fixed, train_freq 50,
    50 gradient steps, batch 100, 256 x 256, lr 1e-3, tau 0.005)."""

    def __init__(self, warmup: int, update_after: int, flush: bool = False, seed: int = 0) -> None:
        import gymnasium
        from stable_baselines3 import SAC
        self.name, self.flush = "sb3_sac_flush" if flush else "sb3_sac", flush
        torch.set_flush_denormal(flush)
        env = gymnasium.make(GYM_ID)
        self.model = SAC("MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000,
                         learning_starts=update_after, batch_size=100, tau=0.005, gamma=0.99,
                         train_freq=(50, "step"), gradient_steps=50, ent_coef=0.2,
                         policy_kwargs={"net_arch": [256, 256]}, seed=seed, device="cpu",
                         verbose=0)
        self.model.learn(warmup)

    def advance(self, n: int) -> None:
        self.model.learn(n, reset_num_timesteps=False)


def nfe_profile(trainer: Any) -> dict[str, Any]:
    """NFE per ODE call of the trained NODA cell on a replay batch, per tolerance."""
    cell = trainer.simulator.transition
    batch = trainer.replay.sample(256)
    out = {}
    saved = dict(cell.solver)
    with torch.no_grad():
        u = trainer.simulator.encoder(trainer.simulator.normalize(batch["obs"]))
        for tol in (1e-3, 1e-5, 1e-7, 1e-9):
            cell.solver.update(rtol=tol, atol=tol)
            cell.stats()
            start = time.perf_counter()
            cell(batch["action"], u)
            ms = 1000 * (time.perf_counter() - start)
            out[f"{tol:.0e}"] = {"nfe": cell.stats()["ode_nfe"], "ms": round(ms, 2)}
    cell.solver.clear()
    cell.solver.update(saved)
    return out


# name -> (variant, overrides); HEADLINE: the rows `make bench` times (the rest: make bench-full)
OURS = {
    "sac": ("sac", {}),
    "noda_sac": ("noda_sac", {}),
    "sac_no_flush": ("sac", {"flush_denormal": False}),
    # where noda_sac's time goes: SAC alone at its batch (256), and AE-SAC (no ODE)
    "sac_batch256": ("sac", {"mf_batch_size": 256}),
    "ae_sac": ("ae_sac", {}),
    # the variant noda_sac_rk4: two rk4 steps over tau (8 NFE per call instead of dopri5's 20-80)
    "noda_sac_rk4": ("noda_sac_rk4", {}),
    # the default native dopri5 against torchdiffeq's odeint (the same steps) and torchode
    "noda_sac_odeint": ("noda_sac", {"ode_backend": "torchdiffeq"}),
    "noda_sac_torchode": ("noda_sac", {"ode_backend": "torchode"}),
}
HEADLINE = ("sac", "noda_sac", "sb3_sac", "sac_batch256", "noda_sac_rk4", "noda_sac_torchode")
# result key -> (the faster contender, the slower): the median per-round ratio of their rates
RATIOS = {
    "noda_sac_time_per_step_over_sac": ("sac", "noda_sac"),
    "sac_batch256_time_per_step_over_sac": ("sac", "sac_batch256"),
    "sac_no_flush_time_per_step_over_sac": ("sac", "sac_no_flush"),
    "ae_sac_time_per_step_over_sac": ("sac", "ae_sac"),
    "noda_sac_rk4_time_per_step_over_sac": ("sac", "noda_sac_rk4"),
    "noda_sac_odeint_time_per_step_over_noda_sac": ("noda_sac", "noda_sac_odeint"),
    "noda_sac_torchode_time_per_step_over_noda_sac": ("noda_sac", "noda_sac_torchode"),
    "noda_sac_time_per_step_over_sac_batch256": ("sac_batch256", "noda_sac"),
    "noda_sac_rk4_time_per_step_over_sac_batch256": ("sac_batch256", "noda_sac_rk4"),
    "sac_over_sb3": ("sac", "sb3_sac"),
    "sac_over_sb3_flush": ("sac", "sb3_sac_flush"),
}
SUMMARY = (
    ("sac_over_sb3", "sac / sb3_sac rate: {}x (goal >= 2)"),
    ("sac_over_sb3_flush", "sac / sb3_sac rate, SB3 with denormals flushed too: {}x"),
    ("sac_no_flush_time_per_step_over_sac", "sac without flush_denormal, time per env step / sac's: {}x"),
    ("noda_sac_time_per_step_over_sac", "noda_sac time per env step / sac's: {}x"),
    ("sac_batch256_time_per_step_over_sac", "SAC alone at noda_sac's batch 256, time per env step / sac's: {}x"),
    ("ae_sac_time_per_step_over_sac", "ae_sac time per env step / sac's: {}x"),
    ("noda_sac_rk4_time_per_step_over_sac", "noda_sac_rk4 (two rk4 steps), time per env step / sac's: {}x"),
    ("noda_sac_odeint_time_per_step_over_noda_sac", "noda_sac through torchdiffeq's odeint, time per env step / noda_sac's (native dopri5): {}x"),
    ("noda_sac_torchode_time_per_step_over_noda_sac", "noda_sac through torchode, time per env step / noda_sac's (native dopri5): {}x"),
    ("noda_sac_time_per_step_over_sac_batch256", "noda_sac time per env step / sac_batch256's: {}x (goal <= 2)"),
    ("noda_sac_rk4_time_per_step_over_sac_batch256", "noda_sac_rk4 (two rk4 steps), time per env step / sac_batch256's: {}x (goal <= 2)"),
)


def make_contenders(args: Any, root: pathlib.Path, warm: tuple[int, int]) -> list[Any]:
    """The timed contenders in round order: ours and SB3's (the headline's or all), then
    the population and its separate runs (last, as the population ratio reads them)."""
    names = HEADLINE if args.headline else ("sac", "noda_sac", "sb3_sac", "sb3_sac_flush",
                                            *[n for n in OURS if n not in ("sac", "noda_sac")])
    contenders: list[Any] = []
    for name in names:
        if name.startswith("sb3_"):
            if not args.no_sb3:
                contenders.append(SB3(*warm, flush=name == "sb3_sac_flush"))
        else:
            variant, overrides = OURS[name]
            contenders.append(Ours(variant, *warm, root, name, **overrides))
    if args.population:  # a population against as many separate runs, per env step
        from dreamer.common.torch_setup import fast_bf16
        precision = "bf16" if fast_bf16(torch.device("cpu")) else "32"
        contenders.append(Population(args.population, *warm, root, precision))
        contenders.append(Separate(args.population, *warm, root))
    return contenders


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500,
                        help="timed env steps per round (half for the model-based rows)")
    parser.add_argument("--warmup", type=int, default=3000, help="random env steps first")
    parser.add_argument("--update-after", type=int, default=1000,
                        help="env step of the first update during the warm-up (as mf_update_after)")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--no-sb3", action="store_true", help="ours only")
    parser.add_argument("--headline", action="store_true",
                        help="only the headline rows (HEADLINE and the population), as make bench")
    parser.add_argument("--population", type=int, default=5,
                        help="seeds in the population row and its separate-runs control (0: none)")
    parser.add_argument("--simulator", default=str(ROOT / "bench" / "data" / "noda_sim_hopper.pt"),
                        help="a saved trained simulator for the NFE rows ('' : none)")
    parser.add_argument("--out", default=str(ROOT / "bench" / "results_state.json"))
    parser.add_argument("--keep-simulator", default=None, metavar="RUN",
                        help="only keep RUN's trained simulator in --simulator's file, then stop")
    args = parser.parse_args(argv)
    if args.keep_simulator:
        keep_simulator(pathlib.Path(args.keep_simulator), pathlib.Path(args.simulator))
        return 0
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root, warm = pathlib.Path(tmp), (args.warmup, args.update_after)
        contenders = make_contenders(args, root, warm)
        slow = {"noda_sac", "ae_sac", "noda_sac_rk4", "noda_sac_odeint", "noda_sac_torchode"}
        rates: dict[str, list[float]] = {c.name: [] for c in contenders}
        for r in range(args.rounds):
            for contender in contenders:
                steps = args.steps // 2 if contender.name in slow else args.steps
                torch.set_flush_denormal(contender.flush)
                start = time.perf_counter()
                contender.advance(steps)
                rates[contender.name].append(steps * getattr(contender, "count", 1)
                                             / (time.perf_counter() - start))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in rates.items()),
                  flush=True)
        noda = next(c for c in contenders if c.name == "noda_sac").trainer
        cell = noda.simulator.transition
        batch = noda.replay.sample(noda.batch_size)
        _, metrics = noda.simulator.loss(batch["obs"], batch["action"], batch["reward"],
                                         batch["next_obs"])
        profile = {"train_forward_nfe": float(metrics["ode_nfe"]), "per_tolerance": nfe_profile(noda)}
        cell.stats()
        noda.imagine()
        profile["imagine_nfe"] = float(noda._pending[-1].get("imagine_nfe", float("nan")))
    result: dict[str, Any] = {
        "task": TASK, "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "headline": args.headline, "steps_per_round": args.steps, "warmup": args.warmup,
        "update_after": args.update_after, "rounds": args.rounds,
        "env_steps_per_s": {k: round(statistics.median(v), 1) for k, v in rates.items()}}
    def ratio(a: str, b: str) -> float:  # median per-round ratio of a's rate to b's
        return round(statistics.median(x / y for x, y in zip(rates[a], rates[b])), 2)
    for key, (faster, slower) in RATIOS.items():  # time per env step of `slower` / `faster`'s
        if faster in rates and slower in rates:
            result[key] = ratio(faster, slower)
    if args.population:
        pop, sep = (c.name for c in contenders[-2:])
        result["population_over_separate"] = ratio(pop, sep)
    result["per_round"] = {k: [round(x, 1) for x in v] for k, v in rates.items()}
    result["nfe"] = profile
    if args.simulator and pathlib.Path(args.simulator).is_file():
        result["saved_simulator_nfe"] = saved_simulator_nfe(pathlib.Path(args.simulator))
    print(json.dumps(result, indent=1))
    print(f"\n| contender | env steps/s ({TASK}, median of {args.rounds}) |\n|---|---|")
    for name, value in result["env_steps_per_s"].items():
        print(f"| {name} | {value} |")
    for key, line in SUMMARY:
        if key in result:
            print(line.format(result[key]))
    if "population_over_separate" in result:
        print(f"{pop}: env steps/s over {sep}'s: {result['population_over_separate']}x (goal >= 2)")
    if "saved_simulator_nfe" in result:
        nfe = result["saved_simulator_nfe"]
        print(f"NFE per T2 solve of the saved simulator ({nfe['source']}, "
              f"{nfe['trained_env_steps']:,} env steps): trained {nfe['trained']}, "
              f"untrained {nfe['untrained']}")
    atomic_write(pathlib.Path(args.out), json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

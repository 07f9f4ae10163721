"""Where a seed population's time goes: cProfile of the population row of bench_state.py.

    OMP_NUM_THREADS=1 python bench/profile_population.py [--seeds 5] [--steps 300] [--warmup 1500]

Builds the bench's population of `--seeds` SAC seeds on Hopper (bf16 where the CPU has it;
1,500 warm-up env steps, updates from 1,000), then profiles `--steps` more env steps of all
members and prints the cumulative-time table (top 25 rows). One thread.
"""
from __future__ import annotations

import argparse
import cProfile
import pathlib
import pstats
import sys
import tempfile
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import bench_state  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=1500, help="random env steps first")
    parser.add_argument("--update-after", type=int, default=1000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from dreamer.common.torch_setup import fast_bf16
    precision = "bf16" if fast_bf16(torch.device("cpu")) else "32"
    with tempfile.TemporaryDirectory() as tmp:
        population = bench_state.Population(args.seeds, args.warmup, args.update_after,
                                             pathlib.Path(tmp), precision)
        torch.set_flush_denormal(population.flush)
        profile, start = cProfile.Profile(), time.perf_counter()
        profile.enable()
        population.advance(args.steps)
        profile.disable()
        print(f"{population.name}: {args.steps} env steps of each member in "
              f"{time.perf_counter() - start:.2f} s")
        pstats.Stats(profile).sort_stats("cumulative").print_stats(25)
    return 0


if __name__ == "__main__":
    sys.exit(main())

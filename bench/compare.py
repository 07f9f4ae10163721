"""Before/after table of two `make bench` results: update time per variant, preset and precision.

    python bench/compare.py before.json after.json [--markdown out.md]

Prints, for every (variant, preset, precision) present in both files, the update and
world-model times of each run and their ratio after / before (below 1: faster). The two
runs must come from the same machine, one after the other, for the ratio to mean anything;
the table says which rows are missing from either side.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
from typing import Any, Sequence


def rows(before: dict[str, Any], after: dict[str, Any], key: str) -> list[tuple]:
    """(variant, preset, precision, before s, after s, after/before) for `key` in both."""
    out = []
    for variant, presets in after.get(key, {}).items():
        for preset, precisions in presets.items():
            for precision, seconds in precisions.items():
                old = before.get(key, {}).get(variant, {}).get(preset, {}).get(precision)
                if old and seconds:
                    out.append((variant, preset, precision, old, seconds, seconds / old))
    return out


def table(before: dict[str, Any], after: dict[str, Any]) -> str:
    update = {r[:3]: r for r in rows(before, after, "update_seconds")}
    model = {r[:3]: r for r in rows(before, after, "world_model_seconds")}
    lines = ["| variant | preset | precision | update before (s) | update after (s) | after / before "
             "| world model before (s) | world model after (s) | after / before |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key, (_, _, _, old, new, ratio) in update.items():
        m = model.get(key)
        wm = f"{m[3]:.3f} | {m[4]:.3f} | {m[5]:.2f}" if m else "- | - | -"
        lines.append(f"| {' | '.join(key)} | {old:.3f} | {new:.3f} | {ratio:.2f} | {wm} |")
    ratios = [r[5] for r in update.values()]
    if ratios:
        lines.append(f"\nupdate time after / before: median {statistics.median(ratios):.2f} "
                     f"over {len(ratios)} rows (min {min(ratios):.2f}, max {max(ratios):.2f})")
    only_after = sorted({f"{v}/{p}" for v, ps in after.get("update_seconds", {}).items()
                         for p in ps} - {f"{k[0]}/{k[1]}" for k in update})
    if only_after:
        lines.append("rows only in the after run: " + ", ".join(only_after))
    for name in ("collect_env_steps_per_second", "fast_render_speedup", "bf16_speedup"):
        if name in before and name in after:
            lines.append(f"{name}: before {json.dumps(before[name])}, after {json.dumps(after[name])}")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=pathlib.Path)
    parser.add_argument("after", type=pathlib.Path)
    parser.add_argument("--markdown", type=pathlib.Path, default=None)
    args = parser.parse_args(argv)
    try:
        before, after = (json.loads(p.read_text()) for p in (args.before, args.after))
    except (OSError, json.JSONDecodeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    text = table(before, after)
    print(text, end="")
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

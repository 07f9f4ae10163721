"""Build `device_bundle/`: what a CUDA machine without the simulator packages and without
network needs to run the project (bench/device_check.sh installs from it).

    .venv/bin/python bench/device_bundle.py [--python 3.11 3.12 3.13] [--out device_bundle]

- `wheels/`: mujoco (+ its binary core), lxml, ruamel.yaml, dm-env, absl-py, PyOpenGL, glfw
  at the versions of constraints.txt; binary wheels for each `--python` version.
- `site/dm_control/`: a trimmed copy of the installed dm_control with what `suite` needs
  (no locomotion, composer, mjcf, viewer, dog assets, tests), its domain imports guarded so
  a domain whose dependencies are missing there (quadruped and lqr need scipy) is left out.
The whole bundle must fit the 64 MiB that travel with a checkout; the script says its size
and fails above that. `device_bundle/` is git-ignored: build it, then pass it with the
checkout (e.g. the device tool's `carry`).
"""
from __future__ import annotations

import argparse
import pathlib
import re
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
PURE = ("mujoco", "ruamel.yaml", "dm-env", "absl-py", "PyOpenGL", "glfw", "pytest", "pluggy",
        "iniconfig")
BINARY = ("mujoco-core", "lxml")
KEEP = ("__init__.py", "_render", "mujoco", "rl", "suite", "utils")
DROP = ("dog_assets", "testing", "__pycache__", "demos", "explore.py")
LIMIT = 64 * 2 ** 20


def pins() -> dict[str, str]:
    """name -> version from constraints.txt (names lower-cased, '_' as '-')."""
    out = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if "==" in line:
            name, version = line.split("==")
            out[name.strip().lower().replace("_", "-")] = version.strip()
    return out


def download(names: tuple[str, ...], folder: pathlib.Path, python: str | None) -> None:
    versions = pins()
    specs = [f"{n}=={versions[n.lower().replace('_', '-')]}" for n in names]
    command = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", str(folder)]
    if python:
        command += ["--only-binary=:all:", "--python-version", python,
                    "--platform", "manylinux_2_28_x86_64", "--platform", "manylinux2014_x86_64",
                    "--platform", "manylinux_2_17_x86_64", "--platform", "manylinux_2_26_x86_64",
                    "--platform", "manylinux_2_27_x86_64"]
    subprocess.run(command + specs, check=True)


def guard_domain_imports(init: pathlib.Path) -> None:
    """`from dm_control.suite import X` -> try/except ImportError (X left out)."""
    text = init.read_text()
    text = re.sub(r"^from dm_control\.suite import (\w+)$",
                  r"try:\n  from dm_control.suite import \1\nexcept ImportError:  # device bundle\n  pass",
                  text, flags=re.M)
    init.write_text(text)


def trimmed_dm_control(site: pathlib.Path) -> None:
    import dm_control
    source = pathlib.Path(dm_control.__file__).parent
    target = site / "dm_control"
    shutil.rmtree(target, ignore_errors=True)
    target.mkdir(parents=True)
    for name in KEEP:
        path = source / name
        if path.is_dir():
            shutil.copytree(path, target / name, ignore=shutil.ignore_patterns(*DROP, "*_test.py"))
        else:
            shutil.copy2(path, target / name)
    guard_domain_imports(target / "suite" / "__init__.py")


def size(folder: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", nargs="+", default=["3.11", "3.12", "3.13"])
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "device_bundle")
    args = parser.parse_args()
    wheels = args.out / "wheels"
    wheels.mkdir(parents=True, exist_ok=True)
    download(PURE, wheels, None)
    for python in args.python:
        download(BINARY, wheels, python)
    trimmed_dm_control(args.out / "site")
    total = size(args.out)
    print(f"{args.out}: {total / 2 ** 20:.1f} MiB ({len(list(wheels.iterdir()))} wheels, "
          f"dm_control {size(args.out / 'site') / 2 ** 20:.1f} MiB)")
    if total > LIMIT:
        print(f"error: {total / 2 ** 20:.1f} MiB is over the 64 MiB that travel with a checkout; "
              f"pass fewer --python versions", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

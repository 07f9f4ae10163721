"""bench/profile_population.py at tiny sizes: it profiles the population's batched update."""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import profile_population  # noqa: E402


def test_the_profile_names_the_batched_update(capsys):
    assert profile_population.main(["--seeds", "2", "--steps", "60", "--warmup", "120",
                                    "--update-after", "60"]) == 0
    out = capsys.readouterr().out
    assert "population_2_" in out and "60 env steps of each member" in out
    assert "batched_update" in out

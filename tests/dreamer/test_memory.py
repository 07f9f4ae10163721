import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]

# Page faults over three training steps of a small conv net (activations > 32 MB) after
# three warm-up steps.
SCRIPT = """
import resource, sys, torch
from dreamer.memory import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
torch.manual_seed(0)
net = torch.nn.Sequential(torch.nn.Conv2d(3, 32, 4, 2), torch.nn.ReLU(),
                          torch.nn.Conv2d(32, 64, 4, 2), torch.nn.ReLU())
image = torch.rand(400, 3, 64, 64)
faults = []
for _ in range(6):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    net(image).square().mean().backward()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(sum(faults[3:]))
"""


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc policy")
def test_keep_freed_memory_stops_page_faults_in_repeated_updates():
    default, keep = faults("default"), faults("keep")
    assert default > 50_000  # each step faults its large activations in again
    assert keep < default / 5  # freed blocks are reused from the heap

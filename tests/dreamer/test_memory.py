import subprocess
import sys

import pytest

# Page faults of allocating and filling a 256 MB tensor again after freeing one.
SCRIPT = """
import resource, sys, torch
from dreamer.memory import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
torch.ones(64 * 2 ** 20)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
torch.ones(64 * 2 ** 20)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True,
                         check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc policy")
def test_keep_freed_memory_stops_page_faults_on_reallocation():
    assert faults("default") > 30_000  # 256 MB / 4 KB pages: every page faults in again
    assert faults("keep") < 1_000  # the freed block is reused from the heap

"""Ray workers pin themselves to cores no other worker holds
(`experiments._ray_support.claim_cores`), checked with real processes; no Ray
needed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

CLAIM = """
import json, os, sys, time
from mfpt_jax.experiments._ray_support import claim_cores
cores = claim_cores(int(sys.argv[1]), sys.argv[2])
mask = sorted(os.sched_getaffinity(0))
print(json.dumps({"cores": cores, "mask": mask}), flush=True)
sys.stdin.read()  # hold the claim until told to exit
"""

needs_affinity = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity"), reason="no CPU affinity on this platform"
)


def _start(n, folder):
    p = subprocess.Popen(
        [sys.executable, "-c", CLAIM, str(n), str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    return p, json.loads(p.stdout.readline())


@needs_affinity
def test_processes_get_disjoint_cores_and_a_dead_claim_is_free_again(tmp_path):
    allowed = sorted(os.sched_getaffinity(0))
    procs, got = [], []
    for _ in allowed:  # one core each until all are taken
        p, out = _start(1, tmp_path)
        procs.append(p)
        got.append(out)
    try:
        for out in got:  # pinned, and to the core it claimed
            assert out["cores"] is not None and out["mask"] == out["cores"]
        claimed = sorted(c for out in got for c in out["cores"])
        assert claimed == allowed  # disjoint, and every allowed core is used
        late, out = _start(1, tmp_path)  # none left: unpinned
        late.communicate("")
        assert out["cores"] is None and out["mask"] == allowed
        first = got[0]["cores"]
        procs[0].kill()  # killed, not closed: the kernel drops its lock
        procs[0].wait()
        again, out = _start(1, tmp_path)
        again.communicate("")
        assert out["cores"] == first
    finally:
        for p in procs[1:]:
            p.communicate("")


@needs_affinity
def test_asking_for_more_cores_than_free_pins_nothing(tmp_path):
    n = len(os.sched_getaffinity(0)) + 1
    p, out = _start(n, tmp_path)
    p.communicate("")
    assert out["cores"] is None
    # and a new process can still take all of them afterwards (nothing leaked)
    code = "import sys; from mfpt_jax.experiments._ray_support import claim_cores;"
    code += f"print(claim_cores({n - 1}, {str(tmp_path)!r}))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.stdout.strip() == str(sorted(os.sched_getaffinity(0)))

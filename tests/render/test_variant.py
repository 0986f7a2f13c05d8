"""Variant activation: the Dr.Jit thread-count floor that avoids Mitsuba's EXR deadlock."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

CODE = """
import sys, numpy as np
from pipeline.render.variant import init_mitsuba
mi = init_mitsuba("llvm_ad_rgb", threads=1)
import drjit as dr
b = mi.Bitmap(sys.argv[1])
print(dr.thread_count(), b.size()[0])
"""


def test_one_thread_request_does_not_deadlock_on_exr(tmp_path, repo_root):
    from pipeline.storage import write_exr

    write_exr(tmp_path / "sky.exr", {"sky": np.ones((8, 16, 3), np.float32)})
    # An EXR written as R, G, B channels, like an environment map.
    r = subprocess.run([sys.executable, "-c", CODE, str(tmp_path / "sky.exr")],
                       capture_output=True, text=True, timeout=60, cwd=repo_root)
    assert r.returncode == 0, r.stderr
    threads, width = r.stdout.split()
    assert int(threads) >= 2 and int(width) == 16

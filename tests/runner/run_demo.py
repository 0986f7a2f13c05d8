"""Run the demo stages in a subprocess (so a test can SIGKILL it); prints a JSON report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.manifest import parse_manifest
from pipeline.runner import make_executor, run_stage
from tests.runner.demo_stage import DemoStage, DemoSumStage


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks-per-worker", type=int, default=3)
    args = ap.parse_args()
    manifest = parse_manifest({"name": "demo", "seed": 5})
    executor = make_executor(args.workers, args.tasks_per_worker)
    reports = [run_stage(s, manifest, args.out, executor, progress=False)
               for s in (DemoStage(), DemoSumStage())]
    print(json.dumps({r.stage: {"ran": r.ran, "skipped": r.skipped, "failed": r.failed}
                      for r in reports}))
    return 1 if any(r.failed for r in reports) else 0


if __name__ == "__main__":
    sys.exit(main())

"""Run the toy training stage in this process (so a test can SIGKILL it mid-step)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.manifest import parse_manifest
from pipeline.runner import make_executor, run_stage
from tests.runner.toy_train import ToyTrainStage


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    manifest = parse_manifest({"name": "toy", "seed": 11})
    report = run_stage(ToyTrainStage(), manifest, args.out, make_executor(0), progress=False)
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())

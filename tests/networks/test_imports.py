"""pipeline.networks is shared by training and evaluation: it imports no stage's code."""

from __future__ import annotations

import ast
from pathlib import Path

import pipeline.networks

ALLOWED_PIPELINE = ("pipeline.networks", "pipeline.manifest.schema", "pipeline.directions",
                    "pipeline.imaging", "pipeline.errors")  # errors: the one-line InputError
ALLOWED_OTHER = {"torch", "numpy", "safetensors", "json", "pathlib", "typing", "collections",
                 "dataclasses", "__future__"}


def test_networks_import_only_torch_numpy_schema_directions():
    root = Path(pipeline.networks.__file__).parent
    for f in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            for n in names:
                if n.startswith("pipeline"):
                    assert n.startswith(ALLOWED_PIPELINE), (f.name, n)
                else:
                    assert n.split(".")[0] in ALLOWED_OTHER, (f.name, n)

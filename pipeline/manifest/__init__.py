"""Manifests: the YAML files that say what a batch run computes (schema, loading, errors)."""

from pipeline.manifest.load import load_manifest, parse_manifest
from pipeline.manifest.schema import Manifest

__all__ = ["Manifest", "load_manifest", "parse_manifest"]

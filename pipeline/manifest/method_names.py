"""The names of the evaluation's methods, as a manifest (or ``--methods``) lists them.

``pt``, ``sdtree``, ``samples[-TOKEN...]`` and ``oracle-dD[-TOKEN...]`` (D in ``ORACLE_DEPTHS``);
the learned ones: ``ours`` (Algorithm 2 and the R-network), ``ours-r-only`` (the R-network on
uniform blocks) and ``oracle`` (the GT field on the partition ``ours`` chose); and the
methods of the biased applications (``APPLICATIONS``: the fast preview and the irradiance image;
``ours-*`` and ``oracle-*`` also with the suffix ``-indirect``).
A token changes how that method's per-pixel guide is made and used (``guide_token``). The
grammar lives here, below the stages, so that checking a manifest does not import the
evaluation; ``pipeline.eval.methods`` makes the methods from the parsed names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

METHODS = ("pt", "sdtree", "oracle-d1", "oracle-d2", "oracle-d3", "samples")
"""The methods an evaluation runs by default."""
LEARNED = ("ours", "ours-r-only", "oracle")
"""The methods of the trained networks (and the limit of ``ours``: ``oracle``)."""
LEARNED_KINDS = ("ours", "ours-r-only", "learned-oracle")
"""Their ``MethodName.kind`` (``oracle-dD`` is kind "oracle")."""
APPLICATIONS = {
    "preview": ("ours-preview", "oracle-preview", "oidn-preview", "pt-preview"),
    "irradiance": ("ours-irradiance", "oracle-irradiance", "oidn-irradiance", "mc-irradiance"),
}
"""The biased applications of the reconstructed field (paper section 7.3) and their methods:
the learned field, the GT field on its partition, OIDN on the Monte Carlo image of the same
time, and that raw image (the first is the baseline of each application's table: the last)."""
INDIRECT = "indirect"
"""The suffix of an application's ``ours``/``oracle`` whose field holds indirect light only,
direct light by next-event estimation at the vertex (e.g. ``ours-preview-indirect``)."""
APPLICATION_BASELINES = {"render": "pt", "preview": "pt-preview", "irradiance": "mc-irradiance"}
"""The method each application's ratios are to."""
ORACLE_DEPTHS = (1, 2, 3)
"""The uniform partition depths an oracle can have."""
TARGETS = ("T", "L")
"""What a per-pixel guide guides toward: "T" (what NEE does not sample well) or "L" (all)."""
FRAMES = ("pixel", "vertex", "tile")
"""The frame of a per-pixel guide's square."""


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def guide_token(token: str) -> tuple[str, Any]:
    """The guide configuration field a name token sets, and its value: "T"/"L" the target, a
    frame, "gate"/"nogate", "aNN" (alpha_max NN %), "zX" (alpha_z X >= 0). ValueError(token)
    if unknown."""
    if token in TARGETS:
        return "target", token
    if token in FRAMES:
        return "frame", token
    if token in ("gate", "nogate"):
        return "gate", token == "gate"
    if token[:1] == "a" and token[1:].isdigit() and 0 <= int(token[1:]) < 100:
        return "alpha_max", int(token[1:]) / 100
    if token[:1] == "z" and _is_number(token[1:]) and float(token[1:]) >= 0:
        return "alpha_z", float(token[1:])
    raise ValueError(token)


@dataclass(frozen=True)
class MethodName:
    """A parsed method name."""

    kind: str
    """One of "pt", "sdtree", "samples", "oracle" (an ``oracle-dD``), of ``LEARNED_KINDS``,
    or "ours"/"oracle"/"oidn"/"mc" of an application."""
    depth: int | None = None
    """An oracle's partition depth."""
    tokens: tuple[str, ...] = ()
    """The guide tokens of an oracle or ``samples``."""
    application: str = "render"
    """"render" (an unbiased image), or a key of ``APPLICATIONS``."""


def parse_method_name(name: str) -> MethodName:
    """The method ``name`` names; ValueError(name) if none, ValueError(token) for an unknown
    guide token."""
    if name == "pt":
        return MethodName("pt")
    for app, names in APPLICATIONS.items():
        if name in names:
            kind = name.split("-")[0]
            return MethodName("mc" if kind == "pt" else kind, application=app)
        base, _, suffix = name.rpartition("-")
        if suffix == INDIRECT and base in names[:2]:
            return MethodName(base.split("-")[0], tokens=(INDIRECT,), application=app)
    if name == "samples" or name.startswith("samples-"):
        tokens = tuple(name.split("-")[1:])
        for t in tokens:
            guide_token(t)
        return MethodName("samples", None, tokens)
    if name.startswith("oracle-d"):
        depth, *tokens = name[8:].split("-")
        if depth.isdigit() and int(depth) in ORACLE_DEPTHS:
            for t in tokens:
                guide_token(t)
            return MethodName("oracle", int(depth), tuple(tokens))
    if name == "sdtree":
        return MethodName("sdtree")
    if name in LEARNED:
        return MethodName(LEARNED_KINDS[LEARNED.index(name)])
    raise ValueError(name)

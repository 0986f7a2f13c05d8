"""Quick path-traced previews of a loaded scene, for looking at (not for measuring).

Both the scene generator and ``import-scene`` render one; it lives here, below both, so that the
scene-import layer does not reach up into scenegen.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def render_preview(mi: Any, scene: Any, spp: int, max_depth: int, seed: int) -> np.ndarray:
    """A path-traced preview (H, W, 3) float32."""
    integrator = mi.load_dict({"type": "path", "max_depth": int(max_depth)})
    return np.asarray(mi.render(scene, integrator=integrator, spp=int(spp), seed=int(seed)),
                      dtype=np.float32)[..., :3]

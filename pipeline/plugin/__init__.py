"""A Mitsuba 3 integrator a user's scene XML can name: ``learned_guiding`` (paper section 7).

``register()`` (after ``mitsuba.set_variant``) makes ``<integrator type="learned_guiding">``
loadable; ``python -m pipeline render`` registers it before loading the scene.
"""

from pipeline.plugin.integrator import NAME, register

__all__ = ["NAME", "register"]

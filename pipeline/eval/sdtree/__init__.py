"""Mueller et al.'s SD-tree (Practical Path Guiding, EGSR 2017): numpy building, recording and
refinement (``tree``) and a Dr.Jit guide for Mitsuba integrators (``guide_dr``, import it after
``mitsuba.set_variant``)."""

from pipeline.eval.sdtree.tree import DTree, SDTree, dir_to_square, square_to_dir

__all__ = ["DTree", "SDTree", "dir_to_square", "square_to_dir"]

"""Learned path guiding pipeline: dataset generation and training for Huo et al. (TOG 2020).

Importing the package points Dr.Jit at a usable libLLVM (DESIGN.md section 10) before anything can
import mitsuba, so ``python -m pipeline ...`` works without exporting DRJIT_LIBLLVM_PATH by hand.
"""

from pipeline.render.llvm import configure_libllvm

__version__ = "0.1.0"

configure_libllvm()

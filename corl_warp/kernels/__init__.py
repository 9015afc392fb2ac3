"""Warp kernels, one module per physical effect (physics @wp.func, the @wp.kernel, a launcher).

Importing this package registers the built-in effects of the vocabulary.
"""

from . import drag, dynamics, hull_drag, hydrostatics, inertia_box, sdm, thrusters  # noqa: F401

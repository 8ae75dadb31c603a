"""Joint trajectories: quintic/cubic B-splines, knot vectors and time scaling (:mod:`.spline`).

Submodules are imported lazily (a rendering backend must be chosen before MuJoCo loads).
"""

from plir_twin._lazy import attach

__getattr__, __all__ = attach(__name__, {
    'fit': 'spline',
    'scale_time': 'spline',
    'waypoint_times': 'spline',
    'Command': 'command',
    'joint_reference': 'command',
})

"""The robot model: MJCF generation (:mod:`.mjcf`), kinematics and statics (:mod:`.kinematics`), the parameter table (:mod:`.readme`).

Submodules are imported lazily (a rendering backend must be chosen before MuJoCo loads).
"""

from plir_twin._lazy import attach

__getattr__, __all__ = attach(__name__, {
    'build_model': 'mjcf',
    'build_spec': 'mjcf',
    'configuration': 'mjcf',
    'Configuration': 'mjcf',
    'home_angles': 'mjcf',
    'actuator_current': 'mjcf',
    'add_obstacle': 'mjcf',
    'add_jumper': 'mjcf',
    'Kinematics': 'kinematics',
    'IKResult': 'kinematics',
})

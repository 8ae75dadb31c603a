"""Parameters from data: identification from lab logs (:mod:`.fit`) and its test manoeuvres (:mod:`.manoeuvres`),
sine sweeps (:mod:`.frequency`), control design (:mod:`.design`), calibration to the dissertation (:mod:`.calibrate`).
Both fits are residual definitions over one core: parameters and the Jacobian (:mod:`.core`), the optimiser (:mod:`.solvers`).

Submodules are imported lazily (a rendering backend must be chosen before MuJoCo loads).
"""

from plir_twin._lazy import attach

__getattr__, __all__ = attach(__name__, {
    'identify': 'fit',
})

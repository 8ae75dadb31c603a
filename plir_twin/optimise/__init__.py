"""Optimisation of a manoeuvre: TRO and ITO over the interval times (:mod:`.intervals`), enumerated landscapes and
the local/Dask executor (:mod:`.sweep`).

Submodules are imported lazily (a rendering backend must be chosen before MuJoCo loads).
"""

from plir_twin._lazy import attach

__getattr__, __all__ = attach(__name__, {
    'optimise': 'intervals',
})

"""Evaluating a command on a model: the ID model (:mod:`.dynamics`, :mod:`.solver`), the closed-loop twin
(:mod:`.control`, :mod:`.closed_loop`), the result record (:mod:`.record`), lab logs (:mod:`.logs`) and the lab stand-in
(:mod:`.labstandin`).

Submodules are imported lazily (a rendering backend must be chosen before MuJoCo loads).
"""

from plir_twin._lazy import attach

__getattr__, __all__ = attach(__name__, {
    'solve': 'solver',
    'simulate': 'closed_loop',
    'simulate_batch': 'closed_loop',
    'Options': 'closed_loop',
    'TrajectoryRecord': 'record',
    'align': 'record',
    'Evaluator': 'evaluator',
    'IDModelEvaluator': 'evaluator',
    'ClosedLoopEvaluator': 'evaluator',
    'evaluator': 'evaluator',
    'cost': 'evaluator',
    'IDModel': 'dynamics',
    'LabLog': 'logs',
})

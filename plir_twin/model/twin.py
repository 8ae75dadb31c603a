"""The twin of one parameter set in one configuration: the one owner of its compiled models and their state.

A :class:`Twin` is built once from a :class:`~plir_twin.params.Params` and a configuration (the detached gripper,
"front" or "rear") and handed to everything that needs the robot: the ID model, the closed loop, the planner's
collision and clearance checks, the environment, identification and the applications. It compiles each model
variant it is asked for once (the full scene, the rigid kinematic model, the rigid gravity-compensated model of the
ID model and of the closed loop's torque check) and keeps what is derived from them (addresses, initial states, the
kinematics, the ID model) for its lifetime. Nothing is cached at module level: two Twins of equal parameters are
independent, and what one holds goes with it.

Thread safety: the compiled models and the shared parts (:meth:`Twin.part`) are read-only once built and may be used
from any thread; what owns an ``MjData`` (:meth:`Twin.local`: the kinematics, the ID model, a rollout's data, the
batches of the torque check) is built once per thread, so two threads never share an ``MjData``.
(mink's ``Configuration`` and dm_control's ``Physics`` play this role in those packages.)
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, TypeVar

import mujoco

from plir_twin.model.mjcf import build_spec, configuration, set_home_at_rest
from plir_twin.params import Params

T = TypeVar("T")


@dataclass(frozen=True)
class Variant:
    """One compiled form of the robot (the arguments of :func:`plir_twin.model.mjcf.build_spec`)."""

    rigid: bool = False
    scene: bool = True
    gravcomp: bool = False
    armature: bool = False


#: The full twin in its scene: dcmotors, friction, backlash hinges (the closed loop, the environment, videos)
FULL = Variant()
#: The rigid robot without a scene (kinematics, IK)
RIGID = Variant(rigid=True, scene=False)
#: The rigid robot with gravity compensation (the ID model, the closed loop's gear-mesh torque check)
GRAVCOMP = Variant(rigid=True, scene=False, gravcomp=True)
#: The ID model with the motors' reflected inertia (``IDModel(include_armature=True)``)
GRAVCOMP_ARMATURE = Variant(rigid=True, scene=False, gravcomp=True, armature=True)


class Twin:
    """One parameter set in one configuration (``gripper`` = the detached gripper).

    ``model(variant)`` compiles each :class:`Variant` once; ``part(key, factory)`` keeps one shared, read-only
    object per key (addresses, dense-matrix indices, collision models); ``local(key, factory)`` keeps one object
    per key and thread (anything that owns an ``MjData``). ``compiles`` counts the models this Twin compiled.
    """

    #: per thread, at most this many cached batches of the torque check (one per record length)
    MAX_LOCAL_BATCHES = 32

    def __init__(self, params: Params | None = None, gripper: str = "front"):
        self.params = params if params is not None else Params()
        if not isinstance(self.params, Params):
            from plir_twin.exceptions import ParameterError

            raise ParameterError(f"Twin: params must be a plir_twin.params.Params, got {type(self.params).__name__}")
        self.config = configuration(str(gripper))
        self.gripper = self.config.gripper
        self.joints = self.config.joints
        self.compiles = 0
        self._lock = threading.RLock()
        self._models: dict[Variant, mujoco.MjModel] = {}
        self._parts: dict = {}
        self._local = threading.local()

    def __repr__(self) -> str:
        changed = self.params.changed()
        return f"Twin(gripper={self.gripper!r}, {len(changed)} parameter(s) changed, {self.compiles} model(s) compiled)"

    # ------------------------------------------------------------------ models
    def spec(self, variant: Variant = FULL) -> mujoco.MjSpec:
        """A new, editable spec of ``variant`` (a scene to add obstacles to, an export)."""
        return build_spec(self.params, self.gripper, variant.rigid, variant.scene, variant.gravcomp, variant.armature)

    def model(self, variant: Variant = FULL) -> mujoco.MjModel:
        """The compiled ``variant``, compiled on first use (read-only: copy it before editing)."""
        m = self._models.get(variant)
        if m is None:
            with self._lock:
                m = self._models.get(variant)
                if m is None:
                    m = self._models[variant] = self.spec(variant).compile()
                    if not variant.rigid:  # the home keyframe at rest (gaps closed, the holding control)
                        set_home_at_rest(m, self.params, self.gripper)
                    self.compiles += 1
        return m

    @property
    def full(self) -> mujoco.MjModel:
        return self.model(FULL)

    @property
    def rigid(self) -> mujoco.MjModel:
        return self.model(RIGID)

    @property
    def gravcomp(self) -> mujoco.MjModel:
        return self.model(GRAVCOMP)

    # ------------------------------------------------------------------ derived parts
    def part(self, key, factory: Callable[[], T]) -> T:
        """The shared object of ``key``, made once by ``factory()`` (read-only after it is made)."""
        try:
            return self._parts[key]
        except KeyError:
            pass
        with self._lock:
            if key not in self._parts:
                self._parts[key] = factory()
            return self._parts[key]

    def local(self, key, factory: Callable[[], T]) -> T:
        """This thread's object of ``key``, made once per thread by ``factory()`` (it may own an ``MjData``)."""
        held = self._local.__dict__.setdefault("parts", {})
        try:
            return held[key]
        except KeyError:
            obj = held[key] = factory()
            return obj

    def local_lru(self, key, factory: Callable[[], T], limit: int = MAX_LOCAL_BATCHES) -> T:
        """As :meth:`local`, for objects of many keys (a batch per record length, an initial state per first pose): at
        most ``limit`` kept per thread for each kind of key (``key[0]``), the least recently used dropped first."""
        held: OrderedDict = self._local.__dict__.setdefault(("lru", key[0]), OrderedDict())
        if key in held:
            held.move_to_end(key)
            return held[key]
        obj = held[key] = factory()
        if len(held) > limit:
            held.popitem(last=False)
        return obj

    def data(self, variant: Variant = FULL) -> mujoco.MjData:
        """This thread's ``MjData`` of ``variant`` (reset it before use)."""
        return self.local(("data", variant), lambda: mujoco.MjData(self.model(variant)))

    @property
    def kinematics(self):
        """This thread's :class:`~plir_twin.model.kinematics.Kinematics` on the rigid model."""
        from plir_twin.model.kinematics import Kinematics  # kinematics imports this module

        return self.local("kinematics", lambda: Kinematics(self))

    def other(self) -> "Twin":
        """A new Twin of the same parameters in the other configuration."""
        return Twin(self.params, "rear" if self.gripper == "front" else "front")


class Twins:
    """The two configurations of one parameter set, each :class:`Twin` built on first use."""

    def __init__(self, params: Params | None = None):
        self.params = params if params is not None else Params()
        self._twins: dict[str, Twin] = {}
        self._lock = threading.Lock()

    def __getitem__(self, gripper: str) -> Twin:
        g = str(gripper)
        t = self._twins.get(g)
        if t is None:
            with self._lock:
                t = self._twins.get(g)
                if t is None:
                    t = self._twins[g] = Twin(self.params, g)
        return t

    @property
    def compiles(self) -> int:
        return sum(t.compiles for t in self._twins.values())

    def __repr__(self) -> str:
        return f"Twins({sorted(self._twins)}, {self.compiles} model(s) compiled)"


def as_twin(x, gripper: str) -> Twin:
    """``x`` as the Twin of ``gripper``'s configuration: a :class:`Twin` (checked to be that configuration), a
    :class:`Twins`, or a :class:`Params` or None (a new Twin is built: pass a Twin to reuse its compiled models)."""
    g = str(gripper)
    if isinstance(x, Twin):
        if x.gripper != g:
            from plir_twin.exceptions import ParameterError

            raise ParameterError(f"a Twin of the {x.gripper} gripper was given for a {g} gripper manoeuvre")
        return x
    if isinstance(x, Twins):
        return x[g]
    return Twin(x, g)


def params_of(x) -> Params:
    """The parameter set of a Twin, Twins, Params or None (the defaults)."""
    if isinstance(x, (Twin, Twins)):
        return x.params
    return x if x is not None else Params()

"""Numerical stability of the twin (issue 31 item 3, issue 30 item 5).

The cause of the divergence the issues report is the LuGre bristle damping sigma1, applied explicitly by MuJoCo's
dcmotor: :func:`plir_twin.model.mjcf.bristle_damping` says why and how it is capped. These tests run MuJoCo Menagerie's
check (test/model_test.py: Halton control noise over each actuator's ctrlrange, no warning) for 10 s on every shipped
model, the issue's reproductions (a friction level at 0 or 1e-4) on the clamp manoeuvre, and a hypothesis property
over random overlays of every actuator parameter within its documented bounds (friction at 0 included; the rotor, the
bristles and the electrical parameters too) and random controls within ctrlrange, 60 s at the 1 ms step, many twins per
``mujoco.batch`` call; and what the narrowed motor bounds exclude (a 0.1 g cm^2 rotor, k_phi 1 N m/A at R 10 mohm).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from mujoco import batch as mjbatch

from plir_twin.model.mjcf import BRISTLE_REVERSAL_SHARE, bristle_damping, build_spec, configuration
from plir_twin.params import ACTUATORS, Params, spec
from plir_twin.resources import models_dir
from plir_twin.schema import _GEOMETRY_BOUNDS

MODEL_FILES = sorted(Path(models_dir()).glob("*.xml"))
P = Params()


def halton_noise(model: mujoco.MjModel, data: mujoco.MjData, i: int) -> None:
    """Menagerie's _pseudorandom_ctrlnoise at noise scale 1: the centre of each ctrlrange +- its radius."""
    for j in range(model.nu):
        lo, hi = model.actuator_ctrlrange[j] if model.actuator_ctrllimited[j] else (-1.0, 1.0)
        data.ctrl[j] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * (2 * mujoco.mju_Halton(i, j + 2) - 1)


def menagerie_steps(model: mujoco.MjModel, seconds: float) -> tuple[float, list[str]]:
    """Step ``model`` from its defaults under Halton noise for ``seconds``; (time reached, warnings raised)."""
    data = mujoco.MjData(model)
    i = 0
    while data.time < seconds:
        halton_noise(model, data, i)
        mujoco.mj_step(model, data)
        i += 1
        if data.warning.number.any():
            return data.time, [mujoco.mjtWarning(k).name for k, n in enumerate(data.warning.number) if n]
    return data.time, []


@pytest.mark.parametrize("path", MODEL_FILES, ids=lambda p: p.name)
def test_every_dcmotor_has_the_drivers_ctrlrange(path):
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nu == 4
    for name in configuration("rear" if "rear" in path.name else "front").joints:
        a = m.actuator(name)
        K, R, V = P[f"{name}.motor_constant"], P[f"{name}.resistance"], P[f"{name}.supply_voltage"]
        assert a.ctrllimited[0]
        np.testing.assert_allclose(a.ctrlrange, [-2 * K * V / R, 2 * K * V / R], rtol=1e-9)  # twice the stall torque
    assert round(m.actuator("core").ctrlrange[1], 6) == round(2 * 0.007 * 12 / 0.77, 6)  # 0.218182 N m (Table A.2, 12 V)


@pytest.mark.parametrize("path", MODEL_FILES, ids=lambda p: p.name)
def test_menagerie_control_noise_10s_without_warning(path):
    """Before the bristle-damping cap every file went unstable at t = 3.547 s under this noise (issue 30)."""
    t, warnings = menagerie_steps(mujoco.MjModel.from_xml_path(str(path)), 10.0)
    assert warnings == [] and t >= 10.0


def test_uncapped_bristle_damping_diverges_under_the_same_noise():
    """The cause: with sigma1 = 2 sqrt(sigma0 J) (the old choice) the core alone, driven over its ctrlrange (twice the
    stall torque), diverges; this keeps the test above able to fail."""
    spec_ = build_spec(P, "front", scene=False)
    for name in configuration("front").joints:
        ap = P.actuator(name)
        spec_.actuator(name).dynprm[6] = 2.0 * math.sqrt(ap["lugre_stiffness"] * ap["armature"])
    t, warnings = menagerie_steps(spec_.compile(), 10.0)
    assert warnings and t < 10.0


def test_bristle_damping_numbers():
    dt = P["simulation.timestep"]
    arm, core = P.actuator("rear_arm"), P.actuator("core")
    # arm: r = 0.04 / 0.0171 = 2.34 is below the reference ratio 4: cap 1.5 J / (dt (1 + 4)) = 0.3 J/dt, below
    # 2 sqrt(sigma0 J) = 1.0 J/dt; the core's r = 0.003 / 0.002 too
    assert bristle_damping(arm, dt) == pytest.approx(1.5 * 2e-5 / (1e-3 * (1 + 4.0)), rel=1e-12)
    assert bristle_damping(arm, dt) / (2e-5 / dt) == pytest.approx(0.3, abs=1e-12)
    assert bristle_damping(core, dt) / (4.4e-6 / dt) == pytest.approx(0.3, abs=1e-12)
    # one value for every ratio up to 4 (a fit of the friction levels sees no damping move with them), 1 / (1 + r) beyond
    assert bristle_damping({**arm, "static_friction": 0.0171 * 3.9}, dt) == bristle_damping(arm, dt)
    assert bristle_damping({**arm, "static_friction": 0.0171 * 9.0}, dt) == pytest.approx(1.5 * 2e-5 / (1e-3 * 10.0), rel=1e-12)
    assert bristle_damping({**arm, "coulomb_friction": 0.0}, dt) == 0.0
    assert bristle_damping({**arm, "static_friction": 0.0}, dt) == 0.0
    slow = {**arm, "lugre_stiffness": 0.01}  # a soft bristle: the critically damped value is below the cap
    assert bristle_damping(slow, dt) == pytest.approx(2 * math.sqrt(0.01 * 2e-5), rel=1e-12)
    assert BRISTLE_REVERSAL_SHARE == 0.75


@given(st.dictionaries(st.sampled_from(["armature", "lugre_stiffness", "coulomb_friction", "static_friction"]),
                       st.floats(0.0, 1e4), max_size=4), st.floats(1e-5, 5e-3))
def test_bristle_damping_keeps_the_reversal_within_the_explicit_limit(values, dt):
    ap = {**P.actuator("rear_arm")}
    for k, v in values.items():
        s = spec(f"rear_arm.{k}")
        ap[k] = min(max(v, s.minimum if not s.positive else max(s.minimum, 1e-12)), s.maximum)
    lo, hi = sorted((ap["coulomb_friction"], ap["static_friction"]))
    s1 = bristle_damping(ap, dt)
    if lo == 0.0:
        assert s1 == 0.0
    elif s1 > 0.0:  # (a level so small that hi / lo overflows, 5e-324, gives sigma1 = 0: no damper at all)
        assert s1 * (1 + hi / lo) * dt / ap["armature"] <= 2 * BRISTLE_REVERSAL_SHARE * (1 + 1e-12)
        assert s1 <= 2 * math.sqrt(ap["lugre_stiffness"] * ap["armature"]) * (1 + 1e-12)


# the reproductions: a friction level at 0 (inside its bounds) or 1e-4, the others as they are
FRICTION_CASES = [{f"{a}.coulomb_friction": 0.0} for a in ACTUATORS] + [
    {"gripper.coulomb_friction": 1e-4}, {"core.coulomb_friction": 1e-4}, {"rear_arm.static_friction": 0.0}]


def test_zero_friction_overlays_simulate_the_clamp():
    from plir_twin.scenario import load
    from plir_twin.sim import simulate_batch, solve

    rec = solve(load("experiments/scenarios/clamp.toml"))
    params = [P] + [P.replace(ov) for ov in FRICTION_CASES]
    out = simulate_batch(rec, params)  # raised "simulation went unstable" before the cap
    charges = np.array([r.charge_C for r in out])
    assert np.isfinite(charges).all()
    # the default twin's clamp charge: 12.2528 C before the cap (main's, measured); the cap moves it by less than 0.5%
    assert charges[0] == pytest.approx(12.2528, rel=0.005)
    # less friction, no more charge than the default (+1% for the loop's own variation)
    assert (charges[1:] < charges[0] * 1.01).all() and (charges[1:] > 0.8 * charges[0]).all()


# --------------------------------------------------------------------------- the property

#: Every documented bound of the actuator's physics, per actuator: the friction levels (0 included), the Stribeck curve, the
#: gap and its damping, and (issue 31 item 3) the rotor, the bristle stiffness and the electrical parameters.
PROPERTY_PARAMETERS = ("coulomb_friction", "static_friction", "stribeck_velocity", "viscous_friction", "link_friction",
                       "backlash", "backlash_damping", "armature", "lugre_stiffness", "motor_constant", "resistance", "inductance",
                       "gear", "supply_voltage")
TWINS_PER_EXAMPLE = 52  # x 4 examples: 208 twins of 60 s per run
PROPERTY_SECONDS = 60.0
CHUNK = 1000  # steps per batch.rollout call (1 s at the 1 ms step)


def _value(name: str):
    """A strategy for one actuator parameter within its documented bounds: 0 where allowed, the bounds, or log-uniform."""
    s = spec(f"rear_arm.{name}")
    lo, hi = s.minimum, s.maximum
    floor = max(lo, hi * 1e-6)
    log = st.floats(math.log(floor), math.log(hi)).map(lambda x: min(max(math.exp(x), lo), hi))
    return st.one_of(st.sampled_from(sorted({lo, hi})), log)


_overlay = st.fixed_dictionaries({}, optional={f"{a}.{k}": _value(k) for a in ACTUATORS for k in PROPERTY_PARAMETERS})


def _robot(params: Params) -> mujoco.MjModel:
    """The robot alone, its sensors off (they feed nothing back: the dynamics are the same, the steps cheaper)."""
    m = build_spec(params, "front", scene=False).compile()
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    return m


def _unstable(overlays: list[dict], seed: int, seconds: float = PROPERTY_SECONDS) -> list[tuple[dict, str]]:
    """Step every overlay's robot for ``seconds`` under random controls within ctrlrange; the failures."""
    models = [_robot(P.replace(ov)) for ov in overlays]
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(models):  # a backlash of 0 removes that joint's backlash hinge: batch equal layouts together
        groups.setdefault((m.nq, m.nv, m.na), []).append(i)
    rng = np.random.default_rng(seed)
    failures = []
    for ids in groups.values():
        ms = [models[i] for i in ids]
        batch = mjbatch.Batch(ms[0], nsim=len(ms), nthread=0)
        batch.set_models(ms)
        limit = np.array([m.actuator_ctrlrange[:, 1] for m in ms])[:, None, :]
        # per twin: a new level every step (Menagerie's worst case) or held for 1 to 300 ms
        hold = np.where(rng.random(len(ms)) < 0.5, 1, rng.integers(1, 300, len(ms)))
        qvel_max = np.zeros(len(ms))
        # a joint may spin up to its motor's no-load speed V_max / (k_phi r) (a 1:1 gear on a 0.1 mN m/A motor: 6e5 rad/s)
        no_load = np.array([max(P.replace(overlays[i])[f"{a}.supply_voltage"] / (P.replace(overlays[i])[f"{a}.motor_constant"]
                                                                                 * P.replace(overlays[i])[f"{a}.gear"]) for a in ACTUATORS)
                            for i in ids])
        qvel = batch.bind("qvel")
        for c in range(int(seconds * 1000) // CHUNK):
            k = c * CHUNK + np.arange(CHUNK)
            levels = rng.uniform(-1.0, 1.0, (len(ms), CHUNK, ms[0].nu))
            idx = (k[None, :] // hold[:, None]) % levels.shape[1]
            u = np.take_along_axis(levels, idx[:, :, None], axis=1) * limit
            batch.rollout(nstep=CHUNK, control=u, control_spec=int(mujoco.mjtState.mjSTATE_CTRL), record=[int(mujoco.mjtState.mjSTATE_TIME)])
            qvel_max = np.maximum(qvel_max, np.nan_to_num(np.abs(qvel), nan=np.inf).max(axis=1))  # a diverged twin also warns
        for j, i in enumerate(ids):
            warned = [mujoco.mjtWarning(w).name for w, n in enumerate(batch.get_data(j).warning.number) if n]
            if warned or not qvel_max[j] < max(1e3, 10.0 * no_load[j]):  # ten times its fastest motor's no-load speed
                failures.append((overlays[i], f"{warned or ''} max |qvel| {qvel_max[j]:.3g}"))
    return failures


@settings(max_examples=4, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(_overlay, min_size=TWINS_PER_EXAMPLE, max_size=TWINS_PER_EXAMPLE), st.integers(0, 2**31 - 1))
def test_property_stable_for_every_in_bounds_actuator_and_any_control(overlays, seed):
    """208 random twins per run: friction (0 included), Stribeck velocity, gap and gap damping, rotor inertia, bristle
    stiffness, k_phi, R, L, gear and V_max within their documented bounds (plir_twin/schema.py; armature, motor_constant
    and resistance narrowed so that J R / k_phi^2 >= 1.6 ms), controls within ctrlrange, 60 s at 1 ms each, with no MuJoCo
    warning and speeds below ten times the motors' no-load speeds."""
    failures = _unstable(overlays, seed)
    assert not failures, f"{len(failures)} of {len(overlays)} diverged, first: {failures[0]}"


#: Issue 31 item 3 over the rest of the documented bounds: the geometry (lengths, the parts' shapes, from which the links'
#: inertias follow: model/mjcf.py), the masses and the line's rotation (plir_twin/schema.py).
GEOMETRY_PARAMETERS = (*(f"geometry.{k}" for k in _GEOMETRY_BOUNDS), "mass.gripper", "mass.arm", "mass.core", "line.damping", "line.friction")
#: the parameters of the rules between geometry values (params._consistent), dropped in this order until an overlay holds them
_RULED = ("geometry.arm_collision_offset", "geometry.arm_radius", "geometry.gripper_height", "geometry.roller_radius", "geometry.roller_radius_fraction",
          "geometry.line_radius", "geometry.roller_clearance", "geometry.home_spacing", "geometry.core_length", "geometry.arm_length",
          "geometry.core_drop", "geometry.core_box_top")
GEOMETRY_SECONDS = 5.0  # x 52 twins x 4 examples: 208 twins per run, a twelfth of the actuator property's simulated time


def _any_value(name: str):
    """A strategy for parameter ``name`` within its documented bounds: a bound, or log-uniform (down to 1e-6 of the top)."""
    s = spec(name)
    lo, hi = s.minimum, s.maximum
    floor = max(lo, hi * 1e-6)
    log = st.floats(math.log(floor), math.log(hi)).map(lambda x: min(max(math.exp(x), lo), hi))
    return st.one_of(st.sampled_from(sorted({lo, hi})), log)


def _holds(overlay: dict) -> bool:
    from plir_twin.exceptions import ParameterError

    try:
        P.replace(overlay)
        return True
    except ParameterError:
        return False


def _consistent(overlay: dict) -> dict:
    """``overlay`` with the fewest geometry values dropped that break a rule between them (the gripper encloses its
    rollers, the arm starts at its edge and is rod-like, the home pose): the first one of _RULED whose dropping makes it
    hold, else the first present, again."""
    ov = dict(overlay)
    while not _holds(ov):
        present = [n for n in _RULED if n in ov]
        assert present, f"no consistent overlay left of {overlay}"
        ov.pop(next((n for n in present if _holds({k: v for k, v in ov.items() if k != n})), present[0]))
    return ov


#: 3 or more of the parameters per twin (hypothesis's simplest example: the first three at their lower bounds)
_geometry_overlay = st.lists(st.sampled_from(GEOMETRY_PARAMETERS), min_size=3, max_size=len(GEOMETRY_PARAMETERS), unique=True).flatmap(
    lambda names: st.fixed_dictionaries({n: _any_value(n) for n in names})).map(_consistent)


@settings(max_examples=4, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(_geometry_overlay, min_size=TWINS_PER_EXAMPLE, max_size=TWINS_PER_EXAMPLE), st.integers(0, 2**31 - 1))
def test_property_stable_for_every_in_bounds_geometry_mass_and_line(overlays, seed):
    """208 random twins per run: every geometry value (arm and core lengths, drops, the parts' shapes and so the links'
    inertias), the three masses and the line's damping and friction within their documented bounds (plir_twin/schema.py,
    with the rules between them of params.py), controls within ctrlrange, 5 s at 1 ms each: no MuJoCo warning, speeds
    below ten times the motors' no-load speeds."""
    assert all(ov for ov in overlays)  # every twin varies some of the parameters (of the 3 or more drawn, a rule drops few)
    failures = _unstable(overlays, seed, GEOMETRY_SECONDS)
    assert not failures, f"{len(failures)} of {len(overlays)} diverged, first: {failures[0]}"


def test_geometry_corners_of_the_bounds_are_stable():
    """The corners of the geometry and mass bounds that load the joints most and least (every length and mass at its top,
    and at its bottom, each with the line undamped and at its top damping), 10 s of the same random controls."""
    lo = {n: spec(n).minimum for n in GEOMETRY_PARAMETERS} | {"geometry.core_box_top": 0.01}  # the core box needs a height
    hi = {n: spec(n).maximum for n in GEOMETRY_PARAMETERS} | {"geometry.roller_clearance": 0.04,  # the rollers inside the gripper
                                                                "geometry.arm_collision_offset": 0.4}  # a capsule along the arm
    corners = [{**c, "line.damping": d, "line.friction": f} for c in (lo, hi) for d, f in ((0.0, 0.0), (100.0, 100.0))]
    assert [_consistent(ov) for ov in corners] == corners  # each holds every rule between the values as it is
    assert _unstable(corners, 0, 10.0) == []


def test_in_bound_geometry_the_compiler_refuses_is_refused_naming_the_keys():
    """Two in-bound corners the property found that MuJoCo refused with a traceback: an arm 0.15 m long and 0.1 m in
    radius ('inertia must satisfy A + B >= C': the arm's inertia is a thin rod's, physical only for L >= sqrt(3) r), and
    geometry.arm_collision_offset = 0.25 m on the default arm ('fromto points too close': the detached arm's collision
    capsule from the offset to the gripper's edge, 0.36 - 0.22 / 2 = 0.25 m, has no length). Refused by the parameter
    check now, naming the keys; just inside each rule the model compiles."""
    from plir_twin.exceptions import ParameterError

    with pytest.raises(ParameterError, match=r"geometry.arm_collision_offset \(0.25 m\) must leave at least 1 mm of the arm's collision capsule"):
        Params({"geometry.arm_collision_offset": 0.25})
    m = _robot(P.replace({"geometry.arm_collision_offset": 0.249}))
    assert m.geom("front_arm").size[1] == pytest.approx(0.0005, abs=1e-9)  # a capsule of 1 mm: half-length 0.5 mm

    with pytest.raises(ParameterError, match=r"geometry.arm_length \(0.15 m\) must be at least sqrt\(3\) x geometry.arm_radius \(0.1 m\)"):
        Params({"geometry.arm_radius": 0.1, "geometry.arm_length": 0.15})
    m = _robot(P.replace({"geometry.arm_radius": 0.1, "geometry.arm_length": 0.1733}))  # just above sqrt(3) x 0.1: compiles
    assert m.body("rear_arm").inertia[1] + m.body("rear_arm").inertia[2] >= m.body("rear_arm").inertia[0]


def test_what_the_narrowed_motor_bounds_exclude_diverges():
    """Issue 31 item 3: inside the old bounds, a 0.1 g cm^2 rotor (J R / k_phi^2 = 28 us with Table A.1's k_phi and R) or
    k_phi = 1 N m/A (J R / k_phi^2 = 20 us) diverged at the 1 ms step under control noise; they are refused now, and the
    corner of the new bounds (J R / k_phi^2 = 1.6 ms) runs Menagerie's noise without a warning."""
    from dataclasses import replace

    from plir_twin.exceptions import ParameterError
    from plir_twin.model.actuator import Actuator

    for key, value in (("armature", 1e-8), ("motor_constant", 1.0), ("resistance", 0.01)):
        with pytest.raises(ParameterError, match=key):
            Params({f"rear_arm.{key}": value})

    def noise_run(**values):  # the dcmotors rebuilt with ``values`` past the parameter check
        spec_ = build_spec(P, "front", scene=False)
        for name in configuration("front").joints:
            replace(Actuator.of(P, name), **values).set_dcmotor(spec_.actuator(name))
        return menagerie_steps(spec_.compile(), 10.0)

    for values in ({"armature": 1e-8}, {"motor_constant": 1.0}):
        t, warnings = noise_run(**values)
        assert warnings and t < 10.0, values
    t, warnings = noise_run(armature=2e-6, motor_constant=0.04, resistance=0.5)
    assert warnings == [] and t >= 10.0

"""plir_twin.env: the dm_env contract, bit-identity with plir simulate, the action bounds, seeds and observations."""

import functools
import json
import subprocess
import sys
import unittest

import mujoco
import numpy as np
import pytest
from conftest import ROOT
from dm_env import test_utils

from plir_twin import env as twin_env
from plir_twin.model.mjcf import build_model
from plir_twin.params import Params
from plir_twin.scenario import load as load_scenario
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.dynamics import charge
from plir_twin.sim.solver import solve

CLAMP = ROOT / "experiments" / "scenarios" / "clamp.toml"
SHORT = {"pre_hold_s": 0.1, "post_hold_s": 0.1}  # a short protocol for the contract tests


@functools.lru_cache(maxsize=1)
def clamp_command():
    return solve(load_scenario(CLAMP)).command


def episode(env, agent):
    """All observations of one episode (reset included), stacked per key, and the rewards."""
    ts = env.reset()
    obs, rewards = [ts.observation], []
    while not ts.last():
        ts = env.step(agent(ts))
        obs.append(ts.observation)
        rewards.append(ts.reward)
    return {k: np.array([o[k] for o in obs]) for k in obs[0]}, np.array(rewards)


class _Contract(test_utils.EnvironmentTestMixin):
    options: dict = {}

    def make_object_under_test(self):
        return twin_env.load(clamp_command(), **SHORT, **self.options)

    def make_action_sequence(self):  # random actions to the end of an episode and into the next one
        rng = np.random.default_rng(0)
        spec = self.environment.action_spec()
        for _ in range(self.environment.task.frames + 2):
            yield rng.uniform(spec.minimum, spec.maximum)


class SetpointContractTest(_Contract, unittest.TestCase):
    options = {}


class VoltageLabContractTest(_Contract, unittest.TestCase):
    options = {"action": "voltage", "sensors": "lab", "faults": 0.05, "seed": 2, "privileged": True}


def _assert_reproduces(record, obs, env):
    """The environment's PID episode is the record, frame by frame and bit for bit."""
    assert obs["angles"].shape == record.theta.shape
    np.testing.assert_array_equal(obs["link_angles"], record.theta)
    np.testing.assert_array_equal(obs["angles"], record.signals["theta_meas"])
    np.testing.assert_array_equal(obs["currents"], record.signals["current_meas"])
    np.testing.assert_array_equal(obs["armature_currents"], record.signals["current_signed"])
    np.testing.assert_array_equal(obs["qpos"], record.signals["qpos"])
    np.testing.assert_array_equal(obs["qvel"], record.signals["qvel"])
    np.testing.assert_array_equal(obs["battery_current_true"][:, 0], record.battery_current)
    np.testing.assert_array_equal(obs["time"][:, 0], record.time_s)
    np.testing.assert_array_equal(obs["commanded_angles"], record.signals["theta_cmd"])
    assert env.task.trajectory_window_s == record.trajectory_window_s


def test_pid_agent_reproduces_simulate_bit_for_bit():
    command = clamp_command()
    record = simulate(command)
    env = twin_env.load(CLAMP, privileged=True)  # from the scenario file: solved as plir simulate does
    obs, rewards = episode(env, twin_env.pid_agent)
    _assert_reproduces(record, obs, env)
    # ideal sensors: the measured battery current is the true one, and its charge over the window is J
    J = charge(obs["time"][:, 0], obs["battery_current"][:, 0], Params()["battery.component_current"], env.task.trajectory_window_s)
    assert abs(J - record.charge_C) <= 1e-12
    assert abs(env.task.charge_C() - record.charge_C) <= 1e-12
    # the default reward: minus the step's charge minus the tracking term; the steps' charges sum to the run's
    assert -rewards.sum() > record.closed_loop.charge_run_C
    env2 = twin_env.load(command, tracking_weight=0.0)
    _, charge_only = episode(env2, twin_env.pid_agent)
    assert abs(-charge_only.sum() - record.closed_loop.charge_run_C) < 1e-9


def test_pid_agent_reproduces_simulate_with_lab_sensors_and_faults():
    command = clamp_command()
    record = simulate(command, options=Options(seed=3, ideal_sensors=False, faults=0.01))
    assert record.closed_loop.dropped_packets > 0  # the fault path is exercised
    env = twin_env.load(command, sensors="lab", seed=3, faults=0.01, privileged=True)
    obs, _ = episode(env, twin_env.pid_agent)
    _assert_reproduces(record, obs, env)
    assert not np.array_equal(obs["angles"], obs["link_angles"])  # quantised and noisy
    assert abs(env.task.charge_C() - record.charge_C) <= 1e-12


def test_voltage_actions_within_bounds():
    env = twin_env.load(clamp_command(), action="voltage", **SHORT)
    spec = env.action_spec()
    vmax = np.array([Params()[f"{j}.supply_voltage"] for j in env.task.joints])
    np.testing.assert_array_equal(spec.maximum, vmax)
    np.testing.assert_array_equal(spec.minimum, -vmax)
    m = env.physics.model.ptr
    assert (m.actuator_ctrlspec == int(mujoco.mjtCtrlInput.mjINPUT_VOLTAGE)).all() and m.actuator_ctrllimited.all()
    np.testing.assert_array_equal(m.actuator_ctrlrange, np.column_stack([-vmax, vmax]))
    # out-of-range voltages are clipped to the supply: the same episode as the bounded actions
    big = np.array([100.0, -100.0, 50.0, -50.0])
    obs_big, _ = episode(env, lambda ts: big)
    obs_clip, _ = episode(env, lambda ts: np.clip(big, spec.minimum, spec.maximum))
    np.testing.assert_array_equal(obs_big["angles"], obs_clip["angles"])
    ctrl = env.task.history()["ctrl"]
    assert (np.abs(ctrl) <= vmax).all() and (np.abs(ctrl) == vmax).all()
    # a voltage drives the winding: after a few frames the current is about (V - K omega) / R
    env.reset()
    v = np.array([3.0, -2.0, 1.0, 4.0])
    for _ in range(3):
        ts = env.step(v)
    p, lay, d = Params(), env.physics.layout, env.physics.data
    K, R, gear = (np.array([p[f"{j}.{k}"] for j in env.task.joints]) for k in ("motor_constant", "resistance", "gear"))
    np.testing.assert_allclose(ts.observation["currents"], (v - K * gear * d.qvel[lay.motor_v]) / R, rtol=0.05)


def test_setpoint_model_ctrlrange_is_set_and_changes_only_the_clamp():
    base = build_model(Params(), "front")
    m = twin_env.env_model(Params(), "front", "setpoint")
    assert m.actuator_ctrllimited.all()
    K, R, vmax = base.actuator_gainprm[:, 1], base.actuator_gainprm[:, 0], base.actuator_gainprm[:, 7]
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], 2 * K * vmax / R)
    differ = [name for name in dir(base) if not name.startswith("_") and isinstance(getattr(base, name), np.ndarray)
              and not np.array_equal(getattr(base, name), getattr(m, name))]
    assert differ == []  # the shared model carries the same ctrlrange since issue 30 (models/README.md)
    env = twin_env.load(clamp_command(), **SHORT)
    spec = env.action_spec()
    p = Params()
    np.testing.assert_array_equal(spec.minimum, [p[f"{j}.range_min"] for j in env.task.joints])
    np.testing.assert_array_equal(spec.maximum, [p[f"{j}.range_max"] for j in env.task.joints])


def test_seeds_give_identical_episodes():
    def env(seed):
        return twin_env.load(clamp_command(), sensors="lab", faults=0.05, seed=seed, **SHORT)

    def run(e, episodes=1):
        agent = twin_env.random_agent(e.action_spec(), seed=7)
        return [episode(e, agent) for _ in range(episodes)]

    (a_obs, a_rew), = run(env(3))
    (b_obs, b_rew), = run(env(3))
    for k in a_obs:
        np.testing.assert_array_equal(a_obs[k], b_obs[k])
    np.testing.assert_array_equal(a_rew, b_rew)
    (c_obs, _), = run(env(4))
    assert not np.array_equal(a_obs["currents"], c_obs["currents"])
    # episode i draws from seed + i: seed 3's second episode is seed 4's first
    e3 = env(3)
    first, second = episode(e3, twin_env.pid_agent), episode(e3, twin_env.pid_agent)
    assert e3.task.episode_seed == 4
    fourth = episode(env(4), twin_env.pid_agent)
    np.testing.assert_array_equal(second[0]["currents"], fourth[0]["currents"])
    assert not np.array_equal(first[0]["currents"], second[0]["currents"])


def test_observations_hold_no_privileged_state_unless_asked():
    env = twin_env.load(clamp_command(), **SHORT)
    ts = env.reset()
    assert set(ts.observation) == set(twin_env.twin.MEASURED) == set(env.observation_spec())
    assert not set(ts.observation) & set(twin_env.twin.PRIVILEGED)
    assert ts.observation["angles"].shape == (4,) and ts.observation["battery_current"].shape == (1,)
    env = twin_env.load(clamp_command(), privileged=True, **SHORT)
    ts = env.reset()
    assert set(ts.observation) == set(twin_env.twin.MEASURED) | set(twin_env.twin.PRIVILEGED)
    assert ts.observation["qpos"].shape == (env.physics.model.nq,)


def test_bad_options_are_refused():
    from plir_twin.exceptions import ParameterError

    for kw in ({"action": "torque"}, {"sensors": "perfect"}, {"faults": 2.0}, {"seed": -1}):
        with pytest.raises(ParameterError):
            twin_env.load(clamp_command(), **kw)


def test_env_agents_quick(tmp_path):
    proc = subprocess.run([sys.executable, "experiments/env_agents.py", "--quick", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    pid, rnd = metrics["PID (commanded set-points)"], metrics["random voltages"]
    assert pid["return"] > rnd["return"] and pid["tracking_rms_rad"] < 0.05
    assert f"{pid['charge_C']:.3f}" in (tmp_path / "report.md").read_text()
    assert "PID" in proc.stdout and "random" in proc.stdout
    assert (tmp_path / "pid_agent.mp4").stat().st_size > 10_000


def test_overlay_params(tmp_path):
    overlay = tmp_path / "overlay.toml"
    overlay.write_text("[actuator.rear_arm]\nstatic_friction = 0.047\n\n[battery]\ncomponent_current = 0.9\n")
    p = Params().with_overlay(overlay)
    record = simulate(clamp_command(), p, Options(pre_hold_s=0.1, post_hold_s=0.1))
    env = twin_env.load(clamp_command(), params=overlay, privileged=True, **SHORT)
    assert env.task.params == p
    obs, _ = episode(env, twin_env.pid_agent)
    _assert_reproduces(record, obs, env)
    assert abs(env.task.charge_C() - record.charge_C) <= 1e-12

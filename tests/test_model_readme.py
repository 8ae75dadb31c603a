"""models/README.md's figures of what the PID path sees against the ctrlrange (plir_twin.model.readme, issue 30 item 5).

The sentence names the worst case of the bundled scenarios (its current command's peak over the stall current V_max / R)
and the case of the highest link speed over no-load speed; each is rerun here as ``plir simulate`` runs it (the scenario's
avoidance, the time-scaled command, the closed loop on the full twin) and its figure checked against the number parsed
from the generated text, so the README and this test cannot drift apart.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.apps.cli.common import with_avoidance
from plir_twin.model.readme import parameter_table
from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.scenario import load as load_scenario
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.dynamics import Limits
from plir_twin.sim.solver import solve

CURRENT = re.compile(r"current command peaks at (?P<lab>\d+\.\d+) x the stall current V_max / R \(`(?P<scenario>\w+)`, joint "
                     r"`(?P<joint>\w+)`, lab sensors; (?P<ideal>\d+\.\d+) x there with ideal sensors\)")
SPEED = re.compile(r"the link speed at (?P<lab>\d+\.\d+) x no-load speed \(k_phi gear \|omega\| / V_max; `(?P<scenario>\w+)`, "
                   r"joint `(?P<joint>\w+)`, lab sensors\)")
LAB = re.compile(r"`--sensors lab --faults (?P<faults>\d+\.\d+) --seed (?P<seed>\d+)`")


def _claim(pattern: re.Pattern) -> dict:
    """The named groups of ``pattern`` in the generated models/README.md (whitespace and line breaks folded)."""
    text = " ".join(parameter_table().split())
    match = pattern.search(text)
    assert match is not None, f"models/README.md no longer has the sentence {pattern.pattern!r}"
    return match.groupdict()


def _peaks(scenario: str, options: list[Options]) -> list[tuple[np.ndarray, np.ndarray, tuple[str, ...]]]:
    """Per rollout: (peak |current command| / (V_max / R), peak |link speed| / (V_max / (k_phi gear)), joints), (4,) each."""
    p = Params()
    sc = with_avoidance(load_scenario(ROOT / "experiments" / "scenarios" / f"{scenario}.toml"), p)
    twin = Twin(p, sc.gripper)
    command = solve(sc, twin).command
    out = []
    for option in options:
        rec = simulate(command, twin, option)
        lim = Limits.from_params(twin.params, rec.command.joints)
        stall_A = lim.supply_voltage / lim.resistance
        no_load = lim.supply_voltage / (lim.motor_constant * lim.gear)
        out.append((np.abs(rec.signals["current_cmd"]).max(axis=0) / stall_A, np.abs(rec.theta_dot).max(axis=0) / no_load,
                    tuple(rec.command.joints)))
    return out


def _lab() -> Options:
    claim = _claim(LAB)
    return Options(seed=int(claim["seed"]), faults=float(claim["faults"]), ideal_sensors=False)


def test_readme_s_worst_current_command_is_what_clamp_auto_s_closed_loop_gives():
    claim = _claim(CURRENT)
    (lab, _, joints), (ideal, _, _) = _peaks(claim["scenario"], [_lab(), Options()])
    j = joints.index(claim["joint"])
    # the named joint is the case's peak, beyond the ctrlrange's 2 x (the PID path reaches it) in both sensor models
    assert int(np.argmax(lab)) == j and int(np.argmax(ideal)) == j
    assert lab[j] == pytest.approx(float(claim["lab"]), abs=0.005)
    assert ideal[j] == pytest.approx(float(claim["ideal"]), abs=0.005)
    assert min(lab[j], ideal[j]) > 2.0


def test_readme_s_peak_link_speed_is_what_clamp_s_closed_loop_gives():
    claim = _claim(SPEED)
    ((_, speed, joints),) = _peaks(claim["scenario"], [_lab()])
    j = joints.index(claim["joint"])
    assert int(np.argmax(speed)) == j
    assert speed[j] == pytest.approx(float(claim["lab"]), abs=0.005)
    assert speed.max() < 1.0  # below no-load speed: there the ctrlrange's clip changes nothing (the sentence before)

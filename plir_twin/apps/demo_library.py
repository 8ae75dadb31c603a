"""The demo's recall from the manoeuvre library (issue 29, item 5): what a robot meeting the clamp would run.

:func:`recall` opens the library the package ships for the suspension clamp and the spacer
(``plir_twin/data/library/clamp_spacer/``, built by ``plir library build plir_twin/data/library/clamp_spacer.toml``:
3 x 3 dimension points per class and gripper), asks it for Section 6.1's clamp (the class's
default dimensions) with :class:`plir_twin.library.query.Querier`, and sets each pass's answer beside the demo's
from-scratch planner + ITO + spacetime of the same pass: the closed-loop J, the limits, the clearance, what the
computing cost (I_C x its wall time on this machine, Section 4.3.3) and every risk figure of the perturbed twins.
:func:`markdown` is the report's section. A library built for another parameter set is not asked (the demo says so).
"""

from __future__ import annotations

import numpy as np

from plir_twin.resources import data_path
from plir_twin.tables import markdown_table

#: The prebuilt library the demo answers from (shipped in the package) and the spec that rebuilds it.
LIBRARY = ("library", "clamp_spacer")
SPEC = "plir_twin/data/library/clamp_spacer.toml"
REBUILD = f"plir library build {SPEC} --out plir_twin/data/library/clamp_spacer --workers 2"
CLASS = "suspension_clamp"


def _instance():
    """Section 6.1's clamp as a query: the class's default dimensions."""
    from plir_twin.library.classes import get
    from plir_twin.scenario import parse

    cls = get(CLASS)
    dims = {d.name: d.default for d in cls.dimensions}
    return parse({"name": "Suspension clamp (Section 6.1), from the library", "instance": {"class": CLASS, "dimensions": dims}}, "plir demo")


def _scratch(row: dict, I_C: float, checked: dict | None) -> dict:
    """The from-scratch pass's figures (a demo manoeuvre row): J, limits, clearance, computing time and charge, its
    ensemble on the library's distribution (``checked``) and the demo's own 64 lab-sensor twins."""
    ito_s = (row.get("planner_ito") or {}).get("wall_s") or 0.0
    wall = float(row["plan_s"] + ito_s + row["optimiser"].get("wall_s", 0.0))
    e = row["ensemble"]
    lab = {"samples": e["samples"], "sensors": e["sensors"], "p_limit": e["p_limit"], "p_collision": e["p_collision"],
           "p_clearance_below": e["p_clearance_below"], "charge_p95_C": e["charge_p95_C"]}
    return {"charge_C": row["charge_simulated_C"], "duration_s": row["duration_s"], "limit_ratio": row["limit_ratio"],
            "clearance": row["clearance"], "computing_s": wall, "computing_charge_C": I_C * wall, "ensemble": checked or lab,
            "ensemble_lab_sensors": lab if checked else None}


def _checked(lib, run, params) -> dict | None:
    """The from-scratch pass's command (``run``: (its scenario, its command) or None) on the twins the library's entries
    were checked on (the spec's distribution, samples and held-out seed), for a like-for-like comparison."""
    from plir_twin.library.compute import distribution_of, ensemble, spec_distribution

    if run is None:
        return None
    sc, command = run
    rob = lib.spec.get("robust", {})
    return ensemble(command, sc, params, distribution_of(f"models/{spec_distribution(lib.spec)}"), int(rob.get("samples", 32)), int(rob.get("holdout_seed", 1)))


def _answer(p: dict, entry_metrics: dict, share: float, I_C: float) -> dict:
    """A library pass's figures (``p``: a query pass summary) with the stored entry's ensembles."""
    lab = entry_metrics.get("ensemble_lab_sensors")
    return {"entry": p["entry"], "distance": p["distance"], "interpolated": p["interpolated"], "refined": p["refined"],
            "charge_C": p["charge_C"], "duration_s": p["duration_s"], "limit_ratio": p["limit_ratio"]["closed_loop"],
            "clearance": p["clearance"], "computing_s": share, "computing_charge_C": I_C * share, "success": p["success"], "reason": p["reason"],
            "robust_step": bool((entry_metrics.get("robust") or {}).get("used")), "ensemble": p["ensemble"],
            "ensemble_lab_sensors": None if lab is None else {k: lab.get(k) for k in ("samples", "seed", "sensors", "p_limit", "p_collision",
                                                                                        "p_clearance_below", "charge_p95_C")}}


def recall(rows: list[dict], params, log, runs=None, answers: list | None = None) -> dict:
    """The library's answers for the demo's clamp beside the from-scratch ``rows`` (the demo's manoeuvre rows, front
    then rear; ``runs``: each pass's (scenario, command), played to the library's checked twins too):
    ``{"library", "rebuild", "query", "passes": [{"gripper", "scratch", "library"}], ...}``, or
    ``{"skipped": why}`` where the shipped library was built for another parameter set. ``answers``: a list that
    gets each answer's (command, boxes in its gripper's frame, the front answer's final z for the rear, else None)."""
    from plir_twin.exceptions import LibraryError
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library

    path = data_path(*LIBRARY)
    try:
        lib = Library.open(path, params)
    except LibraryError as exc:
        log(f"      the shipped library is not asked: {exc}")
        return {"library": str(SPEC), "skipped": str(exc), "rebuild": REBUILD}
    result = Querier(lib, params).query(_instance())
    s = result.summary()
    if answers is not None:
        z = float(np.asarray(result.passes[0].command.waypoints)[-1][2])
        answers += [(x.command, x.scenario.obstacles, None if x.gripper == "front" else z) for x in result.passes]
    I_C = float(params["battery.component_current"])
    by_id = {e.id: e.metrics for e in lib.entries}
    share = result.query_s / max(len(s["passes"]), 1)
    passes = []
    for row, p, run in zip(rows, s["passes"], runs or [None] * len(rows)):
        scratch = _scratch(row, I_C, _checked(lib, run, params))
        passes.append({"gripper": p["gripper"], "scratch": scratch, "library": _answer(p, by_id[p["entry"]["id"]], share, I_C)})
        a = passes[-1]["library"]
        how = "as stored" if not (a["interpolated"] or a["refined"]) else ("interpolated and refined" if a["refined"] else "interpolated")
        log(f"      {p['gripper']}: entry {a['entry']['id']} ({how}, distance {a['distance']:.3f}): J = {a['charge_C']:.2f} C "
            f"against {passes[-1]['scratch']['charge_C']:.2f} C from scratch; {'acceptable' if a['success'] else 'NOT ACCEPTABLE: ' + a['reason']}")
    log(f"      query {result.query_s * 1000:.0f} ms ({result.computing_charge_C:.4f} C of computing) against "
        f"{sum(x['scratch']['computing_s'] for x in passes):.0f} s from scratch")
    return {"library": SPEC, "rebuild": REBUILD, "instance": s["instance"], "query_s": s["query_s"], "verify_s": s["verify_s"],
            "computing_charge_C": s["computing_charge_C"], "success": s["success"], "reason": s["reason"], "passes": passes}


def _num(v, f: str = "{:.3f}") -> str:
    return "n/a" if v is None else f.format(v)


def _clear(c: dict) -> str:
    return "n/a" if not c or c.get("distance_m") is None else f"{c['distance_m'] * 1000:.1f} mm"


def _column(x: dict) -> list[str]:
    lim, ens = x["limit_ratio"], x["ensemble"]
    lab = x.get("ensemble_lab_sensors")
    risks = lambda e: [_num(e["p_limit"].get(k)) for k in ("torque", "speed", "current")] + [  # noqa: E731
        _num(e["p_collision"]), _num(e["p_clearance_below"]), _num(e["charge_p95_C"], "{:.2f}")]
    rows = [f"{x['charge_C']:.2f}", f"{x['duration_s']:.2f}", ", ".join(f"{k} {v:.2f}" for k, v in lim.items()),
            _clear(x["clearance"].get("commanded")), _clear(x["clearance"].get("simulated")),
            f"{x['computing_s']:.3f} s", f"{x['computing_charge_C']:.4f}", f"{ens['samples']}, {ens.get('sensors', 'ideal')} sensors"]
    rows += risks(ens)
    rows += ["n/a" if lab is None else f"{lab['samples']}, lab sensors"]
    rows += risks(lab) if lab else ["n/a"] * 6
    return rows


#: The comparison table's rows (labels of their own: the report's other tables have rows of the same quantities).
LABELS = ["J on the closed loop [C]", "duration [s]", "limit ratios on the closed loop (torque, speed, current)", "commanded path's clearance",
          "simulated path's clearance", "computing time (this machine)", "computing charge, I_C x that time [C]", "checked twins",
          "checked twins: P(torque limit broken)", "checked twins: P(speed limit broken)", "checked twins: P(current limit broken)",
          "checked twins: P(collision)", "checked twins: P(clearance below)", "checked twins: J 95th percentile [C]",
          "twins with the lab's sensor model (reported)", "lab-sensor twins: P(torque limit broken)", "lab-sensor twins: P(speed limit broken)",
          "lab-sensor twins: P(current limit broken)", "lab-sensor twins: P(collision)", "lab-sensor twins: P(clearance below)",
          "lab-sensor twins: J 95th percentile [C]"]


def markdown(lib: dict) -> str:
    """The report's section: the library's answer beside the from-scratch spacetime, per pass, every risk figure."""
    if "skipped" in lib:
        return f"**The manoeuvre library** was not asked: {lib['skipped']}. Rebuild it for this parameter set: `{lib['rebuild']}`.\n\n"
    header, cols = ["quantity"], []
    for x in lib["passes"]:
        e = x["library"]["entry"]
        header += [f"{x['gripper']}: from scratch (planner + ITO + spacetime)", f"{x['gripper']}: library entry {e['id']}"]
        cols += [_column(x["scratch"]), _column(x["library"])]
    table = markdown_table(header, [[label] + [c[i] for c in cols] for i, label in enumerate(LABELS)])
    how = "; ".join(f"{x['gripper']}: {'robust step used' if x['library']['robust_step'] else 'nominal optimum kept'}, "
                    f"{'acceptable' if x['library']['success'] else 'not acceptable: ' + x['library']['reason']}" for x in lib["passes"])
    return f"""## The manoeuvre library: what a robot would run

A robot meeting a clamp of a known class recalls a stored manoeuvre instead of optimising one (Chapter 3's
introduction, Section 4.4). The package ships a library for the suspension clamp and the spacer (`{lib['library']}`:
3 x 3 dimension points per class, both grippers; rebuilt by `{lib['rebuild']}`): each entry was planned and optimised on the closed loop
as the demo's passes are, then played to perturbed twins, and where more than 5% of them broke a limit, collided or
came closer than the clearance, replaced by the robust optimiser's result (ITO on the largest J^P over
32 twins), checked again on 32 held-out twins. `pass_library_side.mp4` shows the answers rolled out on the closed-loop
twin (side camera), the pass the robot would make. Recalling Section 6.1's clamp took {lib['query_s'] * 1000:.0f} ms
({lib['computing_charge_C']:.4f} C of computing at I_C; verify rollouts {lib['verify_s'] * 1000:.0f} ms, not counted). {how}.

The checked twins have the identification's parameter spread alone (ideal sensors, no dropped packets); with the
lab's sensor model every perturbed twin breaks the speed and current limits whatever the manoeuvre (the rows
"lab-sensor twins", its packets included; `models/uncertainty_parameters.toml` gives the measurements and the
cause, an open defect of the sensor model's noise amplitudes, which the dissertation does not print). The from-scratch
columns' checked twins are the same 32 (the library's held-out seed); their lab rows are the demo's 64. Simulated: the twin (MuJoCo), not hardware.

{table}

"""

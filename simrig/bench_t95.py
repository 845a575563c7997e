"""``t95_s`` and ``optimum_wob0_kg`` of a bench run: how fast the controller got near the plant's optimum.

The plant's objective is evaluated on the model (:mod:`simrig.optimum`) at the controller's base
WOB0 (and RPM0 for the WOB+RPM seeker) of every controller row, in the layer the bit is in (the
depth below the tag point; the tag is on the rock top). "95 %" is 95 % of the way from the
objective at the starting WOB0 (first row of ``excite``) to the plant's optimum in that layer,
the definition of ``benchmarks/es_convergence.py``. ``t95_s`` is the rig time from the start of
``optimize`` to the first row after which the objective stays there until the end of
``optimize`` (0 if it already was; None if never). ``t95_excite_s`` counts from the start of
``excite`` instead, so it includes a warm start's step test (which runs in ``excite``).
``final_objective`` is the model's objective at the last WOB0/RPM0 of ``optimize`` and
``objective_gap_percent`` its distance from ``optimum_objective`` in % of the optimum.
"""

from __future__ import annotations

import math
from typing import Any

from simrig.formations import by_name
from simrig.optimum import MAXIMISED, lab_objective, lab_optimum

#: Lab limits the controller uses by default (controller.runconfig): WOB max, RPM range.
WOB_MAX_KG = 45.0
RPM_RANGE = (60.0, 250.0)
LAB_WOB_RPM_TORQUE_LIMIT_NM = 5.5


def objective_of(options: dict[str, Any]) -> str:
    """The objective the controller optimised: the ``objective`` option, else the seeker's default."""
    chosen = options.get("objective")
    if chosen:
        return str(chosen)
    return "mse" if options.get("seeker") == "wob_rpm" else "rop_mu_wob"


def t95_fields(ctl: list[tuple[float, dict[str, Any]]], options: dict[str, Any]) -> dict[str, Any]:
    """``t95_s``, ``t95_excite_s``, ``optimum_wob0_kg`` (and ``optimum_rpm0`` for WOB+RPM) of a run."""
    out: dict[str, Any] = {"t95_s": None, "t95_excite_s": None, "optimum_wob0_kg": None}
    try:
        stack = by_name(str(options.get("formation", "A")))
    except Exception:  # noqa: BLE001 - an unknown formation in old metadata: nothing to judge against
        return out
    founder = options.get("founder", True) not in (False, "off", None)
    objective = objective_of(options)
    two_d = options.get("seeker") == "wob_rpm"
    rpm = float(options.get("rpm", 200.0))
    torque = options.get("torque_limit_nm")
    if torque is None and two_d:
        torque = LAB_WOB_RPM_TORQUE_LIMIT_NM
    optima = {}
    for layer in stack.layers:
        optima[layer.rock.name] = lab_optimum(layer.rock, founder and layer.founder, objective, rpm,
                                              wob_max_kg=WOB_MAX_KG, rpm_range=RPM_RANGE if two_d else None,
                                              torque_limit_nm=torque, rpm_step=2.0)
    excite = [(t, o) for t, o in ctl if o.get("phase") == "excite"]
    optimize = [(t, o) for t, o in ctl if o.get("phase") == "optimize"]
    end_layer = _layer(stack, optimize[-1][1] if optimize else (ctl[-1][1] if ctl else {}))
    if end_layer is not None:
        best = optima[end_layer.rock.name]
        out["optimum_wob0_kg"] = round(best.wob_kg, 2)
        if two_d:
            out["optimum_rpm0"] = round(best.rpm, 1)
        out["optimum_objective"] = round(best.objective, 4)
    if optimize and end_layer is not None:
        last = optimize[-1][1]
        w_end, r_end = last.get("wob0_kg"), (last.get("rpm0") if two_d else rpm)
        if w_end is not None and r_end is not None:
            j_end = lab_objective(end_layer.rock, founder and end_layer.founder, objective, w_end, r_end)
            best = optima[end_layer.rock.name]
            out["final_objective"] = round(j_end, 4)
            if math.isfinite(j_end) and best.objective:
                out["objective_gap_percent"] = round(100.0 * abs(j_end - best.objective) / abs(best.objective), 2)
    if not excite or not optimize:
        return out
    sign = 1.0 if MAXIMISED[objective] else -1.0
    w_start = excite[0][1].get("wob0_kg")
    r_start = excite[0][1].get("rpm0") if two_d else rpm
    if w_start is None or r_start is None:
        return out

    def ok(o: dict[str, Any]) -> bool | None:
        layer = _layer(stack, o)
        w, r = o.get("wob0_kg"), (o.get("rpm0") if two_d else rpm)
        if layer is None or w is None or r is None:
            return None
        best = optima[layer.rock.name]
        j0 = lab_objective(layer.rock, founder and layer.founder, objective, w_start, r_start)
        target = j0 + 0.95 * (best.objective - j0)
        j = lab_objective(layer.rock, founder and layer.founder, objective, w, r)
        return math.isfinite(j) and sign * j >= sign * target

    reached: float | None = None
    for t, o in [*excite, *optimize]:
        flag = ok(o)
        if flag is None:
            continue
        if flag and reached is None:
            reached = t
        elif not flag:
            reached = None
    if reached is not None:
        t_opt, t_exc = optimize[0][0], excite[0][0]
        out["t95_s"] = round(max(0.0, reached - t_opt), 2)
        out["t95_excite_s"] = round(reached - t_exc, 2)
    return out


def _layer(stack: Any, o: dict[str, Any]) -> Any:
    depth = o.get("max_depth_m")
    layer = stack.layer_at(max(0.0, depth) if isinstance(depth, (int, float)) else 0.0)
    return layer if layer is not None else stack.layers[-1]  # through the bottom: the last rock

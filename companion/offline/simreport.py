"""Figures of a simulated encounter: the JSON summary and the table printed by ``simulate``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.core.avoider import Plan
from companion.evaluation.closed_loop import SimAutopilot
from guidance.aim import Plane
from guidance.frames import paper_angle_from_heading, wrap_pi
from guidance.sim import SimResult

SEPARATION_TOLERANCE_M = 0.01
"""Numerical slack on "never below the protected radius": the paper's path touches the circle."""

CONVERGED_TOLERANCE_RAD = 0.01
"""psi_rel counts as converged on the tangent within this."""


def engagements(result: SimResult) -> list[Plan]:
    """The plans the avoider flew (take-overs and re-plans), each as it stood last."""
    ctrl = result.controller
    if not isinstance(ctrl, SimAutopilot):
        return []
    return [ctrl.final_plan(d) for d in ctrl.plans()]


def relative_angle_history(result: SimResult, rec: Plan) -> np.ndarray:
    """Actual in-plane relative-velocity angle (rad) toward the engagement's intruder, per tick."""
    rel = result.own_vel_m_s - result.obs_vel_m_s[:, rec.aim.track_index, :]
    r2 = rec.aim.basis.to_plane(rel)
    return np.arctan2(r2[:, 1], r2[:, 0])


def _to_output_angle(angle: float, paper: bool) -> float:
    return float(paper_angle_from_heading(angle)) if paper else float(wrap_pi(angle))


def summarise(result: SimResult, paper_frame: bool = False) -> dict[str, Any]:
    """The JSON object printed by ``angleshift simulate --json``.

    With ``paper_frame`` the angles are in the paper's convention (x east, y north, counter-
    clockwise from +x), as for ``paper-2d`` and ``paper-3d``; otherwise NED headings (or, for a
    vertical-plane engagement, angles in that plane, positive down).
    """
    sc = result.scenario
    radius = sc.protected_radius_m
    min_sep_each = result.separation_m.min(axis=0)
    limit = sc.limits.max_load_factor_g
    recs = engagements(result)
    # The load factor the service answers for is the one pulled while the vehicle flew its
    # setpoints; the simulated mission's own return to its course after the hand-back is not.
    ctrl = result.controller
    flown = getattr(ctrl, "commanding", None)
    if flown is not None and len(flown) == len(result.load_factor_g) and any(flown):
        max_load = float(result.load_factor_g[np.asarray(flown, dtype=bool)].max())
    else:
        max_load = result.max_load_factor_g
    out: dict[str, Any] = {
        "scenario": sc.name,
        "frame": "paper (x east, y north, CCW from +x)" if paper_frame else "NED heading",
        "duration_s": float(result.t_s[-1]),
        "max_normal_load_factor_g": max_load,
        "max_normal_load_factor_overall_g": result.max_load_factor_g,
        "load_factor_limit_g": limit,
        "min_separation_m": float(min_sep_each.min()),
        "protected_radius_m": float(radius[int(np.argmin(min_sep_each - radius))]),
        "intruders": [
            {
                "id": body.id,
                "protected_radius_m": float(radius[j]),
                "min_separation_m": float(min_sep_each[j]),
                "time_of_min_separation_s": float(result.t_s[np.argmin(result.separation_m[:, j])]),
            }
            for j, body in enumerate(sc.intruders)
        ],
        "engagements": len(recs),
        "time_to_aim_point_s": None,
        "theta0_rad": None,
        "final_psi_rel_rad": None,
        "b1": None,
        "b1_bounds": None,
        "parameters": None,
    }
    separated = bool(np.all(min_sep_each >= radius - SEPARATION_TOLERANCE_M))
    within_limit = max_load <= limit + 1e-9
    if not recs:
        out["success"] = separated and within_limit
        out["reason"] = (
            "no threat: never engaged" if separated else "no engagement, and separation lost"
        )
        return out

    # The plan flown to its end: the last one that reached B (a re-plan replaces the first).
    rec = next((r for r in reversed(recs) if r.reached_s is not None), recs[-1])
    p = rec.params
    paper = paper_frame and rec.aim.basis.plane is Plane.HORIZONTAL
    theta0 = _to_output_angle(p.theta0_rad, paper)
    psi0 = _to_output_angle(p.psi0_rad, paper)
    b0 = float(wrap_pi(psi0 - theta0))
    out["speed_change_m_s"] = rec.speed_change_m_s
    if rec.aim.speed_change:
        out["b1_in_bounds"] = None  # a change of speed flies no eq 13: no (N, b1)
    else:
        out["parameters"] = {
            "N": p.nav_gain,
            "c": -(p.nav_gain - 1.0) * theta0,
            "b0": b0,
            "b1": p.b1_per_s,
        }
        out["b1"] = p.b1_per_s
        out["b1_bounds"] = [
            rec.b1_bounds[0],
            rec.b1_bounds[1] if math.isfinite(rec.b1_bounds[1]) else None,
        ]
        out["b1_in_bounds"] = rec.b1_bounds[0] < p.b1_per_s < rec.b1_bounds[1]
    out["theta0_rad"] = theta0
    out["psi0_rad"] = psi0
    out["turn"] = rec.turn_word
    out["heading_shift_deg"] = math.degrees(rec.heading_shift_rad)
    out["tangent_side"] = rec.aim.side
    out["plane"] = rec.aim.basis.plane.value
    out["threat"] = sc.intruders[rec.aim.track_index].id
    out["t_reach_predicted_s"] = rec.aim.t_reach_s
    out["start_s"] = rec.start_s
    out["aim_choice"] = rec.choice_reason
    if rec.synthesis is not None:
        s = rec.synthesis
        out["synthesis"] = {
            "feasible": s.feasible,
            "reason": s.reason,
            "predicted_peak_load_factor_g": s.predicted_peak_load_factor_g,
            "predicted_min_clearance_m": s.predicted_min_clearance_m,
            "candidates": s.candidates,
            "feasible_candidates": s.feasible_candidates,
        }
    converged = False
    if rec.reached_s is not None:
        out["time_to_aim_point_s"] = rec.reached_s - rec.start_s
        i = int(np.argmin(np.abs(result.t_s - rec.reached_s)))
        psi_final = float(relative_angle_history(result, rec)[i])
        out["final_psi_rel_rad"] = _to_output_angle(psi_final, paper)
        converged = abs(float(wrap_pi(psi_final - p.theta0_rad))) < CONVERGED_TOLERANCE_RAD
    out["handed_back"] = bool(ctrl.handed_back)
    out["avoiding_s"] = ctrl.avoiding_s()
    out["replans"] = len(recs) - 1
    handed_back = (not sc.avoidance.resume) or out["handed_back"]
    out["success"] = bool(
        separated and within_limit and rec.reached_s is not None and converged and handed_back
    )
    reasons = []
    if not separated:
        reasons.append("separation below the protected radius")
    if not within_limit:
        reasons.append("load factor over the limit")
    if rec.reached_s is None:
        reasons.append("aim point not reached")
    elif not converged:
        reasons.append("relative velocity not on the tangent at B")
    if not handed_back:
        reasons.append("not handed back by the end")
    out["reason"] = "; ".join(reasons) if reasons else "aim point reached on the tangent, clear"
    return out


def format_table(summary: dict[str, Any]) -> str:
    """A short human-readable table of a summary."""

    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    rows = [
        ("scenario", summary["scenario"]),
        ("success", summary["success"]),
        ("reason", summary["reason"]),
        (
            "min separation (m)",
            f"{fmt(summary['min_separation_m'])} (protected {fmt(summary['protected_radius_m'])})",
        ),
        (
            "max normal load factor (g)",
            f"{fmt(summary['max_normal_load_factor_g'])} while avoiding, "
            f"{fmt(summary['max_normal_load_factor_overall_g'])} in the whole flight "
            f"(limit {fmt(summary['load_factor_limit_g'])})",
        ),
        ("time to aim point (s)", fmt(summary["time_to_aim_point_s"])),
        (f"theta0 (rad, {summary['frame']})", fmt(summary["theta0_rad"])),
        ("final psi_rel (rad)", fmt(summary["final_psi_rel_rad"])),
    ]
    if summary.get("parameters"):
        prm = summary["parameters"]
        rows.append(
            (
                "parameters",
                f"N={fmt(prm['N'])} c={fmt(prm['c'])} b0={fmt(prm['b0'])} b1={fmt(prm['b1'])}",
            )
        )
        lo, hi = summary["b1_bounds"]
        rows.append(("b1 bounds (eq 20)", f"({fmt(lo)}, {fmt(hi)})"))
    if summary.get("synthesis"):
        rows.append(("synthesis", summary["synthesis"]["reason"]))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)

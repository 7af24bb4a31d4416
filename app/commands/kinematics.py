"""`exoglove kinematics`: coupled joint angles and fingertip for actuator strokes."""

from __future__ import annotations

import argparse
import json

import numpy as np

from glove.kinematics import force_ratio, forward, stroke_range
from glove.params import DIGITS, default_params, load_params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("kinematics", help="joint angles and fingertip for actuator strokes")
    p.add_argument("--digit", required=True, choices=DIGITS)
    p.add_argument("--stroke", required=True, type=float, nargs="+", metavar="MM",
                   help="actuator stroke(s) in mm")
    p.add_argument("--params", default=None, help="glove parameter file (TOML)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)


def kinematics_report(digit: str, strokes_mm: list[float], params_path: str | None = None
                      ) -> dict:
    params = load_params(params_path) if params_path else default_params()
    link = params.digit(digit)
    rng = stroke_range(link, params.joint_limits)
    pose = forward(link, params.joint_limits, strokes_mm, strict=False)
    angles = pose.angles_deg()
    rows = []
    for i, stroke in enumerate(strokes_mm):
        ok = bool(pose.valid[i])
        row: dict = {"stroke_mm": stroke, "valid": ok}
        if ok:
            mcp, pip, dip = (float(a) for a in angles[i])
            row.update({"mcp_deg": mcp, "pip_deg": None if link.is_thumb else pip,
                        "dip_deg": dip,
                        "fingertip_mm": [float(v) for v in pose.tip_mm[i]],
                        "force_ratio": float(force_ratio(link, params.joint_limits,
                                                         [stroke])[0])})
        else:
            row.update({"mcp_deg": None, "pip_deg": None, "dip_deg": None,
                        "fingertip_mm": None, "force_ratio": None,
                        "reason": f"outside the valid stroke range [{rng.min_mm:.3f}, "
                                  f"{rng.max_mm:.3f}] mm"})
        rows.append(row)
    return {"digit": digit, "joint_names": ["mcp", "pip", "dip"] if not link.is_thumb
            else ["mcp", None, "ip"],
            "valid_stroke_mm": [rng.min_mm, rng.max_mm], "limited_by": rng.limited_by,
            "strokes": rows}


def _run(args: argparse.Namespace) -> int:
    if not all(np.isfinite(args.stroke)):
        raise ValueError("--stroke values must be finite numbers")
    rep = kinematics_report(args.digit, args.stroke, args.params)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    lo, hi = rep["valid_stroke_mm"]
    print(f"{args.digit}: valid stroke {lo:.2f}-{hi:.2f} mm (limited by {rep['limited_by']})")
    print(f"{'stroke mm':>10} {'MCP °':>8} {'PIP °':>8} {'DIP °':>8} {'tip x,y mm':>18} {'R(p)':>6}")
    for r in rep["strokes"]:
        if not r["valid"]:
            print(f"{r['stroke_mm']:>10.3f}  invalid: {r['reason']}")
            continue
        pip = "-" if r["pip_deg"] is None else f"{r['pip_deg']:.2f}"
        tip = "{:.1f}, {:.1f}".format(*r["fingertip_mm"])
        print(f"{r['stroke_mm']:>10.3f} {r['mcp_deg']:>8.2f} {pip:>8} {r['dip_deg']:>8.2f} "
              f"{tip:>18} {r['force_ratio']:>6.3f}")
    return 0

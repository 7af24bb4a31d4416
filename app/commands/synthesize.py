"""`exoglove synthesize`: fit the design variables to grasp landmarks (paper Sec. 2.3)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from typing import Any

from tqdm import tqdm

from glove.params import DIGITS, default_params, design_fields, load_params
from glove.synthesis import DigitSynthesis, SynthesisCfg, load_landmarks, synthesize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synthesize", help="optimize linkage dimensions against landmarks")
    p.add_argument("--landmarks", default=None,
                   help="landmark JSON (4 x 15 joint angles); default: the shipped set")
    p.add_argument("--params", default=None, help="starting glove parameter file (TOML)")
    p.add_argument("--no-rack-constraints", action="store_true",
                   help="do not enforce Eqs. 14-15 (still reported)")
    p.add_argument("--starts", type=int, default=SynthesisCfg.starts,
                   help="SLSQP starts per digit before retries (more: better optima, slower; "
                        f"default {SynthesisCfg.starts})")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)


def _design(d: DigitSynthesis) -> dict[str, float]:
    out = {}
    for name in design_fields(d.link):
        v = getattr(d.link, name)
        out[f"{name}_deg" if name.startswith("alpha") else f"{name}_mm"] = (
            math.degrees(v) if name.startswith("alpha") else v)
    return out


def _run(args: argparse.Namespace) -> int:
    params = load_params(args.params) if args.params else default_params()
    landmarks = load_landmarks(args.landmarks)
    if not 1 <= args.starts <= 50:
        raise ValueError(f"--starts must be in 1..50, got {args.starts}")
    cfg = SynthesisCfg(rack_constraints=not args.no_rack_constraints, starts=args.starts)
    bar = tqdm(total=len(DIGITS), desc="synthesis", unit="digit",
               disable=not sys.stderr.isatty(), file=sys.stderr)
    def advance(d: DigitSynthesis) -> None:
        bar.set_postfix_str(d.digit)
        bar.update(1)

    res = synthesize(params, landmarks, cfg, on_digit=advance)
    bar.close()
    report: dict[str, Any] = {
        "landmarks": res.landmarks, "seconds": res.seconds, "objective": res.objective,
        "constraints_ok": res.constraints_ok, "rack_constraints_enforced": cfg.rack_constraints,
        "digits": {
            name: {"parameters": _design(d),
                   "joint_rmse_deg": dict(zip(("cmc", "mcp", "ip") if name == "thumb"
                                              else ("mcp", "pip", "dip"), d.joint_rmse_deg,
                                              strict=True)),
                   "objective": d.objective, "constraints_ok": d.constraints_ok,
                   "violated": list(d.violated), "worst_constraint": d.worst_constraint,
                   "worst_margin": d.worst_margin, "starts_run": d.starts_run,
                   "landmark_strokes_mm":
                       list(d.landmark_strokes_mm), "iterations": d.iterations,
                   "seconds": d.seconds}
            for name, d in res.digits.items()},
        "cfg": asdict(cfg),
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"landmarks {res.landmarks}: objective {res.objective:.3f} deg, "
          f"constraints {'hold' if res.constraints_ok else 'VIOLATED'}, {res.seconds:.1f} s")
    for name, d in report["digits"].items():
        rm = ", ".join(f"{k} {v:.2f}" for k, v in d["joint_rmse_deg"].items())
        viol = f" violated: {', '.join(d['violated'])}" if d["violated"] else ""
        print(f"  {name:<7} Z={d['objective']:.3f}  RMSE deg: {rm}{viol}")
    return 0

"""`exoglove kinematics` and `exoglove synthesize` as a script would call them."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from app.cli import main
from glove.synthesis import FEASIBILITY_TOL


def test_kinematics_json(capsys):
    assert main(["kinematics", "--digit", "index", "--stroke", "0", "8", "40", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["strokes"]
    assert [r["valid"] for r in rows] == [True, True, False]
    assert rows[0]["mcp_deg"] == 0.0 and rows[1]["mcp_deg"] > 5
    assert len(rows[1]["fingertip_mm"]) == 2 and rows[2]["fingertip_mm"] is None
    assert "outside" in rows[2]["reason"]


@pytest.mark.parametrize("argv", [
    ["kinematics", "--digit", "pinky", "--stroke", "1"],
    ["kinematics", "--digit", "index", "--stroke", "abc"],
    ["kinematics", "--digit", "index"],
])
def test_kinematics_bad_options_exit_nonzero(argv):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2


def test_kinematics_nan_stroke_refused(capsys):
    assert main(["kinematics", "--digit", "index", "--stroke", "nan"]) == 2
    assert "finite" in capsys.readouterr().err


def test_synthesize_json_via_console_script(tmp_path):
    # Through the installed console script, as a user would run it.
    exe = [sys.executable, "-m", "app.cli"]
    proc = subprocess.run([*exe, "synthesize", "--json"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert set(rep["digits"]) == {"thumb", "index", "middle", "ring", "little"}
    d = rep["digits"]["middle"]
    assert set(d["joint_rmse_deg"]) == {"mcp", "pip", "dip"}
    assert {"parameters", "objective", "constraints_ok"} <= set(d)
    assert isinstance(rep["constraints_ok"], bool) and rep["seconds"] > 0
    # The default landmarks and parameters give a feasible linkage for every digit, by the
    # same check a user can repeat (constraint_margins along the recorded path).
    assert rep["constraints_ok"] is True
    for name, dig in rep["digits"].items():
        assert dig["constraints_ok"] is True and dig["violated"] == [], (name, dig)
        assert dig["worst_margin"] >= -FEASIBILITY_TOL, name
        assert all(math.isfinite(v) for v in dig["joint_rmse_deg"].values()), name

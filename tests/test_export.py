"""Export: CSV (and Parquet) files per table read back to exactly what the database holds."""

from __future__ import annotations

import csv
import json
import os
import pwd
from fractions import Fraction

import pytest

from app.cli import main
from glove.device import Fault
from sessions import Recorder, SessionStore, export
from sessions.export import TABLES, column_unit, fault_names
from sessions.synthetic import demo_history, observation


@pytest.fixture(scope="module")
def db_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "s.db"
    with SessionStore(path) as s:
        demo_history(s, "P-0001", n_sessions=2)
        demo_history_other(s)
        s.log_event(1, "safety_stop", 'over force, "little"', trial_id=1, t_s=0.3, faults=2)
    return path


def demo_history_other(store: SessionStore) -> None:
    store.create_patient("P-0002", "left", notes="other patient")
    s = store.start_session("P-0002", "demo-glove", operator="t", device_kind="sim")
    t = store.start_trial(s.id, "tip", "pen", policy_name="p", policy_version="1")
    store.end_trial(t.id, status="stopped")


def _db_rows(store: SessionStore, table: str, where: str, params=()) -> list[dict]:
    order = {"session_calibrations": "session_id, calibration_id",
             "trial_verdicts": "trial_id", "trial_divergences": "trial_id",
             "protocol_repetitions": "trial_id"}.get(table, "id")
    return list(store.db.query(f"SELECT * FROM {table} WHERE {where} ORDER BY {order}", params))


def _read_csv(path, store: SessionStore, table: str) -> list[dict]:
    """Parse a CSV back with the column types and NULL rules of its table."""
    info = {r["name"]: r for r in store.db.query(f"PRAGMA table_xinfo({table})")}
    cast = {"INTEGER": int, "REAL": float, "TEXT": str}
    out = []
    with path.open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            row.pop("fault_names", None)
            out.append({k: None if val == "" and not info[k]["notnull"]
                        else cast[info[k]["type"]](val)
                        for k, val in row.items()})
    return out


def test_session_csv_round_trip(db_path, tmp_path) -> None:
    with SessionStore(db_path, readonly=True) as store:
        files = export(store, tmp_path, session_id=1, exported_by="t1")
        assert set(TABLES) <= set(files)
        for table in TABLES:
            where = {"patients": "id = 1", "patient_changes": "patient_id = 1", "gloves": "id = 1", "sessions": "id = 1",
                     "calibrations": "id = 1", "session_calibrations": "session_id = 1",
                     "trials": "session_id = 1", "events": "session_id = 1",
                     "samples": "trial_id IN (SELECT id FROM trials WHERE session_id = 1)",
                     "trial_verdicts": "trial_id IN (SELECT id FROM trials WHERE session_id = 1)",
                     "trial_divergences": "trial_id IN"
                                          " (SELECT id FROM trials WHERE session_id = 1)",
                     "protocol_runs": "session_id = 1",
                     "hand_identifications": "patient_id = 1",
                     "protocol_repetitions": "protocol_run_id IN"
                                             " (SELECT id FROM protocol_runs WHERE session_id = 1)",
                     }[table]
            expected = _db_rows(store, table, where)
            if table == "samples":
                expected.sort(key=lambda r: (r["trial_id"], r["t_s"], r["id"]))
            assert _read_csv(files[table], store, table) == expected, table
    manifest = json.loads(files["manifest"].read_text())
    assert manifest["scope"] == "session 1" and manifest["rows"]["trials"] == 15
    assert manifest["rows"]["patient_changes"] == 1


def test_header_names_units(db_path, tmp_path) -> None:
    with SessionStore(db_path, readonly=True) as store:
        files = export(store, tmp_path, session_id=1, exported_by="t1")
    header = files["samples"].read_text().splitlines()[0].split(",")
    for col in ("t_s", "index_force_n", "index_planned_force_n", "thumb_cmc_torque_nm",
                "index_position_m", "thumb_cmc_speed_rad_s", "index_tip_force_n", "faults",
                "fault_names"):
        assert col in header
    assert column_unit("thumb_cmc_torque_nm") == "N·m" and column_unit("t_s") == "s"
    units = {(r["table"], r["column"]): r["unit"]
             for r in csv.DictReader(files["columns"].open(encoding="utf-8"))}
    assert units[("samples", "index_speed_m_s")] == "m/s"
    assert units[("trials", "peak_force_n")] == "N"
    rows = list(csv.DictReader(files["events"].open(encoding="utf-8")))
    assert rows[-1]["detail"] == 'over force, "little"'
    samples = list(csv.DictReader(files["samples"].open(encoding="utf-8")))
    assert {r["fault_names"] for r in samples} == {""}
    assert fault_names(int(Fault.OVER_FORCE | Fault.STALL)) == "OVER_FORCE|STALL"


def test_patient_scope_holds_only_that_patient(db_path, tmp_path) -> None:
    with SessionStore(db_path, readonly=True) as store:
        files = export(store, tmp_path, patient_code="P-0002", exported_by="t1")
        patients = _read_csv(files["patients"], store, "patients")
        trials = _read_csv(files["trials"], store, "trials")
        sessions = _read_csv(files["sessions"], store, "sessions")
    assert [p["code"] for p in patients] == ["P-0002"]
    assert [s["id"] for s in sessions] == [3]
    assert [t["status"] for t in trials] == ["stopped"]
    assert files["samples"].read_text().count("\n") == 1  # header only


def test_no_notes_blanks_free_text(db_path, tmp_path) -> None:
    with SessionStore(db_path) as store:
        store.update_patient("P-0002", notes="seen by Dr Who", changed_by="t")
    assert main(["export", "--db", str(db_path), "--patient", "P-0002", "--out",
                 str(tmp_path), "--no-notes"]) == 0
    for name in ("patients.csv", "patient_changes.csv", "sessions.csv"):
        assert "Dr Who" not in (tmp_path / name).read_text() and "other patient" not in (
            tmp_path / name).read_text()
    assert json.loads((tmp_path / "export.json").read_text())["notes_included"] is False


def test_parquet_round_trip(db_path, tmp_path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    with SessionStore(db_path, readonly=True) as store:
        files = export(store, tmp_path, patient_code="P-0001", fmt="parquet", exported_by="t1")
        for table in ("trials", "samples", "patients"):
            got = pq.read_table(files[table]).to_pylist()
            for row in got:
                row.pop("fault_names", None)
            where = {"trials": "session_id IN (1, 2)", "patients": "code = 'P-0001'",
                     "samples": "trial_id IN (SELECT id FROM trials WHERE session_id IN (1, 2))"
                     }[table]
            expected = _db_rows(store, table, where)
            if table == "samples":
                expected.sort(key=lambda r: (r["trial_id"], r["t_s"], r["id"]))
            assert got == expected, table
        field = pq.read_schema(files["samples"]).field("thumb_cmc_torque_nm")
        assert field.metadata[b"unit"] == "N·m".encode()


def test_cli_export(db_path, tmp_path, capsys) -> None:
    assert main(["export", "--db", str(db_path), "--session", "1", "--out",
                 str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "samples.csv").is_file()
    assert "samples.csv" in capsys.readouterr().out
    assert main(["export", "--db", str(db_path), "--patient", "P-0404", "--out",
                 str(tmp_path / "x")]) == 2
    assert "P-0404" in capsys.readouterr().err
    assert main(["export", "--db", str(tmp_path / "missing.db"), "--session", "1", "--out",
                 str(tmp_path / "y")]) == 2
    with pytest.raises(SystemExit):
        main(["export", "--db", str(db_path), "--out", str(tmp_path / "z")])  # no scope


PERIOD_US = 100_000  # the runner's 10 Hz control period


def _recorded_sim_session(path) -> int:
    """A session as the app records the simulation: the glove has no firmware ("n/a" from
    DeviceInfo), no notes, a trial whose device times are the sim's summed 1 ms steps (first
    sample after one period), ended without a stop reason, and an event without detail."""
    with SessionStore(path) as s:
        s.create_patient("P-0003", "right")
        s.register_glove("sim", "n/a")
        session = s.start_session("P-0003", "sim", operator="t", device_kind="sim")
        with Recorder(s) as rec:
            trial = rec.start_trial(session.id, "cylinder", "jar", policy_name="ddpg",
                                    policy_version="1.0")
            t = 0.0
            for _period in range(40):
                for _step in range(100):
                    t += 0.001
                rec.record(trial.id, observation(t))
            rec.log_event(session.id, "note")
            rec.end_trial(trial.id, status="completed", success=True).result(10)
        assert t != 4.0  # the drift the outside client saw (3.99999999999967)
        return session.id


def test_pandas_reads_nan_only_where_the_database_has_null(tmp_path) -> None:
    import pandas as pd  # a dev dependency: missing, this fails rather than skips
    session_id = _recorded_sim_session(tmp_path / "s.db")
    with SessionStore(tmp_path / "s.db", readonly=True) as store:
        files = export(store, tmp_path / "out", session_id=session_id, exported_by="t1")
        for table in TABLES:
            df = pd.read_csv(files[table])  # every default, as an outside client would
            order = {"session_calibrations": "session_id, calibration_id",
                     "samples": "trial_id, t_us, id",
                     "trial_verdicts": "trial_id", "trial_divergences": "trial_id",
                     "protocol_repetitions": "trial_id"}.get(table, "id")
            where = {"patients": "code = 'P-0003'", "gloves": "identity = 'sim'",
                     "patient_changes": "0", "calibrations": "0"}.get(table, "1")
            rows = list(store.db.query(f"SELECT * FROM {table} WHERE {where} ORDER BY {order}"))
            assert len(df) == len(rows), table
            for col in rows[0] if rows else []:
                db_null = [r[col] is None for r in rows]
                assert df[col].isna().tolist() == db_null, (table, col)
    (glove,) = rows_of(files["gloves"])
    assert glove["firmware_version"] == ""  # NULL: an empty field, not 'n/a'

    samples = pd.read_csv(files["samples"])
    t_us = samples["t_us"].tolist()
    assert t_us == [k * PERIOD_US for k in range(40)]  # from 0, exact multiples of the period
    assert samples["t_s"].tolist() == [u / 1_000_000 for u in t_us]
    # The text itself is exact: an integer number of periods, checked without floats.
    for k, row in enumerate(rows_of(files["samples"])):
        micro = Fraction(row["t_s"]) * 1_000_000
        assert micro.denominator == 1 and micro.numerator == k * PERIOD_US, row["t_s"]


def rows_of(path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))



def test_hand_stiffness_and_damping_carry_their_own_units(db_path, tmp_path) -> None:
    """A hand identification's stiffness is N·m/rad and its damping N·m·s/rad; the "_rad"
    suffix alone made columns.csv (and the Parquet metadata) call them radians."""
    with SessionStore(db_path, readonly=True) as store:
        files = export(store, tmp_path, patient_code="P-0001", exported_by="t1")
    units = {r["column"]: r["unit"] for r in csv.DictReader(files["columns"].open(
        encoding="utf-8")) if r["table"] == "hand_identifications"}
    for joint in ("mcp", "pip", "dip"):
        for bound in ("", "_lo", "_hi"):
            assert units[f"{joint}_stiffness{bound}_nm_per_rad"] == "N·m/rad"
    for bound in ("", "_lo", "_hi"):
        assert units[f"joint_damping{bound}_nms_per_rad"] == "N·m·s/rad"
    assert column_unit("thumb_cmc_position_rad") == "rad"
    assert column_unit("thumb_cmc_speed_rad_s") == "rad/s"


def test_a_folder_with_an_export_in_the_other_format_is_refused(db_path, tmp_path) -> None:
    """Patient P-0002 exported as Parquet, then P-0001 as CSV without notes into the same
    folder: P-0002's Parquet files (notes included) stayed beside the new files, under a
    manifest that names P-0001 and says no notes. Now the second export is refused and
    leaves the folder as it was."""
    pytest.importorskip("pyarrow")
    out = tmp_path / "out"
    with SessionStore(db_path, readonly=True) as store:
        export(store, out, patient_code="P-0002", fmt="parquet", exported_by="t1")
        before = sorted(p.name for p in out.iterdir())
        with pytest.raises(ValueError, match="earlier parquet export"):
            export(store, out, patient_code="P-0001", include_notes=False, exported_by="t1")
        assert sorted(p.name for p in out.iterdir()) == before
        assert json.loads((out / "export.json").read_text())["scope"] == "patient P-0002"
        export(store, out, patient_code="P-0001", fmt="parquet", exported_by="t1")  # same format: rewritten
    assert json.loads((out / "export.json").read_text())["scope"] == "patient P-0001"
    assert main(["export", "--db", str(db_path), "--patient", "P-0001", "--out", str(out)]) == 2


def test_fault_bits_glove_device_does_not_name_are_not_dropped(tmp_path) -> None:
    """A sample whose faults held only a bit `Fault` does not name (a newer firmware's)
    was exported with empty fault_names, which reads as "no fault"."""
    import dataclasses

    from sessions.synthetic import write_samples

    with SessionStore(tmp_path / "s.db") as store:
        store.create_patient("P-0009", "left")
        store.register_glove("g", "1.0.0")
        session = store.start_session("P-0009", "g", operator="t", device_kind="emulator")
        trial = store.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
        bits = [Fault(512), Fault.OVER_FORCE | Fault(1024), Fault(0)]
        write_samples(store, trial.id, (dataclasses.replace(observation(i / 10), faults=b)
                                        for i, b in enumerate(bits)))
        files = export(store, tmp_path / "out", session_id=session.id, exported_by="t1")
    rows = list(csv.DictReader(files["samples"].open(encoding="utf-8")))
    assert [(r["faults"], r["fault_names"]) for r in rows] == [
        ("512", "UNKNOWN_0x200"), ("1026", "OVER_FORCE|UNKNOWN_0x400"), ("0", "")]


def test_a_cli_export_without_user_names_the_account_not_a_made_up_name(
        db_path, tmp_path, monkeypatch) -> None:
    """A service or cron job has no USER: the export recorded "therapist" as who made it."""
    for var in ("USER", "LOGNAME", "LNAME", "USERNAME"):
        monkeypatch.delenv(var, raising=False)
    assert main(["export", "--db", str(db_path), "--session", "1", "--out",
                 str(tmp_path / "out")]) == 0
    meta = json.loads((tmp_path / "out" / "export.json").read_text())
    assert meta["exported_by"] == pwd.getpwuid(os.getuid()).pw_name


def test_a_failed_export_leaves_the_earlier_one_as_it_was(db_path, tmp_path,
                                                          monkeypatch) -> None:
    """P-0001's export over P-0002's in the same folder failed reading samples (a damaged
    database page): the tables written before it had replaced P-0002's, under P-0002's
    manifest, a mix that named one patient and held another's trials. Every file is now
    written apart and moved in only once all are: the earlier export stays whole."""
    import importlib
    import sqlite3

    ex = importlib.import_module("sessions.export")  # the package's `export` is the function

    out = tmp_path / "out"
    with SessionStore(db_path, readonly=True) as store:
        export(store, out, patient_code="P-0002", exported_by="t1")
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        real_rows = ex._rows

        def damaged(db, table, scope, **kw):
            if table == "samples":
                raise sqlite3.DatabaseError("database disk image is malformed")
            return real_rows(db, table, scope, **kw)

        monkeypatch.setattr(ex, "_rows", damaged)
        with pytest.raises(sqlite3.DatabaseError):
            export(store, out, patient_code="P-0001", exported_by="t1")
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nor a staging folder
        monkeypatch.setattr(ex, "_rows", real_rows)
        files = export(store, out, patient_code="P-0001", exported_by="t1")
    assert sorted(p.name for p in out.iterdir()) == sorted(before)
    assert all(p.parent == out and p.is_file() for p in files.values())
    assert json.loads(files["manifest"].read_text())["scope"] == "patient P-0001"
    assert oct(out.stat().st_mode & 0o777) == "0o700"
    assert {oct(p.stat().st_mode & 0o777) for p in out.iterdir()} == {"0o600"}

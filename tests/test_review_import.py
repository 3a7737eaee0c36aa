"""`eagle-tuner import`: firmware logs (synthetic records written here, and the shared real logs) to MCAP."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from review_records import FLIGHTS, LAYOUT, flight_records, record

from eagle_tuner.cli import main
from eagle_tuner.review import load_dat, load_mcap


def _messages(path):
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            out.setdefault(ch.topic, []).append(m.data)
    return out


def _fields(**over):
    return {name: None for name, _, _ in LAYOUT} | over


def test_every_record_is_kept_whole_and_valid_ones_become_telemetry(tmp_path, capsys):
    recs = [record(frametime=1.0 + 0.03 * k, q=(0, 0, 0, 0)) for k in range(3)]  # IMU not ready
    recs += [bytes(r) for r in _split(flight_records(40, t0=1.09))]
    recs[10] = record(frametime=1.0 + 0.03 * 10, q=(1, 0, 0, 0), h=math.inf, tuning=math.nan)
    log = tmp_path / "hop 1.dat"
    log.write_bytes(b"".join(recs))
    assert main(["import", str(log)]) == 0
    out = capsys.readouterr().out
    mcap = tmp_path / "hop 1.mcap"
    assert mcap.exists()
    assert "43 records of 208 bytes" in out
    assert "40 telemetry messages on eagle/hop-1/telemetry" in out
    assert "3 records skipped (records 0..2): 3 q = (0, 0, 0, 0): IMU not ready" in out
    assert "43 records whole on eagle/hop-1/eagle_log" in out
    msgs = _messages(mcap)
    assert sorted(msgs) == ["eagle/hop-1/eagle_log", "eagle/hop-1/telemetry"]
    logs = msgs["eagle/hop-1/eagle_log"]
    assert len(logs) == 43
    bare: list[str] = []
    for raw in logs:  # strict JSON: no bare NaN or Infinity
        json.loads(raw, parse_constant=bare.append)
    assert bare == []
    # every word of a record, by the table's names, exact
    first = json.loads(logs[0])
    assert first["record"] == 0 and first["schema"] == "eagle.eagle_log/1"
    w = 0
    for name, code, n in LAYOUT:
        want = [w + i + (0 if code == "I" else 0.5) for i in range(n)]
        if name == "frametime":
            want = [float(np.float32(1.0))]
        if name == "q":
            want = [0.0] * 4
        got = first[name] if n > 1 else [first[name]]
        assert got == want, name
        w += n
    assert len(first) == 2 + len(LAYOUT) and w == 52
    odd = json.loads(logs[10])
    assert odd["h"] == "Infinity" and odd["tuning"] == "NaN"
    tele = [json.loads(m) for m in msgs["eagle/hop-1/telemetry"]]
    t0 = tele[0]["t"]
    for m in tele:
        assert m["schema"] == "eagle.telemetry/1" and m["vehicle"] == "hop-1"
        assert m["seq"] == round((m["t"] - t0) * 238)
        assert set(m) >= {"t", "q", "w", "u", "n_hat", "q_ref", "armed", "thrust", "seq", "gains_id"}
    k = 20  # record 20 -> telemetry 17
    r = _fields_of(recs[k])
    m = tele[k - 3]
    for name in ("q", "w", "u", "n_hat", "q_ref"):
        assert m[name] == [float(np.float32(x)) for x in r[name]], name
    assert m["t"] == float(np.float32(r["frametime"])) and m["armed"] is True
    assert m["thrust"] == float(np.float32(r["thrust"]))
    # the MCAP reads back as the log does, motors included (from eagle_log)
    a, b = load_dat(log), load_mcap(mcap)
    for name in ("t", "q", "w", "u", "n_hat", "q_ref", "armed", "thrust", "motors", "seq"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _split(data: bytes):
    return [data[i : i + 208] for i in range(0, len(data), 208)]


def _fields_of(raw: bytes) -> dict:
    import struct

    words = struct.unpack("<" + "".join(c * n for _, c, n in LAYOUT), raw)
    out, w = {}, 0
    for name, _c, n in LAYOUT:
        out[name] = words[w] if n == 1 else words[w : w + n]
        w += n
    return out


def test_a_file_of_the_wrong_size_is_refused_and_nothing_written(tmp_path, capsys):
    log = tmp_path / "cut.dat"
    log.write_bytes(flight_records(10) + b"\1\2\3")
    assert main(["import", str(log)]) == 1
    err = capsys.readouterr().err
    assert "2083 bytes" in err and "multiple of 208" in err and "10 records and 3 bytes left over" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.dat"]


def test_time_running_backwards_is_refused_naming_the_record(tmp_path, capsys):
    log = tmp_path / "back.dat"
    log.write_bytes(flight_records(30, frametime=lambda k: 5.0 + 0.03 * k - (1.0 if k >= 12 else 0.0)))
    assert main(["import", str(log), "-o", str(tmp_path / "x.mcap")]) == 1
    err = capsys.readouterr().err
    assert "record 12 frametime" in err and "record 11" in err and "byte offset 2496" in err
    assert not (tmp_path / "x.mcap").exists()


def test_bad_arguments_exit_2(tmp_path, capsys):
    log = tmp_path / "a.dat"
    log.write_bytes(flight_records(5))
    assert main(["import", str(tmp_path / "missing.dat")]) == 2
    assert main(["import", str(log), "--vehicle", "bad/name"]) == 2
    assert main(["import", str(log), "-o", str(tmp_path / "a.csv")]) == 2
    err = capsys.readouterr().err
    assert "missing.dat" in err and "bad/name" in err and "a.csv" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.dat"]


def test_import_loads_neither_zenoh_nor_viser(tmp_path):
    log = tmp_path / "z.dat"
    log.write_bytes(flight_records(40))
    code = (
        "import sys; from eagle_tuner.review.importer import import_dat; import eagle_tuner.review; "
        "import eagle_tuner.review.whatif, eagle_tuner.review.report, eagle_tuner.review.fitting; "
        f"import_dat({str(log)!r}, {str(tmp_path / 'z.mcap')!r}); "
        "print(sorted(m for m in ('viser', 'zenoh') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
def test_the_shared_eagle1_log_imports_with_its_flights(tmp_path, capsys):
    out_path = tmp_path / "eagle1.mcap"
    assert main(["import", str(FLIGHTS / "eagle1.dat"), "-o", str(out_path), "--vehicle", "e1"]) == 0
    out = capsys.readouterr().out
    assert "12738 records of 208 bytes, span 363.8 s" in out
    assert "11941 telemetry messages on eagle/e1/telemetry" in out
    assert "797 records skipped (records 0..796): 797 q = (0, 0, 0, 0): IMU not ready" in out
    assert "3 flights" in out and "#2: 273.27 .. 300.50 s" in out
    fl = load_mcap(out_path)
    assert fl.vehicle == "e1" and len(fl) == 11941 and len(fl.flights) == 3 and fl.motors is not None


def test_review_sources_import_neither_the_app_nor_the_network():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "eagle_tuner" / "review"
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [("." * node.level) + node.module]
            for n in names:
                assert n.split(".")[0] not in ("viser", "zenoh"), f"{path.name} imports {n}"
                # below app and cli: nothing of theirs is imported
                assert not (n.startswith("..") and n[2:].split(".")[0] in ("app", "cli")), (path.name, n)

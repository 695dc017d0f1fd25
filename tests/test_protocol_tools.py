"""``hil protocol``: DBC / vectors regeneration and staleness checks, frame decoding."""

from __future__ import annotations

from firmware_protocol import dbc, vectors
from tools.main import main


def test_dbc_check_and_regenerate(tmp_path, capsys):
    assert main(["protocol", "dbc", "--check"]) == 0
    path = tmp_path / "x.dbc"
    path.write_bytes(b"stale")
    assert main(["protocol", "dbc", "--check", "--output", str(path)]) == 1
    assert "STALE" in capsys.readouterr().err
    assert main(["protocol", "dbc", "--output", str(path)]) == 0
    assert path.read_bytes() == dbc.DBC_PATH.read_bytes()
    assert main(["protocol", "dbc", "--check", "--output", str(path)]) == 0
    assert main(["protocol", "dbc", "--node-id", "40", "--output", str(path)]) == 2
    assert ("error: argument --node-id: must be an integer >= 1 and <= 31, got '40'"
            in capsys.readouterr().err)


def test_vectors_check_and_regenerate(tmp_path, capsys):
    assert main(["protocol", "vectors", "--check"]) == 0
    path = tmp_path / "v.json"
    assert main(["protocol", "vectors", "--check", "--output", str(path)]) == 1
    assert main(["protocol", "vectors", "--output", str(path)]) == 0
    assert path.read_bytes() == vectors.VECTORS_PATH.read_bytes()


def test_decode_can_frame(capsys):
    assert main(["protocol", "decode", "0160e31600000000", "--can-id", "0x061"]) == 0
    out = capsys.readouterr().out
    assert out == (
        "CAN id 0x061: COMMAND, node 1, payload 0160e31600000000\n"
        "  seq = 1\n"
        "  torque_ref_nm = 1.5 Nm\n"
        "  flags = 0x00 (none)\n"
    )


def test_decode_serial_frame_and_fault_meaning(capsys):
    # FAULT_REPORT node 1: watchdog timeout, FAULT, t = 4242 us, detail 5012 us.
    case = next(c for c in vectors.load_vectors()["accept"]
                if c["name"] == "fault_report_watchdog_timeout")
    assert main(["protocol", "decode", case["serial_frame_hex"], "--serial"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("serial frame: FAULT_REPORT (type 0x02), node 1")
    assert "  fault_code = WATCHDOG_TIMEOUT (1)" in out
    assert "  detail = 5012" in out
    assert "(watchdog timeout: no fresh command within watchdog_timeout_us" in out


def test_decode_rejects_bad_input(capsys):
    assert main(["protocol", "decode", "zz", "--can-id", "0x061"]) == 2
    assert "error: not a hex string: 'zz'" in capsys.readouterr().err
    assert main(["protocol", "decode", "0160e316000000", "--can-id", "0x061"]) == 2
    assert capsys.readouterr().err == (
        'error: frame rejected (length): message "COMMAND" is 8 bytes, got 7\n'
    )
    assert main(["protocol", "decode", "0703010160e216010101031bc300", "--serial"]) == 2
    assert "error: frame rejected (crc): CRC-16 mismatch" in capsys.readouterr().err


def test_doc_tables_are_current(capsys):
    from firmware_protocol import doc_tables

    assert doc_tables.docs_are_current(), "run 'hil protocol docs' and commit docs/protocol.md"
    assert main(["protocol", "docs", "--check"]) == 0
    text = doc_tables.DOC_PATH.read_text(encoding="utf-8")
    for name in doc_tables.SECTIONS:
        assert f"<!-- BEGIN GENERATED: {name} -->" in text
    # Every message and parameter is described.
    from firmware_protocol.enums import MessageType
    from firmware_protocol.params import PARAMS

    for mt in MessageType:
        assert f"### {mt.name} (type 0x{int(mt):02X}" in text
    for p in PARAMS.values():
        assert f"`{p.name}`" in text

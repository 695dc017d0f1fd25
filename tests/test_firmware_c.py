"""The C reference core (firmware_protocol/c/): generated codec fresh, golden vectors byte
for byte, and the same under AddressSanitizer + UndefinedBehaviorSanitizer.

The C test program decodes every accepted vector of golden.json, compares the raw values,
re-encodes it (same payload bytes), frames it for the UART (same serial bytes) and reads
it back through the deframer; it refuses every rejected vector with the expected reason.
This file then turns the C raw values into physical values with the construct fields'
scales and compares them with the vectors' values.
"""

from __future__ import annotations

import subprocess

import pytest

from firmware_protocol import cbuild, cgen
from firmware_protocol.enums import MessageType
from firmware_protocol.messages import MESSAGES
from firmware_protocol.vectors import load_vectors
from tools.main import main

TEST_DIR = cbuild.C_DIR / "test"


def _vector_lines(vec: dict) -> str:
    lines = []
    for v in vec["accept"]:
        fields = cgen.c_fields(v["type"])
        raws = [str(v["fields"][name]["raw"]) for _, name in fields]
        lines.append(" ".join(["A", v["name"], str(v["type"]), str(v["node_id"]), v["can_id"][2:],
                               v["payload_hex"] or "-", v["serial_frame_hex"], str(len(raws)),
                               *raws]))
    for v in vec["reject_serial"]:
        lines.append(f"RS {v['name']} {v['serial_frame_hex']} {v['reason']}")
    for v in vec["reject_can"]:
        lines.append(f"RC {v['name']} {v['can_id'][2:]} {v['payload_hex'] or '-'} {v['reason']}")
    return "\n".join(lines) + "\n"


def _scale(msg_type: int, name: str, param: str | None) -> float | None:
    spec = MESSAGES[MessageType(msg_type)]
    if name == "value":
        from firmware_protocol.params import PARAMS

        p = next((p for p in PARAMS.values() if p.name == param), None)
        return p.scale if p is not None else None
    f = next(f for f in spec.fields() if f.field_name == name)
    return getattr(f, "scale", None)


def _run_vectors(tmp_path, flags: tuple[str, ...]) -> list[str]:
    exe = cbuild.compile_program([TEST_DIR / "hgp_vectors_test.c"], tmp_path / "vectors", flags)
    vec = load_vectors()
    res = subprocess.run([str(exe)], input=_vector_lines(vec), capture_output=True, text=True,
                         timeout=60)
    assert res.stderr == ""  # a sanitizer report goes to stderr
    assert res.returncode == 0, res.stdout
    out = res.stdout.splitlines()
    n = len(vec["accept"]) + len(vec["reject_serial"]) + len(vec["reject_can"])
    assert out[-1] == f"summary ok={n} fail=0"
    return out


def _check_values(out: list[str]) -> int:
    """The C raw values, scaled, are the vectors' values (enums by name, flags as ints)."""
    vec = load_vectors()
    by_name = {line.split()[1]: line.split()[2:] for line in out if line.startswith("ok ")}
    checked = 0
    for v in vec["accept"]:
        raws = [int(x) for x in by_name[v["name"]]]
        for raw, (_, name) in zip(raws, cgen.c_fields(v["type"]), strict=True):
            entry = v["fields"][name]
            scale = _scale(v["type"], name, entry.get("param"))
            if isinstance(entry["value"], str):  # an enum member, by name
                assert entry["raw"] == raw
            elif scale is None:
                assert entry["value"] == raw, (v["name"], name)
            else:
                assert entry["value"] == round(raw * scale, 12), (v["name"], name)
            checked += 1
    for v in vec["reject_serial"] + vec["reject_can"]:
        assert by_name[v["name"]] == [v["reason"]]
    return checked


def test_generated_c_codec_is_current(tmp_path, capsys):
    assert cgen.stale_c_sources() == []
    assert main(["protocol", "csource", "--check"]) == 0
    (tmp_path / cgen.HEADER).write_text("/* old */\n")
    assert main(["protocol", "csource", "--check", "--output", str(tmp_path)]) == 1
    assert "STALE" in capsys.readouterr().err
    assert main(["protocol", "csource", "--output", str(tmp_path)]) == 0
    for name in (cgen.HEADER, cgen.SOURCE):
        assert (tmp_path / name).read_bytes() == (cgen.C_DIR / name).read_bytes()


def test_golden_vectors_identical_in_c(tmp_path):
    out = _run_vectors(tmp_path, ("-O2",))
    accept = load_vectors()["accept"]
    assert _check_values(out) == sum(len(v["fields"]) for v in accept) > 150  # every value


def test_golden_vectors_under_address_and_undefined_sanitizers(tmp_path):
    try:
        out = _run_vectors(tmp_path, ("-O1", *cbuild.SANITIZE))
    except cbuild.FirmwareBuildError as exc:  # pragma: no cover - a compiler without libasan
        pytest.skip(f"no sanitizer runtime: {exc}")
    _check_values(out)


def test_sim_amp_without_a_compiler_is_one_clear_line(tmp_path):
    import os
    import sys

    env = {**os.environ, "CC": "no-such-cc", "HIL_FIRMWARE_CACHE": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "hil.sim.serve", "--serve", "serial",
                        "--firmware", "c"], capture_output=True, text=True, env=env, timeout=120,
                       cwd=cbuild.C_DIR.parent.parent)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == ("error: --firmware c: no C compiler: 'no-such-cc' not found (install gcc, "
                        "or set CC); --firmware c needs one\n")


def test_library_cache_is_keyed_by_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_FIRMWARE_CACHE", str(tmp_path))
    first = cbuild.shared_library()
    assert first.parent.parent == tmp_path and first.exists()
    assert cbuild.shared_library() == first  # compiled once
    assert cbuild.shared_library(("-O1",)) != first  # other flags, another build

"""Property tests of every file reader a user's file reaches: the TOML configs (gains, safety,
scheduler, amplifier, motor, samples, links, job files, parameter dumps, zero files), the
MCAP recordings and the python-can bus logs.

Each is fed a shipped or freshly written good file, mutated by hypothesis: a key deleted,
a value replaced by any TOML value, an unknown key added, the text cut short or its bytes
flipped. The reader either returns or raises one of the project's errors (HilError) whose
message names the file on every line (a config file with several bad keys lists each, one
line per key); anything else (KeyError, TypeError, a traceback) is a bug. A hang guard of
15 s bounds each case (measured: milliseconds).
"""

from __future__ import annotations

import copy
import time
import tomllib
import warnings
from pathlib import Path

import can
import pytest
import tomli_w
from _recording_helpers import GOOD_BLOCK, GOOD_META, write_raw
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.config import CONFIG_DIR, load
from hil.control.config import load_gains
from hil.drivers.link_config import load_link
from hil.errors import HilError
from hil.jobs.options import JobFile
from hil.jobs.params import DUMP_FORMAT, WRITABLE, load_dump
from hil.jobs.zerofile import read_zero_file
from hil.recording.buslog_replay import read_log
from hil.recording.reader import read_recording
from hil.runtime.config import load_scheduler_config
from hil.safety.config import load_safety_config
from hil.sim.amp_config import load_amplifier_config
from hil.sim.plant import load_plant_config
from hil.sim.samples import load_sample_file

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

DUMP = {"format": DUMP_FORMAT, "params": {p.name: p.default for p in WRITABLE}}
ZERO = {"offset_rad": 0.0123, "force_nm": 0.021, "travel_time_s": 1.5}

TOML_READERS = {
    "gains": (load_gains, CONFIG_DIR / "gains.toml"),
    "safety": (load_safety_config, CONFIG_DIR / "safety.toml"),
    "scheduler": (load_scheduler_config, CONFIG_DIR / "scheduler.toml"),
    "amplifier": (load_amplifier_config, CONFIG_DIR / "amplifier.toml"),
    "motor": (load_plant_config, CONFIG_DIR / "motor.toml"),
    "samples": (load_sample_file, CONFIG_DIR / "samples" / "table2.toml"),
    "changing samples": (load_sample_file, CONFIG_DIR / "samples" / "changing.toml"),
    "link": (load_link, CONFIG_DIR / "links" / "slcan-pty.toml"),
    "job": (lambda p: load(JobFile, p), CONFIG_DIR / "jobs" / "bench.toml"),
    "parameter dump": (load_dump, DUMP),
    "zero file": (read_zero_file, ZERO),
}

TOML_VALUE = st.recursive(
    st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats() | st.text(max_size=10),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(min_size=1, max_size=8), kids, max_size=3),
    max_leaves=8)


def _good_doc(source) -> dict:
    return copy.deepcopy(source) if isinstance(source, dict) else tomllib.loads(source.read_text(encoding="utf-8"))


def _paths(doc: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for k, v in doc.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out.extend(_paths(v, (*prefix, k)))
    return out


def _mutated_text(doc: dict, data) -> bytes:
    """The document with one key deleted, replaced or added, as TOML; or its text cut or flipped."""
    how = data.draw(st.sampled_from(["delete", "replace", "add", "cut", "flip"]), label="how")
    text = tomli_w.dumps(doc).encode()
    if how in ("cut", "flip"):
        i = data.draw(st.integers(0, max(0, len(text) - 1)), label="at")
        if how == "cut":
            return text[:i]
        b = bytearray(text)
        b[i] ^= data.draw(st.integers(1, 255), label="xor")
        return bytes(b)
    path = data.draw(st.sampled_from(_paths(doc)), label="key")
    target = doc
    for k in path[:-1]:
        target = target[k]
    if how == "delete":
        del target[path[-1]]
    elif how == "replace":
        target[path[-1]] = data.draw(TOML_VALUE, label="value")
    else:
        target[data.draw(st.text(min_size=1, max_size=8), label="new key")] = data.draw(TOML_VALUE, label="value")
    return tomli_w.dumps(doc).encode()


def _read_or_refused(reader, path: Path):
    t0 = time.monotonic()
    try:
        reader(path)
    except HilError as exc:
        lines = str(exc).splitlines()
        assert lines and all(str(path) in line for line in lines), str(exc)
    assert time.monotonic() - t0 < 15.0


@pytest.mark.parametrize("name", sorted(TOML_READERS))
def test_the_good_file_reads(tmp_path, name):
    reader, source = TOML_READERS[name]
    f = tmp_path / "good.toml"
    f.write_bytes(tomli_w.dumps(_good_doc(source)).encode())
    reader(f)   # no error: the mutations below start from a file the reader takes


@pytest.mark.parametrize("name", sorted(TOML_READERS))
@SETTINGS
@given(data=st.data())
def test_a_mutated_config_is_read_or_refused_naming_the_file(tmp_path, name, data):
    reader, source = TOML_READERS[name]
    f = tmp_path / "cfg.toml"
    f.write_bytes(_mutated_text(_good_doc(source), data))
    _read_or_refused(reader, f)


def test_a_zero_file_with_a_wrong_kind_of_value_is_one_line(tmp_path):
    f = tmp_path / "zero.toml"
    f.write_text('offset_rad = 0.01\nforce_nm = "high"\n')
    with pytest.raises(HilError, match=r"zero.toml: key 'force_nm': must be a finite number"):
        read_zero_file(f)


@pytest.fixture(scope="module")
def good_recording(tmp_path_factory) -> bytes:
    p = write_raw(tmp_path_factory.mktemp("rec") / "good.mcap", {**GOOD_META, "kind": "demonstration"}, [GOOD_BLOCK])
    read_recording(p)
    return p.read_bytes()


@SETTINGS
@given(data=st.data())
def test_a_damaged_recording_is_read_or_refused_naming_the_file(tmp_path, good_recording, data):
    b = bytearray(good_recording)
    for _ in range(data.draw(st.integers(1, 4), label="damages")):
        i = data.draw(st.integers(0, len(b) - 1), label="at")
        if data.draw(st.booleans(), label="cut"):
            del b[i:]
            if not b:
                break
        else:
            b[i] ^= data.draw(st.integers(1, 255), label="xor")
    f = tmp_path / "damaged.mcap"
    f.write_bytes(bytes(b))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # a truncated file warns, then reads what it holds
        _read_or_refused(read_recording, f)


@pytest.fixture(scope="module", params=["asc", "blf"])
def good_log(request, tmp_path_factory) -> tuple[str, bytes]:
    p = tmp_path_factory.mktemp("log") / f"good.{request.param}"
    with can.Logger(str(p)) as w:
        for i in range(20):
            w.on_message_received(can.Message(timestamp=1.0 + i * 1e-3, arbitration_id=0x100 + i % 3,
                                              data=bytes([i, 255 - i, 7]), is_extended_id=False))
    assert len(read_log(p)) == 20
    return request.param, p.read_bytes()


@SETTINGS
@given(data=st.data())
def test_a_damaged_bus_log_is_read_or_refused_naming_the_file(tmp_path, good_log, data):
    suffix, good = good_log
    b = bytearray(good)
    i = data.draw(st.integers(0, len(b) - 1), label="at")
    if data.draw(st.booleans(), label="cut"):
        del b[i:]
    else:
        b[i] ^= data.draw(st.integers(1, 255), label="xor")
    f = tmp_path / f"damaged.{suffix}"
    f.write_bytes(bytes(b))
    _read_or_refused(read_log, f)


def test_every_reader_refuses_a_binary_file_in_one_line(tmp_path):
    junk = tmp_path / "junk.toml"
    junk.write_bytes(bytes(range(256)) * 4)
    for name, (reader, _) in sorted(TOML_READERS.items()):
        with pytest.raises(HilError) as exc:
            reader(junk)
        assert "\n" not in str(exc.value) and str(junk) in str(exc.value), name


def test_a_key_with_a_control_character_is_escaped_in_its_error_line(tmp_path):
    f = tmp_path / "gains.toml"
    doc = _good_doc(CONFIG_DIR / "gains.toml")
    doc["position"]["k_pos\r\x85"] = 1.0
    f.write_bytes(tomli_w.dumps(doc).encode())
    with pytest.raises(HilError) as exc:
        load_gains(f)
    assert str(exc.value) == f"{f}: key 'position.k_pos\\r\\x85': is not a known key (misspelled?)"


def test_a_parameter_dump_with_a_list_is_one_line(tmp_path):
    f = tmp_path / "amp.toml"
    f.write_bytes(tomli_w.dumps({"format": DUMP_FORMAT, "params": {"torque_limit_nm": [1, 2]}}).encode())
    with pytest.raises(HilError) as exc:
        load_dump(f)
    assert str(exc.value) == f"{f}: [params] torque_limit_nm: expected a number, got [1, 2]"

"""RunWriter + read_recording: lossless round trip, metadata, refusal to overwrite."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from _recording_helpers import CHANNELS, make_samples
from mcap.reader import make_reader

import hil
from hil.errors import RecordingError, UsageError
from hil.recording import RunWriter, infer_units, read_recording
from hil.recording.tomldump import dumps as toml_dumps

CONFIG = {
    "motor": {"inertia_kg_m2": 1.3589e-5, "gear": 3.0, "counts_per_rev": 6750},
    "gains": {"position": {"kp": 2500.0, "kv": 100.0}, "dob_cutoff_hz": 500.0},
    "excitation": {"freqs_hz": [50.0, 75.0, 100.0], "name": "multi \"sine\""},
    "enabled": True,
}


def _meta(**over):
    m = {"rate_hz": 1000.0, "mode": "position", "sample": "A", "link": "sim-direct",
         "gains": CONFIG["gains"], "filters_hz": {"dob": 500.0, "rfob": 500.0},
         "config": CONFIG}
    m.update(over)
    return m


def _write(path, samples, *, chunk=37, stop="completed", summary=None, **kw):
    w = RunWriter(path, kind=kw.pop("kind", "run"), metadata=kw.pop("metadata", _meta()),
                  channels=CHANNELS, units=infer_units(CHANNELS), **kw)
    for k in range(0, len(samples), chunk):
        w.write_block(samples[k:k + chunk])
    w.close(stop, summary if summary is not None else {"rmse_position_rad": 0.0123})
    return w


@pytest.mark.timeout(30)
def test_round_trip_is_lossless_and_self_describing(tmp_path):
    path = tmp_path / "run.mcap"
    a = make_samples(2345)
    a["f_rfob_nm"][7] = np.nan   # NaN is written as JSON null and read back as NaN
    _write(path, a)
    rec = read_recording(path, kind="run")
    assert rec.n_samples == 2345 and not rec.truncated
    for name in CHANNELS.names:
        assert rec.samples[name].dtype == a[name].dtype
        assert np.array_equal(rec.samples[name], a[name], equal_nan=True), name
    assert rec.stop_reason == "completed"
    assert rec.summary == {"rmse_position_rad": 0.0123}
    assert rec.rate_hz == 1000.0 and rec.mode == "position" and rec.sample == "A"
    assert rec.units["x_cmd_rad"] == "rad" and rec.units["v_rad_s"] == "rad/s"
    assert rec.units["est_k"] == "N m/rad" and rec.units["late_us"] == "us"
    assert rec.metadata["software_version"] == hil.__version__
    assert rec.metadata["config"] == CONFIG
    assert rec.metadata["filters_hz"] == {"dob": 500.0, "rfob": 500.0}
    assert rec.duration_s == pytest.approx(2.345)


@pytest.mark.timeout(30)
def test_file_opens_with_the_mcap_library_and_has_plot_channel(tmp_path):
    path = tmp_path / "run.mcap"
    a = make_samples(4000, rate_hz=4000.0)
    _write(path, a, metadata=_meta(rate_hz=4000.0), plot_rate_hz=1000.0)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/hil/meta", "/hil/samples", "/hil/plot", "/hil/stop"}
        for ch in topics.values():
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
        counts = summary.statistics.channel_message_counts
        assert counts[topics["/hil/plot"].id] == 1000   # every 4th of 4000 samples
        # 50 ms blocks at 4 kHz (200 samples), plus a short block at each 0.2 s flush
        assert 4000 // 200 <= counts[topics["/hil/samples"].id] <= 4000 // 200 + 4000 // 800
        msgs = [m for _, _, m in reader.iter_messages(topics=["/hil/samples"])]
        blocks = [json.loads(m.data) for m in msgs]
        assert max(len(b["t_s"]) for b in blocks) == 200
        # each block is stamped with its own first sample's time, log and publish time alike
        start_ns = msgs[0].log_time
        for m, b in zip(msgs, blocks, strict=True):
            want_ns = start_ns + round(b["t_s"][0] * 1e9) - round(blocks[0]["t_s"][0] * 1e9)
            assert m.publish_time == m.log_time == want_ns
        assert len({m.publish_time for m in msgs}) == len(msgs)
        assert sum(len(b["t_s"]) for b in blocks) == 4000
        plot = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/hil/plot"])]
        assert [p["index"] for p in plot[:3]] == [0, 4, 8]
        assert plot[1]["x_cmd_rad"] == a["x_cmd_rad"][4]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert tomllib.loads(meta["hil.recording"]["config_toml"]) == CONFIG
    assert json.loads(meta["hil.stop"]["summary_json"]) == {"rmse_position_rad": 0.0123}
    assert meta["hil.stop"]["stop_reason"] == "completed"
    schema = json.loads(summary.schemas[topics["/hil/samples"].schema_id].data)
    assert schema["properties"]["f_cmd_nm"]["description"] == "unit: N m"


@pytest.mark.timeout(30)
def test_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "demo.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match=r"demo.mcap already exists; pass --force"):
        RunWriter(path, kind="demonstration", metadata=_meta(), channels=CHANNELS,
                  units=infer_units(CHANNELS))
    assert path.read_bytes() == b"precious"
    _write(path, make_samples(10), kind="demonstration", force=True)
    assert read_recording(path).kind == "demonstration"


def test_bad_writer_arguments():
    units = infer_units(CHANNELS)
    with pytest.raises(UsageError, match="kind must be one of"):
        RunWriter("/tmp/x.mcap", kind="demo", metadata=_meta(), channels=CHANNELS, units=units)
    with pytest.raises(UsageError, match=r"rate_hz > 0"):
        RunWriter("/tmp/x.mcap", kind="run", metadata={"rate_hz": 0}, channels=CHANNELS,
                  units=units)
    with pytest.raises(UsageError, match=r"no unit given for channel\(s\) 'tick'"):
        RunWriter("/tmp/x.mcap", kind="run", metadata=_meta(), channels=CHANNELS,
                  units={k: v for k, v in units.items() if k != "tick"})
    with pytest.raises(UsageError, match=r"no unit known for channel\(s\) 'frobnicate'"):
        infer_units(np.dtype([("frobnicate", "f8")]))


@pytest.mark.timeout(30)
def test_wrong_kind_and_writer_pickles_before_open(tmp_path):
    import pickle
    path = tmp_path / "r.mcap"
    w = RunWriter(path, kind="run", metadata=_meta(), channels=CHANNELS,
                  units=infer_units(CHANNELS))
    w2 = pickle.loads(pickle.dumps(w))   # built in one process, used in the recorder process
    w2.write_block(make_samples(5))
    with pytest.raises(RecordingError, match="cannot be moved to another process"):
        pickle.dumps(w2)
    w2.close("completed", {})
    with pytest.raises(RecordingError,
                       match=r"r.mcap: is a run recording, expected a demonstration"):
        read_recording(path, kind="demonstration")


def test_toml_dump_round_trips():
    data = {"a": 1, "b": {"c": [1.5, -2e-9], "d": {"e": "x\ny", "f": False}},
            "tables": [{"n": 1}, {"n": 2, "sub": {"k": "v"}}], "key with space": 3}
    assert tomllib.loads(toml_dumps(data)) == data

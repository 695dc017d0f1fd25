"""Randomized validation: reproducible draws inside the documented ranges, rows written as
samples files that --samples reads back, and a small randomized run end to end (CI: 2 rows,
2 s trials at 2 kHz)."""

from __future__ import annotations

import json
import math

import pytest

from hil.experiments import randomized as rz
from hil.experiments.press import position_scale
from hil.sim.samples import load_samples
from tools.main import main


def test_draws_are_reproducible_and_inside_the_ranges():
    a, b = rz.draw_rows(12, 5), rz.draw_rows(12, 5)
    assert [{n: s.model_dump() for n, s in r.items()} for r in a] == [{n: s.model_dump() for n, s in r.items()}
                                                                     for r in b]
    assert a[0]["p1"] != rz.draw_rows(1, 6)[0]["p1"]
    for row in a:
        for e in ("position", "force"):
            ss = sorted((s for s in row.values() if getattr(s, f"{e}_number")), key=lambda s: getattr(s, f"{e}_number"))
            assert len(ss) == 6
            k = [s.stiffness_at_ref_nm_per_rad for s in ss]
            lo, hi = rz.STIFFNESS_RANGE[e]
            assert lo * 0.999 <= k[0] and k[-1] <= hi * 1.001
            ratios = [k2 / k1 for k1, k2 in zip(k, k[1:], strict=False)]
            assert all(1.3 * 0.999 <= r <= 2.0 * 1.001 for r in ratios)   # rounding to 4 digits
            for s in ss:
                assert 0.0 <= s.hardening_per_rad <= 6.0
                assert 0.002 * 0.999 <= s.damping_nms_per_rad <= 0.05 * 1.001
                assert s.hardening_per_rad < s.stiffness_at_ref_nm_per_rad / s.reference_force_nm
        # the position experiment presses the row's stiffest sample with at most 8.4 N m
        # (70% of configs/safety.toml's 12 N m; hil.experiments.press)
        scale = position_scale(row)
        peak = scale * 4 * math.pi / 9
        pos = [s for s in row.values() if s.position_number]
        assert max(s.spring_force_nm(peak) for s in pos) <= 8.4 * (1 + 1e-9)
        assert scale == 1.0 or max(s.spring_force_nm(peak) for s in pos) == pytest.approx(8.4)
    # over 12 rows up to 15 N m/rad some position rows are too stiff for eq. (19)'s full depth
    assert max(max(s.stiffness_at_ref_nm_per_rad for s in r.values() if s.position_number) for r in a) > 6.0


@pytest.mark.timeout(600)
def test_random_samples_run_reports_spread_and_writes_rerunnable_rows(tmp_path, capsys):
    out = tmp_path / "rand"
    rc = main(["reproduce", "--out", str(out), "--random-samples", "2", "--sample-seed", "3",
               "--rate-hz", "2000", "--duration-s", "2", "--jobs", "1"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "reduction median" in printed and "10th percentile" in printed and "worst row" in printed
    assert "K within 5% at 0.2 s" in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["format"] == "hil-reproduce-randomized" and doc["sample_seed"] == 3
    for e in ("position", "force"):
        s = doc["summary"]["truth"][e]
        assert s["rows"] == 2 and len(s["per_row"]) == 2
        reds = sorted(r["reduction"] for r in s["per_row"])
        assert s["reduction_worst"] == reds[0] <= s["reduction_p10"] <= s["reduction_median"]
        assert 0.0 <= s["success_proposed"] <= 1.0 and 0.0 <= s["success_mrs"] <= 1.0
        # the estimate 0.2 s after contact, over the rows' proposed trials, from the trials themselves
        errs = [abs(t["k_error_at_0_2s"]) for row in doc["rows"] for t in row["results"]["trials"]
                if t["experiment"] == e and t["method"] == "proposed" and t["k_error_at_0_2s"] is not None]
        assert s["estimate_trials"] == len(errs) == 32
        assert s["k_within_5pct"] == sum(x < 0.05 for x in errs) / len(errs)
        for r, row in zip(s["per_row"], doc["rows"], strict=True):
            pats = row["results"]["summary"][e]["truth"]["patterns"]
            assert r["worst_pattern_reduction"] == min(c["reduction"] for c in pats.values())
            assert pats[str(r["worst_pattern"])]["reduction"] == r["worst_pattern_reduction"]
    assert len(doc["rows"]) == 2 and all(len(r["results"]["trials"]) == 96 for r in doc["rows"])
    assert (out / "randomized.png").read_bytes()[:4] == b"\x89PNG"
    # every drawn row is a samples file --samples reads back, with the drawn values
    drawn = rz.draw_rows(2, 3)
    for i in range(2):
        back = load_samples(out / "rows" / f"row_{i:03d}.toml")
        assert {n: s.model_dump() for n, s in back.items()} == {n: s.model_dump() for n, s in drawn[i].items()}


def test_random_samples_and_samples_exclude_each_other(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["reproduce", "--out", str(out), "--random-samples", "2", "--samples",
                 "configs/samples/table2.toml"]) == 2
    assert capsys.readouterr().err.startswith("error: --random-samples draws its own rows")
    assert main(["reproduce", "--out", str(out), "--random-samples", "0"]) == 2
    assert capsys.readouterr().err == ("error: argument --random-samples: must be an integer >= 1 "
                                       "and <= 1000, got '0' (see 'hil reproduce --help')\n")
    assert not out.exists()

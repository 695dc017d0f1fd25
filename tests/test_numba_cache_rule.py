"""The numba cache rule (hil/_numba_cache.py): nothing compiled from other sources is served.

numba's own ``cache=True`` misses a change in a compiled callee's file. These tests
show the package's source-keyed cache directory sees it, with a warm cache.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil import _numba_cache

ROOT = Path(__file__).resolve().parents[1]

# A force-control run on hard springs; prints the true-force RMSE and the cache path.
PROBE = """
import hil
from hil.control.commands import paper_force_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.experiments.trial import run_direct
from hil.sim.plant import SimulatedGripper, load_plant_config
from hil.sim.samples import load_samples
rate = 2000
fc = paper_force_command(rate, 1.0)
ctrl = Controller(load_gains(), rate, ControlMode.FORCE, force_cmd_nm=fc)
plant = SimulatedGripper(load_plant_config(), load_samples()["hard_springs"], 1 / rate, seed=1)
r = run_direct(ctrl, plant, reference_force_nm=fc)
print(repr(r.rmse_force_true_nm), hil.NUMBA_CACHE_PATH)
"""


def _copy_tree(dst: Path) -> Path:
    for name in ("hil", "configs", "firmware_protocol"):
        shutil.copytree(ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _probe(tree: Path, cache_base: Path) -> tuple[float, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_base), "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=tree, env=env, capture_output=True,
                         text=True, timeout=240, check=True).stdout.split()
    return float(out[0]), out[1]


def test_key_changes_with_any_package_file(tmp_path):
    tree = _copy_tree(tmp_path)
    before = _numba_cache.source_key(tree / "hil")
    assert before == _numba_cache.source_key(tree / "hil")
    law = tree / "hil" / "control" / "law.py"
    law.write_text(law.read_text() + "\n# edited\n")
    assert _numba_cache.source_key(tree / "hil") != before


def test_configure_keys_the_directory_and_keeps_a_parents_choice(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "base"))
    path = _numba_cache.configure()
    assert path == tmp_path / "base" / ("hil-" + _numba_cache.source_key())
    assert os.environ["NUMBA_CACHE_DIR"] == str(path)
    assert _numba_cache.configure() == path              # a child with the same sources
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "base" / "hil-0123456789abcdef"))
    assert _numba_cache.configure() == path              # another key: rebased, not nested


def test_unwritable_base_falls_back_to_temp(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "sub"))
    path = _numba_cache.configure()
    assert path.parent.name.startswith("hil-gripper-numba-")
    assert path.name == "hil-" + _numba_cache.source_key()


def test_old_keyed_directories_are_pruned(tmp_path, monkeypatch):
    old = tmp_path / "hil-00000000deadbeef"
    old.mkdir()
    os.utime(old, (1.0, 1.0))
    fresh = tmp_path / "hil-11111111deadbeef"
    fresh.mkdir()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    _numba_cache.configure()
    assert not old.exists() and fresh.exists()


@pytest.mark.slow
def test_flipped_sign_in_law_is_seen_with_a_warm_cache(tmp_path):
    """Warm the cache from the original sources, flip the force-error sign in law.py
    (a callee of controller_tick in another file), run again on the same cache base."""
    tree = _copy_tree(tmp_path / "tree")
    cache = tmp_path / "cache"
    rmse_ok, path_ok = _probe(tree, cache)
    assert rmse_ok < 0.01                                  # force control tracks (measured ~0.002 N m)
    assert any(Path(path_ok).rglob("*.nbi"))               # the cache is warm
    assert _probe(tree, cache) == (rmse_ok, path_ok)       # and served again, unchanged

    law = tree / "hil" / "control" / "law.py"
    src = law.read_text()
    flipped = src.replace("w_for * k_for * (f_cmd_nm - f_fb_nm)", "w_for * k_for * (f_fb_nm - f_cmd_nm)")
    assert flipped != src
    law.write_text(flipped)
    rmse_bad, path_bad = _probe(tree, cache)
    assert path_bad != path_ok
    assert not (rmse_bad < 0.01), f"flipped force term still tracks: {rmse_bad}"

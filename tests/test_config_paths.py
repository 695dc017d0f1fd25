"""The config search path: ./, $HIL_CONFIG_DIR, the user config dir, the packaged defaults."""

from __future__ import annotations

from pathlib import Path

from hil.config import CONFIG_DIR, find_config
from hil.drivers.link_config import load_link, resolve_link_path
from hil.runtime.config import load_safety_config
from tools.main import main


def test_packaged_defaults_are_package_data():
    # hil/configs is the layout's configs/ folder, read through importlib.resources
    assert CONFIG_DIR.parts[-2:] == ("hil", "configs")
    assert (CONFIG_DIR / "samples" / "table2.toml").is_file()


def test_search_order_and_config_paths(tmp_path, monkeypatch, capsys):
    env_dir = tmp_path / "env"
    (env_dir / "links").mkdir(parents=True)
    (env_dir / "safety.toml").write_text("[limits]\nforce_limit_nm = 2.0\n")
    (env_dir / "links" / "rig.toml").write_text(
        'kind = "can"\nrate_hz = 500.0\n[can]\ninterface = "virtual"\nchannel = "rig"\n')
    work = tmp_path / "work"
    (work / "links").mkdir(parents=True)
    monkeypatch.chdir(work)
    monkeypatch.setenv("HIL_CONFIG_DIR", str(env_dir))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert load_safety_config().limits.force_limit_nm == 2.0
    assert load_link("rig").rate_hz == 500.0
    # ./ comes first
    (work / "links" / "rig.toml").write_text(
        'kind = "can"\nrate_hz = 250.0\n[can]\ninterface = "virtual"\nchannel = "rig"\n')
    assert resolve_link_path("rig") == work / "links" / "rig.toml"
    # the user config dir sits between $HIL_CONFIG_DIR and the packages
    user = tmp_path / "xdg" / "hil-gripper"
    user.mkdir(parents=True)
    (user / "scheduler.toml").write_text("[scheduler]\nrate_hz = 1000.0\n")
    assert find_config("scheduler.toml") == (user / "scheduler.toml", "user config dir")
    assert find_config("gains.toml") == (CONFIG_DIR / "gains.toml", "packaged defaults")
    assert main(["config", "paths"]) == 0
    out = capsys.readouterr().out
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ") and
             ln.split()[0].endswith(".toml")}
    assert "current directory" in lines["links/rig.toml"]
    assert "$HIL_CONFIG_DIR" in lines["safety.toml"]
    assert "user config dir" in lines["scheduler.toml"]
    assert "packaged defaults" in lines["links/can0.toml"]
    assert str(Path(CONFIG_DIR)) in lines["links/can0.toml"]

"""Issue 15, reports and the optional cluster extra: HTML from autoescaping Jinja2
templates, compare.md escapes user text, a missing Dask is a clear message."""
from __future__ import annotations

import builtins

import pytest

HOSTILE = "<script>alert('x')</script>"


def _meta():
    return {"profile": HOSTILE, "aircraft": "c<b>172</b>", "runs": 2, "imus": ["tactical"],
            "schemes": ["free"], "seed0": 1, "duration_s": 60.0}


def _summary():
    stat = {"mean": 1.0, "std": 0.1, "n": 2}
    return {"free": {"tactical": {"h_err_at_100s_m": stat, "h_err_at_300s_m": stat,
                                  "h_err_at_600s_m": stat, "time_to_100m_s": stat}}}


def test_compare_markdown_escapes_the_profile_name():
    from analysis.compare_report import markdown

    text = markdown(_summary(), _meta(), [{"imu": "tactical", "scheme": "free", "seed": 1,
                                           "reason": "<img src=x onerror=alert(1)>"}])
    h1 = text.splitlines()[0]
    assert "<script>" not in text and "<b>" not in text and "<img" not in text
    assert h1 == ("# IMU class comparison: &lt;script&gt;alert('x')&lt;/script&gt; on "
                  "c&lt;b&gt;172&lt;/b&gt;")


def test_compare_html_is_rendered_with_autoescape():
    from analysis.compare_report import html_page
    from analysis.plots import plt
    from analysis.templating import environment

    assert environment().autoescape is True
    fig, _ = plt.subplots()
    page = html_page(_summary(), _meta(), [{"imu": "tactical", "scheme": "free", "seed": 1,
                                            "reason": HOSTILE}], fig)
    plt.close(fig)
    assert "<script" not in page
    assert page.count("&lt;script&gt;") == 3  # title, heading, failed run
    assert "1 ± 0.1" in page and "data:image/png;base64," in page


def test_scheduler_without_dask_is_a_clear_message(monkeypatch):
    from harness.campaign.executors import make_executor

    real_import = builtins.__import__

    def no_dask(name, *a, **k):
        if name.split(".")[0] in ("distributed", "dask"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ValueError, match=r"\[cluster\]"):
        make_executor("tcp://127.0.0.1:1", None)


def test_user_aircraft_and_profile_folders_come_first(tmp_path, monkeypatch, capsys):
    import shutil

    import harness.config as config
    from harness import cli
    from hardening.helpers import LEVEL_SHORT, ROOT

    monkeypatch.setattr(config, "_USER_DIRS", {"aircraft": [], "profile": []})
    planes, profiles = tmp_path / "planes", tmp_path / "profiles"
    planes.mkdir()
    profiles.mkdir()
    shutil.copy2(ROOT / "aircraft" / "c172x.toml", planes / "my_plane.toml")
    shutil.copy2(LEVEL_SHORT, profiles / "my_level.toml")
    assert cli.main(["--aircraft-dir", str(planes), "--profile-dir", str(profiles), "list",
                     "aircraft"]) == 0
    assert "my_plane" in capsys.readouterr().out
    assert config.load_profile("my_level").path == str(profiles / "my_level.toml")
    assert "acceptance" in config.list_profiles()  # the shipped ones are still there
    assert cli.main(["--profile-dir", str(tmp_path / "nope"), "list", "profiles"]) == 2
    assert "--profile-dir" in capsys.readouterr().err

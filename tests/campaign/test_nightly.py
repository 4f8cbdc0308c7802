"""`harness nightly`: report files, Monte Carlo tables, escaping, trends, regressions and the
exit code a scheduler gates on."""
from __future__ import annotations

import json
import re

from conftest import WEIRD_NAME, WEIRD_NOTES

from harness.campaign.summary import default_better


def test_first_night_writes_the_report(nights):
    r = nights[1]
    assert r.returncode == 0, r.stderr
    out = nights["dir"] / "n1"
    s = json.loads((out / "summary.json").read_text())
    assert s["meta"]["counts"] == {"runs": 8, "ok": 8, "failed": 0, "skipped": 0}
    assert s["regressions"] == []
    assert s["comparisons"]["previous night"]["campaign"] is None
    groups = s["groups"]
    assert len(groups) == 4  # 2 classes x 2 outage scenarios, scheme free
    g = groups[f"{WEIRD_NAME}/c172x/gap/free/tactical"]
    rms = g["metrics"]["position.rms_h_m"]
    assert g["n_ok"] == 2 and rms["n"] == 2 and rms["min"] <= rms["mean"] <= rms["max"]
    assert rms["std"] > 0  # Monte Carlo spread over the two seeds
    assert g["metrics"]["outages.max_h_drift_m"]["n"] == 2
    assert "consistency.nees_mean" not in g["metrics"]  # free: no filter columns
    md = (out / "summary.md").read_text()
    assert "| free | tactical | 2/0 |" in md and "outage drift [m]" in md
    assert "No regression beyond threshold." in md


def test_user_text_is_escaped(nights):
    page = (nights["dir"] / "n1" / "index.html").read_text()
    md = (nights["dir"] / "n1" / "summary.md").read_text()
    notes = WEIRD_NOTES.replace('"', "'")
    for text in (page, md):
        assert "<script>" not in text and "<u>" not in text
        assert "&lt;script&gt;" in text and "&lt;u&gt;" in text
    assert WEIRD_NAME not in page and notes not in page
    # Self-contained: no external resource of any kind.
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "<link" not in page and "<script" not in page
    assert page.count("src='data:image/png;base64,") >= 4


def test_second_night_compares_and_trends(nights):
    r = nights[2]
    assert r.returncode == 0, r.stderr
    s = json.loads((nights["dir"] / "n2" / "summary.json").read_text())
    prev = s["comparisons"]["previous night"]
    assert prev["campaign"]["id"] == 1 and prev["rows"]
    # Same code, same seeds: every compared value is identical, nothing regresses.
    assert all(row["change"] in (0.0, None) for row in prev["rows"])
    assert not any(row["regressed"] for row in prev["rows"])
    trend = s["trends"]["position.rms_h_m"]
    assert sorted({t["campaign_id"] for t in trend}) == [1, 2]
    page = (nights["dir"] / "n2" / "index.html").read_text()
    assert "alt='Trends'" in page


def test_regression_exits_1_and_is_highlighted(nights):
    r = nights[3]
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "REGRESSION" in r.stderr
    s = json.loads((nights["dir"] / "n3" / "summary.json").read_text())
    kinds = {(x["against"], x["metric"]) for x in s["regressions"]}
    assert ("previous night", "position.rms_h_m") in kinds
    assert ("pinned baseline", "drift.time_to_100m_s") in kinds
    for x in s["regressions"]:
        worse = x["change"] if default_better(x["metric"]) == "lower" else -x["change"]
        assert x["regressed"] and worse > x["limit"] >= 0
    rms = [x for x in s["regressions"] if x["metric"] == "position.rms_h_m"]
    assert all(abs(x["value"] - 2 * x["reference"]) < 1e-9 * x["value"] for x in rms)
    page = (nights["dir"] / "n3" / "index.html").read_text()
    assert "class='regressed'" in page and "class='bad' id='regressions'" in page
    assert "regression(s) beyond threshold" in (nights["dir"] / "n3" / "summary.md").read_text()

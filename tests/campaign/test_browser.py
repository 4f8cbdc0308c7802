"""The nightly report in a real headless Chromium: every image loads, nothing is fetched
from the network. Saves a screenshot to test-artifacts/nightly_report.png.

Needs the Python ``playwright`` package (a test dependency) driving the system's Chromium
(Debian's ``chromium`` package; ``scripts/ensure_chromium.sh``, run by ``make test``,
installs it where missing). Without a browser the test skips and says why; it never fails
for that.
"""
from __future__ import annotations

import shutil

import pytest
from conftest import ROOT

ARTIFACTS = ROOT / "test-artifacts"


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no Chromium on this machine: run scripts/ensure_chromium.sh (as root it "
                "installs Debian's chromium package) to enable the report's browser check")


def test_report_renders_offline_with_every_image(nights, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="the playwright package is not installed "
                                   "(pip install -e '.[test]')")
    exe = _chromium()
    page_path = nights["dir"] / "n3" / "index.html"  # the night with regressions
    n_img = page_path.read_text().count("<img ")
    requests, blocked = [], []
    with sync_api.sync_playwright() as pw:
        try:
            browser = pw.chromium.launch(executable_path=exe,
                                         args=["--no-sandbox", "--disable-gpu"])
        except Exception as exc:  # a browser that cannot start is "no browser", not a failure
            pytest.skip(f"Chromium at {exe} does not start headless: {exc}")
        try:
            ctx = browser.new_context(viewport={"width": 1300, "height": 900})
            page = ctx.new_page()

            def guard(route):
                url = route.request.url
                requests.append(url)
                if url.startswith(("file:", "data:")):
                    route.continue_()
                else:
                    blocked.append(url)
                    route.abort()
            page.route("**/*", guard)
            page.goto(page_path.as_uri(), wait_until="load")
            images = page.evaluate("Array.from(document.images).map(i => "
                                   "({ok: i.complete && i.naturalWidth > 0, w: i.naturalWidth,"
                                   " src: i.src.slice(0, 22)}))")
            title = page.title()
            regressed_rows = page.locator("tr.regressed").count()
            shot = tmp_path / "nightly_report.png"
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert blocked == [], f"the report tried to fetch {blocked}"
    assert all(u.startswith(("file:", "data:")) for u in requests)
    assert len(images) == n_img >= 4
    assert all(im["ok"] and im["src"].startswith("data:image/png;base64") for im in images), images
    assert "tiny_nightly" in title
    assert regressed_rows >= 1
    assert shot.stat().st_size > 50_000
    ARTIFACTS.mkdir(exist_ok=True)
    shutil.copyfile(shot, ARTIFACTS / "nightly_report.png")

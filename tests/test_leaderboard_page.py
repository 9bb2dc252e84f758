"""The leaderboard web page in a real browser (Debian's chromium, headless, driven by
Playwright): a result posted through the API appears in the table and the plot."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import pytest

from brass_datasets.bundled import CROP_BENCH
from brass_datasets.runner import BenchmarkRunner, RunOptions

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
SCREENSHOT_DIR = os.environ.get("BRASS_SCREENSHOT_DIR")  # to keep the screenshot

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason="Debian's chromium is not installed")


@pytest.mark.slow
def test_posted_result_appears_on_the_page(platform: Any, tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    from brass_pointcloud_filter.service import PointCloudFilter

    # a submitter of its own, so that its row is on the page whatever ran before
    platform.load(PointCloudFilter, "pagetest/crop_filter", "2.0.0")
    report = BenchmarkRunner(platform.client(), RunOptions(
        service="pagetest/crop_filter", dataset=CROP_BENCH,
        work_dir=tmp_path / "work")).run()
    assert report.stored is not None
    posted = report.stored["id"]
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            response = page.goto(f"{platform.url}/leaderboards/pointcloud-crop",
                                 wait_until="load")
            assert response is not None and response.status == 200
            assert page.title() == "Brass leaderboard: pointcloud-crop"
            row = page.locator(f'tr.entry[data-id="{posted}"]')
            assert row.count() == 1
            assert row.locator("td.submitter").inner_text() == "pagetest/crop_filter@2.0.0"
            assert int(row.locator("td").first.inner_text()) >= 1
            circles = page.locator("svg circle.submission")
            assert circles.count() >= 1
            tooltips = [circles.nth(i).locator("title").text_content()
                        for i in range(circles.count())]
            assert any("pagetest/crop_filter@2.0.0" in (t or "") for t in tooltips)
            page.click("nav a:text('kept_abs_error')")
            page.wait_for_url("**/leaderboards/pointcloud-crop?metric=kept_abs_error")
            plot_text = page.locator("svg").text_content() or ""
            assert "kept_abs_error per submission (lower is better)" in plot_text
            shot = tmp_path / "leaderboard.png"
            page.screenshot(path=str(shot), full_page=True)
            if SCREENSHOT_DIR:
                Path(SCREENSHOT_DIR).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(shot, Path(SCREENSHOT_DIR) / "leaderboard.png")
        finally:
            browser.close()
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000

"""The report page in a real headless browser (Debian's chromium): it loads, its script runs
without errors, and a screenshot shows the tables and figures.

Skips, saying why, when chromium is not installed (``scripts/ensure-chromium.sh`` installs it).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import cv2
import pytest

from test_report import write_run
from tralign.reporting import report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (run scripts/ensure-chromium.sh)")

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-logging=stderr",
    "--v=0",
]


def chromium(page: Path, profile: Path, *extra: str) -> subprocess.CompletedProcess:
    # a fresh profile per call: nothing from an earlier run (or the user's browser) leaks in
    return subprocess.run(
        [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *extra, page.resolve().as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )


def page_problems(page: Path, profile: Path) -> tuple[str, list[str]]:
    """The DOM after scripts ran, and every console message or script error of the page."""
    res = chromium(page, profile, "--dump-dom")
    assert res.returncode == 0, res.stderr[-2000:]
    problems = [line for line in res.stderr.splitlines() if ":CONSOLE" in line]
    error = re.search(r'data-js-error="([^"]*)"', res.stdout)
    if error:
        problems.append(f"script error: {error.group(1)}")
    return res.stdout, problems


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("browser")
    return report.build_report(write_run(tmp), tmp / "out", match_views=False)


def test_checker_sees_script_errors(tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text(
        "<html><body><p>x</p><script>"
        "window.addEventListener('error',function(e){document.body.setAttribute('data-js-error',e.message)});"
        "undefinedFunction();</script></body></html>"
    )
    _, problems = page_problems(bad, tmp_path / "profile")
    assert any("undefinedFunction" in p for p in problems)


def test_report_loads_without_errors(page, tmp_path):
    dom, problems = page_problems(page, tmp_path / "profile")
    assert problems == []
    assert 'data-report-ready="1"' in dom  # the page's script ran to its end
    assert dom.count("<table") >= 6 and dom.count('src="data:image/png;base64,') == 4


def test_screenshot_shows_tables_and_figures(page, tmp_path):
    shot = tmp_path / "shot.png"
    res = chromium(page, tmp_path / "profile", f"--screenshot={shot}", "--window-size=1280,6000", "--hide-scrollbars")
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (6000, 1280)
    rows = img.reshape(img.shape[0], -1)
    ink = (rows < 200).mean(axis=1)
    # the page is not blank: text and table rules over many rows, and colour from the figures
    assert (ink > 0.01).mean() > 0.3
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    assert (hsv[..., 1] > 100).mean() > 0.001
    keep = Path(__file__).resolve().parents[1] / ".pytest_cache" / "report-screenshot.png"
    keep.parent.mkdir(exist_ok=True)
    shutil.copyfile(shot, keep)  # for a person to look at

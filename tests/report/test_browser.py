"""The report as a reader sees it: rendered in headless Chromium at 1280 and 800 px.

Each page must load without a console error, an uncaught exception or a request that fails or
leaves the page's own file; every figure (embedded, and each linked PNG and SVG file) must load
with a non-zero size and have alt text; every table must have a caption and fit its column at
both widths. Screenshots of every page are saved outside the repository (the folder is printed;
``$LOADID_ARTIFACTS`` chooses it). Without a browser the tests skip and say how to get one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.report.browser import INSTALL_HINT, BrowserNotFound, find_browser

websocket = pytest.importorskip("websocket", reason="the DevTools client websocket-client is "
                                "not installed (pip install '.[test]')")

from .cdp import Page  # noqa: E402 - after the skip above
from .conftest import ARTIFACTS  # noqa: E402

try:
    BROWSER = find_browser()
except BrowserNotFound:
    BROWSER = None

pytestmark = [pytest.mark.skipif(BROWSER is None, reason=f"no headless browser: {INSTALL_HINT}"),
              pytest.mark.slow]  # a browser and a report per test

REPORTS = Path(__file__).resolve().parents[2] / "reports"
COMMITTED = sorted(p.parent.name for p in REPORTS.glob("*/index.html"))
WIDTHS = (1280, 800)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    env = os.environ.get("LOADID_ARTIFACTS")
    out = Path(env) if env else tmp_path_factory.mktemp("browser-screenshots")
    out.mkdir(parents=True, exist_ok=True)
    ARTIFACTS.append(str(out))  # printed in pytest's summary
    return out


def render(index: Path, artifacts: Path | None, name: str, tmp_path: Path):
    """Errors and the measurements at each width of the page ``index``."""
    with Page(BROWSER, tmp_path / f"profile-{name}") as page:
        page.open(index, WIDTHS[0])
        checks = [page.check(w, None if artifacts is None else artifacts / f"{name}-{w}px.png")
                  for w in WIDTHS]
        return page.errors(), checks


def assert_clean(index: Path, artifacts: Path, name: str, tmp_path: Path) -> None:
    errors, checks = render(index, artifacts, name, tmp_path)
    assert errors == []
    problems = [p for c in checks for p in c.problems()]
    assert problems == []
    results = json.loads((index.parent / "results.json").read_text())
    figures = results["report"]["figures"]
    for c in checks:
        # every figure of results.json is on the page, and every file of it is linked
        assert len(c.images) == len(figures)
        assert len(c.files) == sum(len(f["files"]) for f in figures)
        assert len(c.tables) >= 3
        assert c.screenshot.stat().st_size > 10_000


@pytest.mark.skipif(not COMMITTED, reason="no committed reports in reports/")
@pytest.mark.parametrize("name", COMMITTED)
def test_committed_report_renders_cleanly(name, artifacts, tmp_path):
    assert_clean(REPORTS / name / "index.html", artifacts, name, tmp_path)


@pytest.fixture(scope="module")
def fresh_report(logs, tmp_path_factory):
    log, truth, _, _ = logs["dynamic"]
    base, *_ = logs["baseline"]
    out = tmp_path_factory.mktemp("browser") / "fresh"
    r = CliRunner().invoke(main, ["report", str(log), "--truth", str(truth), "--baseline",
                                  str(base), "--sequence", "a=0:6", "--sequence", "b=6:",
                                  "--model", "stacked", "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    return out


def test_fresh_report_renders_cleanly(fresh_report, artifacts, tmp_path):
    assert_clean(fresh_report / "index.html", artifacts, "fresh", tmp_path)


def _broken_copy(src: Path, tmp_path: Path, name: str) -> Path:
    out = tmp_path / name
    shutil.copytree(src, out)
    return out


def test_a_missing_figure_file_fails_the_check(fresh_report, tmp_path):
    out = _broken_copy(fresh_report, tmp_path, "missing-file")
    (out / "figures" / "convergence_inertia.svg").unlink()
    errors, checks = render(out / "index.html", None, "missing-file", tmp_path)
    problems = [p for c in checks for p in c.problems()]
    assert any("figures/convergence_inertia.svg does not load" in p for p in problems)
    assert any("ERR_FILE_NOT_FOUND" in e for e in errors)


def test_an_injected_script_error_fails_the_check(fresh_report, tmp_path):
    out = _broken_copy(fresh_report, tmp_path, "script-error")
    page = out / "index.html"
    page.write_text(page.read_text().replace(
        "</body>", "<script>throw new Error('injected failure')</script></body>"))
    errors, _ = render(page, None, "script-error", tmp_path)
    assert any("injected failure" in e for e in errors)


def test_a_broken_figure_a_missing_caption_and_a_wide_table_fail_the_check(fresh_report,
                                                                          tmp_path):
    out = _broken_copy(fresh_report, tmp_path, "broken-page")
    page = out / "index.html"
    html = page.read_text()
    html = re.sub(r'src="data:image/png;base64,[^"]{40}', 'src="data:image/png;base64,AAAA',
                  html, count=1)
    html = re.sub(r"<caption>[^<]*</caption>", "", html, count=1)
    html = html.replace("<td>", '<td style="white-space: nowrap; display: inline-block; '
                        'max-width: 10px; overflow: hidden">' + "x" * 300, 1)
    page.write_text(html)
    _, checks = render(page, None, "broken-page", tmp_path)
    problems = " | ".join(p for c in checks for p in c.problems())
    assert "has no size" in problems
    assert "a table has no caption" in problems
    assert "overflows" in problems


def _pages_text(pdf: Path) -> list[str]:
    import subprocess

    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    return text.split("\f")[:-1]


def _image_pages(pdf: Path) -> list[int]:
    import subprocess

    out = subprocess.run(["pdfimages", "-list", str(pdf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()[2:]
    return [int(line.split()[0]) for line in out if line.split()[2] == "image"]


@pytest.fixture(scope="module")
def pdf_report(logs, tmp_path_factory):
    log, truth, _, _ = logs["mixed"]
    out = tmp_path_factory.mktemp("pdf") / "mixed"
    r = CliRunner().invoke(main, ["report", str(log), "--truth", str(truth), "--model",
                                  "stacked", "--sequence", "static=0:6", "--sequence",
                                  "dynamic=6:", "--pdf", "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    return out


def test_pdf_is_written_with_a_header_and_whole_figures(pdf_report, artifacts):
    pdf = pdf_report / "report.pdf"
    assert pdf.read_bytes().startswith(b"%PDF")
    assert "report.pdf" in json.loads((pdf_report / ".loadid-report.json").read_text())["files"]
    shutil.copy(pdf, artifacts / "mixed-report.pdf")
    if shutil.which("pdftotext") is None or shutil.which("pdfimages") is None:
        pytest.skip("poppler-utils (pdftotext, pdfimages) not installed")
    pages = _pages_text(pdf)
    results = json.loads((pdf_report / "results.json").read_text())
    data = results["report"]["data"]
    name = Path(data["file"]).name
    assert len(pages) >= 3
    for k, page in enumerate(pages, start=1):
        # the header of every page: the log's name and hash; the footer: the page number
        assert name in page and f"SHA-256 {data['sha256'][:16]}" in page, k
        assert f"page {k} of {len(pages)}" in page
    # every figure in the thesis's order, whole on one page with its caption: the page of
    # the k-th image is the page of the caption "Figure k"
    figures = results["report"]["figures"]
    image_pages = _image_pages(pdf)
    assert len(image_pages) == len(figures)
    for k, page_no in enumerate(image_pages, start=1):
        assert re.search(rf"Figure {k}\b", pages[page_no - 1]), (k, page_no)
    numbers = re.findall(r"thesis figures? ([\d.–, ]+\d)\)", " ".join(pages))
    assert numbers == ["2.8–2.9", "2.10", "2.11", "2.12"]

"""A generated report and leaderboard opened in a real headless browser (Debian's chromium
driven by Playwright): tables and figures render, the console stays clean, injected markup is
inert, and the pages fit: no horizontal scroll at 1400 px with a 5-fold group (and its
comparison with the paper), and at 400 px
every table scrolls in a box of its own while figures keep their natural size (readable text)
in theirs.  Screenshots go to ``$T2FPV_BENCH_SCREENSHOTS`` when set (else the test's tmp dir).

The browser is required: without Playwright or chromium the test fails saying what to install
(``.ci/run`` installs both).  ``$T2FPV_BENCH_CHROMIUM`` overrides the browser's path.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.leaderboard import write_leaderboard
from t2fpv_bench.reports.report import write_report
from t2fpv_bench.reports.submissions import load_entries, record_entry, write_entry
from tests.reports.support import cell_entry, make_run, paper_like_entries

#: A name that would run script in the page if it were not escaped.
EVIL = "<img src=x onerror=\"document.title='pwned'\"><script>window.pwned=1</script>"


def _browser_path() -> str:
    path = os.environ.get("T2FPV_BENCH_CHROMIUM") or next(
        (p for p in (shutil.which(n) for n in ("chromium", "chromium-browser")) if p), None)
    if not path or not os.access(path, os.X_OK):
        pytest.fail(f"headless browser test: chromium not found ({path or 'not on PATH'}; "
                    "apt-get install chromium, or set T2FPV_BENCH_CHROMIUM to a Chromium "
                    "binary)")
    return path


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("headless browser test: the playwright package is not installed "
                    "(pip install playwright; the browser itself comes from apt: chromium)")
    path = _browser_path()
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def pages(grid: Path, tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("browser")
    evil = make_run(tmp / "runs", tiny_report_ds, predictor_name=EVIL,
                    predictor_distribution="evil", folds=("eth", "hotel"), base=1.4)
    # a 5-fold group: smooth + sgnet with and without CoFE, two seeds each (the widest cells)
    five = [make_run(tmp / "five", tiny_report_ds, imputer="smooth", predictor="sgnet",
                     corrector=c, seed=s, folds=FOLDS, base=1.1) for c in (None, "cofe")
            for s in (1, 2)]
    report = tmp / "report.html"
    write_report([grid, evil, tmp / "five"], report, Dataset.open(tiny_report_ds),
                 scenes=["eth:5"], title=f"report {EVIL}")
    subs = tmp / "subs"
    for i, run in enumerate([*sorted(grid.iterdir()), evil, *five]):
        rec, name = record_entry(run)
        write_entry(rec, subs, f"{i}-{name}")
    write_leaderboard(load_entries(subs), tmp / "results")
    return report, tmp / "results" / "leaderboard.html"


def _open(browser, path: Path, shot: str, width: int = 1400):
    page = browser.new_page(viewport={"width": width, "height": 900})
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("request", lambda r: problems.append(f"request: {r.url}")
            if not r.url.startswith("file://") else None)
    page.goto(path.as_uri())
    page.wait_for_load_state("load")
    out = Path(os.environ.get("T2FPV_BENCH_SCREENSHOTS") or path.parent)
    out.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(out / shot), full_page=True)
    return page, problems


def _inert(page) -> None:
    assert page.evaluate("typeof window.pwned") == "undefined"
    assert page.title() != "pwned"  # the onerror handler never ran
    assert page.locator("img").count() == 0 and page.locator("script").count() == 0
    assert "<script>window.pwned=1</script>" in page.inner_text("body")  # shown as text


def test_report_renders_in_a_browser(browser, pages) -> None:
    page, problems = _open(browser, pages[0], "report.png")
    assert problems == []
    assert page.locator("table.t").count() >= 8
    assert page.locator("table.t tbody tr").count() >= 20
    svgs = page.locator("figure svg")
    assert svgs.count() == 2
    for i in range(2):
        box = svgs.nth(i).bounding_box()
        assert box and box["width"] > 300 and box["height"] > 150
    assert page.locator("#cofe tbody tr").count() == 2  # linear + vrnn, smooth + sgnet
    assert page.locator("td.b").count() >= 3  # bold CoFE cells
    _inert(page)
    page.close()


def test_leaderboard_renders_in_a_browser(browser, pages) -> None:
    page, problems = _open(browser, pages[1], "leaderboard.png")
    assert problems == []
    rows = page.locator("#group-2 tbody tr")
    assert rows.count() == 3  # 3 methods; 2 folds: no paper row beside them
    assert page.locator("#group-2 tr.paper").count() == 0
    first = page.locator("#group-2 tbody tr").first.inner_text()
    assert "linear + cofe + vrnn" in first and "partial folds" in first
    _inert(page)
    page.close()


#: Layout facts read from the page: its width, and per scroll box (tables, figures) its width,
#: its content's width and right edge, and what it holds.
LAYOUT = """() => ({
  page: document.documentElement.scrollWidth,
  bare: [...document.querySelectorAll('table.t')].filter(
      t => !t.parentElement.classList.contains('scroll')).length,
  boxes: [...document.querySelectorAll('.scroll')].map(b => ({
      client: b.clientWidth, scroll: b.scrollWidth, right: b.getBoundingClientRect().right,
      overflow: getComputedStyle(b).overflowX, table: !!b.querySelector('table.t'),
      svg: b.querySelector('svg') ? {shown: b.querySelector('svg').getBoundingClientRect().width,
                                     natural: b.querySelector('svg').width.baseVal.value}
                                  : null}))
})"""


@pytest.mark.parametrize("which", [0, 1], ids=["report", "leaderboard"])
def test_pages_fit_at_1400_and_scroll_per_table_at_400(browser, pages, which) -> None:
    name = ("report", "leaderboard")[which]
    page, problems = _open(browser, pages[which], f"{name}-1400.png")
    wide = page.evaluate(LAYOUT)
    page.close()
    assert problems == [] and wide["bare"] == 0  # every table sits in its scroll box
    assert wide["page"] <= 1400, f"{name}: page {wide['page']} px wide at 1400"
    for box in wide["boxes"]:
        if box["table"]:  # the 5-fold tables fit without scrolling
            assert box["scroll"] <= box["client"] + 1, (name, box)
    page, problems = _open(browser, pages[which], f"{name}-400.png", width=400)
    narrow = page.evaluate(LAYOUT)
    page.close()
    assert problems == [] and narrow["page"] <= 400, f"{name}: page {narrow['page']} px at 400"
    assert any(b["scroll"] > b["client"] for b in narrow["boxes"])  # something scrolls, boxed
    for box in narrow["boxes"]:
        assert box["overflow"] == "auto" and box["right"] <= 400 + 1, (name, box)
        if box["svg"]:  # figures keep their natural size: their text stays readable
            assert box["svg"]["shown"] >= 0.99 * box["svg"]["natural"], (name, box)



def test_the_committed_leaderboard_fits_at_1400(browser, tmp_path: Path) -> None:
    # the committed submissions: 5-fold groups with long labels and reference rows
    write_leaderboard(load_entries(Path(__file__).resolve().parents[2] / "submissions"),
                      tmp_path / "results")
    page, problems = _open(browser, tmp_path / "results" / "leaderboard.html",
                           "committed-leaderboard-1400.png")
    wide = page.evaluate(LAYOUT)
    page.close()
    assert problems == [] and wide["page"] <= 1400
    for box in wide["boxes"]:
        if box["table"]:
            assert box["scroll"] <= box["client"] + 1, box


def test_the_comparison_with_the_paper_fits_at_1400(browser, tmp_path: Path) -> None:
    # every Table III cell over two seeds and CoFE's Table V variants: the widest comparison
    entries = [*paper_like_entries(seed=1), *paper_like_entries(shift=0.12, seed=2),
               cell_entry("sgnet", "linear", True, 1.0, options={"replace": "all"}),
               cell_entry("sgnet", "linear", True, 1.2, options={"stage": "separate"}),
               cell_entry("sgnet", "linear", True, 1.3, options={"stage": "separate",
                                                                "replace": "all"})]
    write_leaderboard(entries, tmp_path / "results")
    page, problems = _open(browser, tmp_path / "results" / "leaderboard.html",
                           "comparison-1400.png")
    assert page.locator("[id^=compare-1-]").count() == 6
    boxes = page.evaluate("""() => [...document.querySelectorAll('.scroll')]
        .filter(b => b.querySelector('table[id^=compare-]'))
        .map(b => ({client: b.clientWidth, scroll: b.scrollWidth}))""")
    page.close()
    assert problems == [] and len(boxes) == 6
    for box in boxes:  # (the Table III layout with three variant columns is wider)
        assert box["scroll"] <= box["client"] + 1, box

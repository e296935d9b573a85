"""The HTML report in a real browser (system Chromium driven by Playwright): markdown rendered, the oracle banner
large, user text inert, long text kept inside its card. Skips when Chromium or Playwright is absent."""

import json
import shutil

import pytest

from pap_agent.cli import main as cli_main

playwright_api = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (apt-get install chromium)")

LONG_WORD = "unbroken" * 60  # 480 characters without a space
HOSTILE = "<script>window.__pwned = 1</script> **not bold** | not a cell |"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    data = root / "data"
    assert cli_main(["eval", "synth", str(data), "--scenes", "2", "--objects", "2", "--height", "64", "--seed", "3"]) == 0
    qfile = sorted(data.glob("*/*/*/affordance_question.txt"))[0]
    qfile.write_text(qfile.read_text() + f"Where is the {LONG_WORD}? {HOSTILE}\n")
    oracle = root / "oracle"
    assert cli_main(["eval", str(data), "--out", str(oracle), "--oracle", "all", "--no-progress"]) == 0
    answers = root / "a.json"
    answers.write_text(json.dumps([json.dumps({"grid_boxes": [6], "object_name": LONG_WORD, "object_part": LONG_WORD, "small": False})]))
    failing = root / "failing"
    assert cli_main(["eval", str(data), "--out", str(failing), "--scripted-vlm", str(answers), "--detector", "color:1,2,3", "--segmenter", "box", "--no-progress"]) == 0
    for run in (oracle, failing):
        assert cli_main(["eval", "report", str(run), "--per-section", "20"]) == 0
    return oracle, failing


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


OVERFLOW_JS = """() => {
  const bad = [];
  for (const card of document.querySelectorAll('.c')) {
    const box = card.getBoundingClientRect();
    if (card.scrollWidth > card.clientWidth + 1) bad.push('scroll ' + card.scrollWidth + ' > ' + card.clientWidth);
    for (const el of card.querySelectorAll('*')) {
      const r = el.getBoundingClientRect();
      if (r.width && (r.right > box.right + 1 || r.left < box.left - 1)) bad.push(el.tagName + ' ' + r.right + ' > ' + box.right);
    }
  }
  return bad;
}"""


def _open(browser, run, out_png):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(f"file://{run / 'report.html'}")
    page.wait_for_load_state("load")
    page.screenshot(path=str(out_png), full_page=True)
    return page


def test_report_renders_markdown_and_shouts_oracle(runs, browser, tmp_path):
    oracle, _ = runs
    page = _open(browser, oracle, tmp_path / "oracle.png")
    banner = page.locator("h2.oracle")
    assert banner.count() == 1 and "ORACLE RUN: NOT A MODEL RESULT" in banner.inner_text()
    size = float(page.evaluate("() => parseFloat(getComputedStyle(document.querySelector('h2.oracle')).fontSize)"))
    body = float(page.evaluate("() => parseFloat(getComputedStyle(document.body).fontSize)"))
    assert size >= 2 * body
    assert page.locator("table").count() >= 3 and page.locator("td", has_text="official").count() + page.locator("td", has_text="paper").count() >= 1
    text = page.inner_text("body")
    assert "| preset |" not in text and "`" not in text and "\\_" not in text  # markdown rendered, escapes consumed
    assert page.evaluate("() => window.__pwned") is None and HOSTILE.split("</script>")[0] in text  # user text shown, not run
    assert page.locator("img").count() >= 4 and page.evaluate(OVERFLOW_JS) == []
    page.close()


def test_long_text_stays_inside_its_card(runs, browser, tmp_path):
    _, failing = runs
    page = _open(browser, failing, tmp_path / "failing.png")
    assert page.locator(".c").count() >= 4
    assert page.locator(".c", has_text=LONG_WORD[:40]).count() >= 1
    assert page.evaluate(OVERFLOW_JS) == []
    page.close()

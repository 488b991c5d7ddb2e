"""The review page in a real browser: Debian's chromium, headless, driven through Playwright's Python
API. A person accepts some proposals and rejects others with the keyboard, exports the decisions
(a download), and `jarfix apply` writes exactly the accepted changes."""

import importlib.util
import json
import shutil
from pathlib import Path

import pytest
from conftest import ROOT
from test_review import (
    EXAMPLE,
    HOSTILE,
    REAL,
    SENSITIVE,
    changed_keypoints,
    example_folder,
    expected_changes,
    folder_changes,
    hostile_file,
    run,
)

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"


def load_script(name: str):
    """scripts/NAME.py as a module (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    if shutil.which(CHROMIUM) is None:
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install chromium; .ci/run installs it)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(accept_downloads=True, viewport={"width": 1280, "height": 900})
    pg = context.new_page()
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.on("console", lambda m: pg.errors.append(m.text) if m.type == "error" else None)
    yield pg
    context.close()


def review_in_browser(page, out_dir: Path, keys: str) -> tuple[dict, Path]:
    """Open review.html from the file system, press ``keys`` one by one, export; returns the proposals
    as written by `jarfix review` and the exported decisions file."""
    page.goto((out_dir / "review.html").resolve().as_uri())
    for key in keys:
        page.keyboard.press(key)
    with page.expect_download() as download:
        page.click("#export")
    exported = out_dir.parent / "exported.json"
    download.value.save_as(exported)
    assert download.value.suggested_filename == "decisions.json"
    assert page.errors == []
    return json.loads((out_dir / "decisions.json").read_text()), exported


def check_applied(capsys, src, doc: dict, exported: Path, tmp_path: Path, want: dict[int, str]) -> None:
    got = json.loads(exported.read_text())
    assert {p["id"]: p["decision"] for p in got["proposals"] if p["decision"]} == want
    out = tmp_path / "out.json"
    code, stdout, _ = run(["apply", src, exported, out], capsys)
    assert code == 0, stdout
    accepted = {i for i, d in want.items() if d == "accept"}
    assert changed_keypoints(src, out) == expected_changes(src, doc, accepted)
    assert accepted and changed_keypoints(src, out)  # something was applied, and only that


def test_keyboard_review_on_the_example(page, tmp_path, capsys):
    assert run(["review", EXAMPLE, tmp_path / "review", "--quiet"], capsys)[0] == 0
    # a: accept 0 (moves on), r: reject 1, j: skip 2, a: accept 3, k k: back to 2, r: reject 2, ArrowRight x3: to 6, a
    doc, exported = review_in_browser(
        page, tmp_path / "review", ["a", "r", "j", "a", "k", "k", "r", "ArrowRight", "ArrowRight", "ArrowRight", "a"]
    )
    assert page.text_content("#left") == str(len(doc["proposals"]) - 5)
    assert page.text_content("#n-accepted") == "3" and page.text_content("#n-rejected") == "2"
    check_applied(
        capsys, EXAMPLE, doc, exported, tmp_path, {0: "accept", 1: "reject", 2: "reject", 3: "accept", 6: "accept"}
    )


def test_keyboard_review_on_the_real_file_with_its_images(page, tmp_path, capsys, shared_data):
    src = shared_data / REAL
    root = shared_data / "posetrack18_samples"
    assert run(["review", src, tmp_path / "review", "--images-root", root, "--quiet", *SENSITIVE], capsys)[0] == 0
    page.goto((tmp_path / "review" / "review.html").resolve().as_uri())
    page.wait_for_function("() => [...images.values()].some(im => im.complete && im.naturalWidth > 0)")
    shown = page.evaluate("() => [...images.keys()]")
    # the shown proposal's frames and one frame of each neighbour, not every proposal's
    own, every = page.evaluate(
        "() => [V[current].images.filter(p => p).length, new Set(V.flatMap(v => v.images).filter(p => p)).size]"
    )
    assert 1 <= len(shown) <= own + 2 and (len(shown) < every or every <= own + 2)
    assert all(Path(tmp_path / "review", s).resolve().is_file() for s in shown)
    doc, exported = review_in_browser(page, tmp_path / "review", ["a", "r", "a"])
    assert len(doc["proposals"]) == 3
    check_applied(capsys, src, doc, exported, tmp_path, {0: "accept", 1: "reject", 2: "accept"})


def test_keyboard_review_of_a_folder(page, tmp_path, capsys):
    src = example_folder(tmp_path)
    assert run(["review", src, tmp_path / "review", "--quiet"], capsys)[0] == 0
    doc, exported = review_in_browser(page, tmp_path / "review", ["r", "a", "a", "j", "r"])
    assert "file:" in page.text_content("#facts")  # which file each proposal is in
    want = {0: "reject", 1: "accept", 2: "accept", 4: "reject"}
    assert {p["id"]: p["decision"] for p in json.loads(exported.read_text())["proposals"] if p["decision"]} == want
    assert run(["apply", src, exported, tmp_path / "out", "--quiet"], capsys)[0] == 0
    folder_changes(src, tmp_path / "out", doc, {1, 2})


def test_smoothing_checkbox_goes_into_the_export(page, tmp_path, capsys):
    assert run(["review", EXAMPLE, tmp_path / "review", "--quiet"], capsys)[0] == 0
    page.goto((tmp_path / "review" / "review.html").resolve().as_uri())
    page.check("#smoothing")
    page.keyboard.press("a")
    page.wait_for_function(
        "() => (JSON.parse(localStorage.getItem(STORE)) || {}).smoothing === 'apply' && "
        "JSON.parse(localStorage.getItem(STORE)).decisions[0] === 'accept'"
    )  # kept in the browser
    doc, exported = review_in_browser(page, tmp_path / "review", [])  # opens the page again: the decisions are back
    got = json.loads(exported.read_text())
    assert got["smoothing"] == "apply" and got["proposals"][0]["decision"] == "accept"
    out = tmp_path / "out.json"
    assert run(["apply", EXAMPLE, exported, out, "--quiet"], capsys)[0] == 0
    assert len(changed_keypoints(EXAMPLE, out)) == doc["smoothing_keypoints"] + len(doc["proposals"][0]["changes"])


def test_thousands_of_proposals_render_one_at_a_time(page, tmp_path, capsys):
    """A page with 4,000 proposals (the example's, repeated) keeps one proposal in the document and
    at most its and its neighbours' frame images."""
    assert run(["review", EXAMPLE, tmp_path / "review", "--quiet"], capsys)[0] == 0
    big = tmp_path / "big.html"
    big.write_text(
        load_script("bench_review_page").repeated_page((tmp_path / "review" / "review.html").read_text(), 4000)
    )
    page.goto(big.resolve().as_uri())
    for _ in range(50):
        page.keyboard.press("a")
    assert page.text_content("#left") == str(4000 - 50)
    assert page.evaluate("() => images.size") <= 4  # this proposal's frames (here one) and its neighbours' first
    assert page.evaluate("() => document.querySelectorAll('*').length") < 400
    assert page.evaluate("() => document.getElementById('changes').querySelectorAll('tr').length") < 10


def test_a_page_without_proposals_says_so_and_still_exports(page, tmp_path, capsys, shared_data):
    src = shared_data / REAL  # its tracks are shorter than --min-poses: nothing is proposed
    assert run(["review", src, tmp_path / "review", "--quiet", "--min-poses", "100000"], capsys)[0] == 0
    doc, exported = review_in_browser(page, tmp_path / "review", ["a", "j"])
    assert doc["proposals"] == [] and page.is_visible("#empty")
    assert json.loads(exported.read_text()) == doc


def test_exported_decisions_import_into_a_fresh_browser(browser, tmp_path, capsys):
    assert run(["review", EXAMPLE, tmp_path / "review", "--quiet"], capsys)[0] == 0
    doc = json.loads((tmp_path / "review" / "decisions.json").read_text())
    for p in doc["proposals"]:
        p["decision"] = ("accept", "reject", None)[p["id"] % 3]
    doc["smoothing"] = "apply"
    (tmp_path / "made.json").write_text(json.dumps(doc))
    wrong = dict(doc, proposals=doc["proposals"][1:])
    (tmp_path / "wrong.json").write_text(json.dumps(wrong))
    context = browser.new_context(accept_downloads=True)
    page = context.new_page()
    page.goto((tmp_path / "review" / "review.html").resolve().as_uri())
    page.set_input_files("#import-file", str(tmp_path / "wrong.json"))
    page.wait_for_function("() => document.getElementById('status').textContent.startsWith('not imported')")
    assert page.text_content("#n-accepted") == "0"
    page.set_input_files("#import-file", str(tmp_path / "made.json"))
    page.wait_for_function("() => document.getElementById('status').textContent.startsWith('imported')")
    assert page.text_content("#n-accepted") == "3" and page.text_content("#n-rejected") == "3"
    assert page.is_checked("#smoothing")
    with page.expect_download() as download:
        page.click("#export")
    download.value.save_as(tmp_path / "exported.json")
    assert json.loads((tmp_path / "exported.json").read_text()) == doc
    context.close()


def test_names_that_would_end_the_script_leave_the_page_working(page, tmp_path, capsys):
    """A file name, track ids, a video id and keypoint names of <!--<script> and </script>: the page shows the
    proposals with those names as text, and its export applies."""
    src = hostile_file(tmp_path / "in")
    assert run(["review", src, tmp_path / "review", "--quiet"], capsys)[0] == 0
    doc, exported = review_in_browser(page, tmp_path / "review", ["a", "r"])
    assert page.text_content("#n-accepted") == "1" and page.text_content("#n-rejected") == "1"
    assert HOSTILE[2] in page.text_content("#facts") and page.title() == f"jarfix review: {src.name}"
    check_applied(capsys, src, doc, exported, tmp_path, {0: "accept", 1: "reject"})

"""maglevctl report: the design review of the rig's build, checked against the artefacts and in Chromium.

The rig's build is made once per test run by the same steps as ``make demo``
(conftest.py's ``rig_build``: the single maglev for Experiment 1 and controller
(32), then ``pipeline`` on the triple-maglev spec, which ends by writing
report.html).
Expected values come from the artefacts themselves, read here with h5py,
json and numpy by a resolver of the page's ``data-src`` addresses that
shares no code with the report.
"""

from __future__ import annotations

import json
import math
import os
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app
from tests.conftest import PLANTS, ROOT

pytestmark = pytest.mark.slow

#: The browser test's screenshots and PDF go here (build/ is the project's artefact directory, git-ignored).
SHOT_DIR = ROOT / "build"

#: Phone width of the mobile check [CSS px] (a common phone's viewport).
PHONE_WIDTH = 390


# --------------------------------------------------------------------------- the build


# --------------------------------------------------------------------------- an independent resolver


def resolve(root: Path, src: str):
    """The value at a data-src address (grammar: maglevctl/report/artefacts.py, docs/report.md)."""
    import h5py

    base, _, pointer = src.partition("#")
    m = re.fullmatch(r"(.*?)(?:\[([0-9,]+)\])?", base)
    base, index = m.group(1), m.group(2)
    if ":" in base:
        file, where = base.split(":", 1)
        path, _, attr = where.partition("@")
        with h5py.File(root / file, "r") as f:
            obj = f[path] if path not in ("", "/") else f
            raw = obj.attrs[attr] if attr else obj[()]
        if isinstance(raw, bytes):
            raw = raw.decode()
        value = raw
    elif base.endswith(".json"):
        value = json.loads((root / base).read_text())
    else:  # a tab-separated table
        value = np.loadtxt(root / base, delimiter="\t", ndmin=2)
    if index is not None:
        value = np.asarray(value)[tuple(int(i) for i in index.split(","))]
    if pointer:
        doc = json.loads(value) if isinstance(value, str) else value
        for token in pointer.lstrip("/").split("/") if pointer != "/" else []:
            token = token.replace("~1", "/").replace("~0", "~")
            doc = doc[int(token)] if isinstance(doc, list) else doc[token]
        value = doc
    if isinstance(value, np.generic):
        value = value.item()
    return value


def _as_float(v) -> float:
    """A stored number as float (certificate.json writes infinities as the strings "inf" / "-inf")."""
    return float(v)


def displayed_matches(text: str, true: float) -> bool:
    """``text`` is ``true`` rounded to the digits shown (half a unit of the last shown digit)."""
    t = text.strip()
    if t in ("inf", "-inf", "not defined"):  # a stored NaN reads "not defined" (never "nan")
        return (math.isnan(true) and t == "not defined") or (math.isinf(true) and float(t) == true)
    mant, _, exp = t.lower().partition("e")
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    place = 10.0 ** (-decimals + (int(exp) if exp else 0))
    return abs(float(t) - true) <= 0.5 * place * (1 + 1e-9) + 1e-300


class _Spans(HTMLParser):
    """Every element with data-src / data-bool / data-file, its attributes and text."""

    def __init__(self) -> None:
        super().__init__()
        self.items: list[dict] = []
        self._open: list[dict | None] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if any(k in a for k in ("data-src", "data-file")) and tag in ("span", "code"):
            item = {"tag": tag, **a, "text": ""}
            self.items.append(item)
            self._open.append(item)
        elif tag in ("span", "code"):
            self._open.append(None)

    def handle_endtag(self, tag):
        if tag in ("span", "code") and self._open:
            self._open.pop()

    def handle_data(self, data):
        for item in self._open:
            if item is not None:
                item["text"] += data


def page_items(html_text: str) -> list[dict]:
    p = _Spans()
    p.feed(html_text)
    return p.items


def check_items_against_artefacts(root: Path, items: list[dict]) -> dict[str, int]:
    """Assert every tagged number, flag, string and file row equals the artefact; returns counts by kind."""
    counts = {"num": 0, "bool": 0, "str": 0, "file": 0}
    for it in items:
        if "data-file" in it:
            rel = it["data-file"]
            if it["tag"] == "code":
                import hashlib

                assert it["text"] == hashlib.sha256((root / rel).read_bytes()).hexdigest(), rel
            else:
                assert int(it["data-size"]) == (root / rel).stat().st_size, rel
            counts["file"] += 1
            continue
        src = it["data-src"]
        true = resolve(root, src)
        if "data-bool" in it:
            assert it["data-bool"] == str(bool(true)).lower(), src
            counts["bool"] += 1
        elif "data-value" in it:
            x = _as_float(true)
            assert repr(true) == it["data-value"] or float(it["data-value"]) == x, (src, it["data-value"], true)
            shown = abs(x) if it.get("data-abs") else x
            assert displayed_matches(it["text"], shown * float(it.get("data-scale", 1.0))), (src, it["text"], true)
            counts["num"] += 1
        elif "data-null" in it:
            assert true is None, src
        else:
            assert it["text"] == str(true), (src, it["text"], true)
            counts["str"] += 1
    return counts


def _scalar_number_paths(obj, prefix: str) -> list[str]:
    """Pointers of every scalar number (not bool) below a JSON value."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            token = str(k).replace("~", "~0").replace("/", "~1")  # RFC 6901
            out += _scalar_number_paths(v, f"{prefix}/{token}")
    elif isinstance(obj, list):
        if len(obj) <= 12:
            for i, v in enumerate(obj):
                out += _scalar_number_paths(v, f"{prefix}/{i}")
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out.append(prefix)
    return out


# --------------------------------------------------------------------------- tests


def test_pipeline_report_shows_the_artefacts_numbers(rig_build):
    """Every tagged value on the page equals its artefact; every check's numbers and the key design fields appear."""
    html_text = (rig_build / "report.html").read_text()
    items = page_items(html_text)
    counts = check_items_against_artefacts(rig_build, items)
    assert counts["num"] > 300 and counts["bool"] > 10 and counts["file"] > 100, counts
    srcs = {it.get("data-src") for it in items}
    for cert_name in ("design.certificate.json", "design_integral.certificate.json"):
        cert = json.loads((rig_build / cert_name).read_text())
        for i, c in enumerate(cert["checks"]):
            assert f"{cert_name}#/checks/{i}/name" in srcs
            assert f"{cert_name}#/checks/{i}/method" in srcs
            for p in _scalar_number_paths(c["numbers"], f"{cert_name}#/checks/{i}/numbers"):
                assert p in srcs, p
            for p in _scalar_number_paths(c["tolerances"], f"{cert_name}#/checks/{i}/tolerances"):
                assert p in srcs, p
        for key in ("design_sha256", "plant_spec_sha256"):
            assert f"{cert_name}#/hashes/{key}" in srcs
        assert f"{cert_name}#/verdict/passed" in srcs
    for design in ("design.h5", "design_integral.h5"):
        for field in ("@theta_max", "@theta_certified", "@theta_open_loop", "/theta"):
            assert f"{design}:/remote{field}" in srcs, field
    for a in ("maglev1", "maglev2", "maglev3"):
        for key in ("gamma", "gamma_opt", "gamma_achieved"):
            assert f"design.h5:/local/{a}@{key}" in srcs
    # the banner says what the certificates say
    verdicts = [json.loads((rig_build / n).read_text())["verdict"]["passed"] for n in ("design.certificate.json",
                                                                                       "design_integral.certificate.json")]
    assert f'data-verdict="{"PASS" if all(verdicts) else "FAIL"}"' in html_text
    # self-contained: no script, no external reference of any kind
    assert "<script" not in html_text.lower()
    assert not re.search(r'(?<![-\w])(?:src|href)="(?!#|data:)', html_text)
    assert "@import" not in html_text and "url(http" not in html_text


#: What no cell of the page may say: a JSON null or Python None shown as stored, a NaN, a negative zero
#: (docs/outputs.md: "never -0"), each as a whole word of the visible text.
UNREADABLE_CELL = re.compile(r"(?<![\w.-])(?:null|None|nan|NaN|-0(?:\.0*)?(?:e[+-]?0+)?)(?![\w.])")


class _VisibleText(HTMLParser):
    """The page's visible text, cell by cell: every td, th and dd's text (figures, styles excluded)."""

    CELLS = ("td", "th", "dd")

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[str] = []
        self._open: list[list[str]] = []
        self._skip = 0

    def handle_starttag(self, tag, attrs):
        if tag in ("svg", "style"):
            self._skip += 1
        elif tag in self.CELLS:
            self._open.append([])

    def handle_endtag(self, tag):
        if tag in ("svg", "style"):
            self._skip -= 1
        elif tag in self.CELLS and self._open:
            text = " ".join(self._open.pop())
            self.cells.append(text)
            if self._open:
                self._open[-1].append(text)

    def handle_data(self, data):
        if not self._skip and self._open:
            self._open[-1].append(data)


def test_every_cell_is_a_number_a_word_or_not_applicable(rig_build):
    """No cell of the rig's page shows null, None, nan or -0 (the integral design's trade-off offsets, the
    open-loop rate, the spec's omitted delay probabilities: "not applicable", "0", "uniform")."""
    parser = _VisibleText()
    parser.feed((rig_build / "report.html").read_text())
    assert len(parser.cells) > 200
    bad = [c for c in parser.cells if UNREADABLE_CELL.search(" ".join(c.split()))]
    assert not bad, bad[:10]
    for probe in ("null", "None", "nan", "-0 1/s", "-0", "-0.000", "(-0, 3)"):
        assert UNREADABLE_CELL.search(probe), probe  # the pattern itself catches each form
    for fine in ("0", "-0.5", "1e-05", "not applicable", "uniform", "-0.25 mm", "abc-0"):
        assert not UNREADABLE_CELL.search(fine), fine


def test_check_cards_let_their_numbers_wrap():
    """The certificate cards' numbers (model_match's relative differences) wrap inside the card instead of
    scrolling behind a bar: the style sheet says so for the cards' tables (measured in a browser by
    test_report_in_chromium's overflow check at phone width)."""
    css = (ROOT / "templates" / "report.html.j2").read_text()
    assert "article.check .tbl { overflow-x: visible; }" in css
    assert re.search(r"article\.check th, article\.check td \{[^}]*overflow-wrap: anywhere", css)


def test_report_command_reproduces_the_pipeline_page(rig_build, tmp_path):
    """`maglevctl report DIR -o F` gives the bytes pipeline wrote (same inputs, same page)."""
    out = tmp_path / "again.html"
    got = CliRunner().invoke(app, ["report", str(rig_build), "-o", str(out)])
    assert got.exit_code == 0, got.output
    assert out.read_bytes() == (rig_build / "report.html").read_bytes()


def test_reproduction_doc_is_up_to_date(rig_build):
    """docs/reproduction.md is what the report code makes of the rig's build, and covers every printed result."""
    import yaml

    from maglevctl.report.artefacts import ArtefactDir
    from maglevctl.report.reproduction import reproduction_markdown

    text = reproduction_markdown(ArtefactDir(rig_build))
    committed = (ROOT / "docs" / "reproduction.md").read_text()
    assert committed == text, "docs/reproduction.md is stale: run `make demo` then " \
                              "`maglevctl report build --reproduction docs/reproduction.md`"
    values = yaml.safe_load((PLANTS / "reference" / "paper_values.yaml").read_text())
    for item in values["items"]:
        assert f"| {item['provenance']} |" in text, item["id"]
    for label in ("(14)", "(31)", "(32)", "(33)", "preliminary single-maglev experiment", "Experiment 1",
                  "Experiment 2", "Experiment 3", "Experiment 4", "Table I", "Section VI", "Fig. 8"):
        assert label in text
    assert "not available" not in text
    assert str(rig_build) not in text


def test_reproduction_of_a_build_without_the_papers_comparison(rig_build, tmp_path):
    """A plant other than the rig's has traces without ``agrees_with_paper`` (simulate compares only the
    paper's experiments): the reproduction page still builds (it crashed with AttributeError on None)."""
    import shutil

    import h5py

    from maglevctl.report.artefacts import ArtefactDir
    from maglevctl.report.reproduction import reproduction_markdown

    build = tmp_path / "build"
    shutil.copytree(rig_build, build)
    stripped = 0
    for traces in (build / "traces").glob("*.h5"):
        with h5py.File(traces, "r+") as f:
            if "agrees_with_paper" in f.attrs:
                del f.attrs["agrees_with_paper"]
                stripped += 1
    assert stripped
    text = reproduction_markdown(ArtefactDir(build))
    assert "Experiment 4" in text


def test_report_bad_input_is_one_line(tmp_path):
    runner = CliRunner()
    got = runner.invoke(app, ["report", str(tmp_path / "nowhere")])
    assert got.exit_code == 2
    assert got.output.strip() == f"Error: {tmp_path / 'nowhere'}: no such build directory"
    mine = tmp_path / "notes.html"
    mine.write_text("<p>my notes</p>")
    got = runner.invoke(app, ["report", str(tmp_path), "-o", str(mine)])
    assert got.exit_code == 2
    assert got.output.strip() == f"Error: {mine}: exists and was not written by maglevctl report; refusing to overwrite it"
    assert mine.read_text() == "<p>my notes</p>"


# --------------------------------------------------------------------------- in a real browser


@pytest.fixture(scope="module")
def chromium() -> str:
    from tests._chromium import chromium_binary

    binary = chromium_binary()
    if binary is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed (.ci/run installs Debian's chromium)")
        pytest.skip("chromium not installed (CI installs it and fails instead of skipping)")
    return binary


def test_report_in_chromium(rig_build, chromium):
    """The rendered page: nothing fetched, every figure drawn, the DOM's numbers equal the artefacts,
    usable at phone width, printable to PDF; screenshots under build/."""
    from tests._chromium import Browser, print_to_pdf

    page = rig_build / "report.html"
    url = page.as_uri()
    b = Browser(chromium)
    try:
        b.viewport(1100, 900)
        b.open(url)
        assert b.requests() == [url], b.requests()
        n_svg = (page.read_text()).count('<svg role="img"')
        state = b.evaluate("""(() => {
            const svgs = Array.from(document.querySelectorAll('svg.plot'));
            const imgs = Array.from(document.images);
            return {svgs: svgs.length,
                    drawn: svgs.filter(s => { const r = s.getBoundingClientRect();
                                              return r.width > 100 && r.height > 50 && s.querySelector('path'); }).length,
                    imgs: imgs.length, loaded: imgs.filter(i => i.complete && i.naturalWidth > 0).length,
                    banner: document.getElementById('verdict').dataset.verdict};
        })()""")
        assert state["svgs"] == n_svg > 10 and state["drawn"] == n_svg, state
        assert state["imgs"] == state["loaded"], state
        assert state["banner"] == "PASS"
        # the numbers as the browser renders them
        rendered = b.evaluate("""Array.from(document.querySelectorAll('[data-src],[data-file]')).map(e => {
            const o = {tag: e.tagName.toLowerCase(), text: e.textContent};
            for (const k of Object.keys(e.dataset)) o['data-' + k.replace(/[A-Z]/g, c => '-' + c.toLowerCase())] = e.dataset[k];
            return o; })""")
        counts = check_items_against_artefacts(rig_build, rendered)
        assert counts["num"] > 300, counts
        w, h = b.full_page_screenshot(SHOT_DIR / "report_screenshot.png")
        assert w == 1100 and h > 5000
        # phone width: the page itself does not scroll sideways (wide tables scroll in their own box)
        b.viewport(PHONE_WIDTH, 844, mobile=True)
        b.page("Page.reload")
        b.wait_event("Page.loadEventFired")
        widths = b.evaluate("[document.documentElement.scrollWidth, window.innerWidth, "
                            "Math.max(...Array.from(document.querySelectorAll('svg.plot')).map(s => "
                            "s.getBoundingClientRect().right))]")
        assert widths[0] <= PHONE_WIDTH and widths[1] == PHONE_WIDTH and widths[2] <= PHONE_WIDTH, widths
        b.full_page_screenshot(SHOT_DIR / "report_screenshot_phone.png")
        assert set(b.requests()) == {url}
    finally:
        b.close()
    pdf = SHOT_DIR / "report.pdf"
    if pdf.exists():
        pdf.unlink()
    done = print_to_pdf(chromium, url, pdf)
    assert done.returncode == 0, done.stderr[-2000:]
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF-")
    pages = len(re.findall(rb"/Type\s*/Page\b", data))
    assert pages >= 10, pages


def test_report_renders_checks_fields_and_monte_carlo_it_does_not_know(rig_build, tmp_path):
    """Artefacts other stages add later (a new check, a new /remote field, Monte Carlo outcomes) appear as they are."""
    import shutil

    import h5py

    from maglevctl.report import report_html

    d = tmp_path / "build"
    shutil.copytree(rig_build, d)
    cert = json.loads((d / "design.certificate.json").read_text())
    cert["checks"].append({"name": "future_check", "required": False, "passed": False, "method": "a bounded-real test",
                           "tolerances": {"gamma_rtol": 0.125}, "numbers": {"gamma_bound": 3.5, "per_delay": {"2": 1.75}}})
    cert["verdict"]["passed"] = False
    (d / "design.certificate.json").write_text(json.dumps(cert, indent=2, sort_keys=True))
    with h5py.File(d / "design.h5", "a") as f:
        f["remote"].attrs["future_bound"] = 0.015625
        f["remote"].create_dataset("future_limit", data=np.array([2.5, 2.5, 2.5]))
    runs = 20
    with h5py.File(d / "traces" / "hierarchical.h5", "a") as f:
        mc = f.create_group("monte_carlo")
        mc.attrs["runs"] = runs
        mc.attrs["seed"] = 7
        mc.attrs["stays_up_share"] = 0.95
        mc.attrs["uncertainty"] = json.dumps({"R": 0.05})
        mc.create_dataset("peak_position_error_m", data=np.linspace(1e-3, 3e-3, runs))
        mc.create_dataset("final_position_error_m", data=np.linspace(5e-4, 2e-3, runs))
        mc.create_dataset("fall_time_s", data=np.full(runs, np.nan))
    html_text = report_html(d)
    items = page_items(html_text)
    check_items_against_artefacts(d, items)
    srcs = {it.get("data-src") for it in items}
    i = len(cert["checks"]) - 1
    assert {f"design.certificate.json#/checks/{i}/numbers/gamma_bound", f"design.certificate.json#/checks/{i}/numbers/per_delay/2",
            f"design.certificate.json#/checks/{i}/tolerances/gamma_rtol", "design.h5:/remote@future_bound",
            "design.h5:/remote/future_limit[0]", "traces/hierarchical.h5:/monte_carlo@stays_up_share"} <= srcs
    assert 'data-verdict="FAIL"' in html_text
    assert 'aria-label="mc-hierarchical"' in html_text


def test_a_corrupt_traces_file_is_one_line(rig_build, tmp_path):
    """Issue 26: corrupt HDF5 inputs are one line, traces included (the report reads them)."""
    import shutil

    build = tmp_path / "build"
    shutil.copytree(rig_build, build)
    traces = build / "traces" / "hierarchical.h5"
    data = bytearray(traces.read_bytes())
    data[0x30] ^= 0xFF  # the root object header (as the design-file test flips)
    traces.write_bytes(bytes(data))
    got = CliRunner().invoke(app, ["report", str(build), "-o", str(tmp_path / "r.html")])
    assert got.exit_code == 2, got.output
    assert got.stderr.strip().startswith(f"Error: corrupt traces file: {traces} ("), got.stderr
    assert not (tmp_path / "r.html").exists()

"""The rendered book as a reader sees it: headless Chromium (Debian's package) loads every page.

Needs a built book (`bash scripts/book`, HTML in `_build/html`) and `/usr/bin/chromium`;
skips without them, except under CI, where either missing is a failure. The book is served
from a localhost http.server thread that adds one inline script to each page: after the page
has loaded, it writes each figure's rendered and natural size into `data-*` attributes, so the
DOM that Chromium dumps says what the reader saw. Checked page by page (`page_problems`):

- the page has a title and a first heading; it loads nothing from another host, and math is
  rendered by the local MathJax;
- no paragraph holds a Markdown table's separator (`|---`, `|—`): a table that reached the page
  as raw pipes; the results tables of each chapter (EXPECTED_TABLES) are `<table>`s with the
  expected header;
- no absolute path of the machine that built the book (the clone's folder, the home folder),
  no `pybullet build time` banner;
- every figure has an alt text that says what it shows (not empty, not a file name: the cell's
  `mystnb` image metadata, tests/test_figure_captions.py);
- every figure loaded (a real image file, natural width > 0), is at least MIN_FIGURE_PX wide on
  the page and is not a thin strip of panels (height / width >= MIN_ASPECT); a chapter shows at
  least as many figures as its executed notebook has;
- links between pages resolve; the reproduction report shows one verdict per claim of
  `results/<profile>/report.json`;
- no code or output block of a cell (CODE_BLOCKS) is wider than the page's text column at a
  WINDOW-wide window (its scrollWidth, the width of its content, against the content width of
  `article.bd-article`, both measured by the injected script), nor scrolls inside its own box
  (scrollWidth > clientWidth); every chapter ends with an "Exercises" section.

`test_page_checks_catch_the_old_defects` feeds hand-made pages with each defect to the same
checks (no browser needed), so a check that could not fail would be caught. A screenshot of
every page is kept in `_build/screenshots/` for people to look at, and those of three pages
(ARTIFACT_PAGES) in `build/screenshots/`, which CI keeps as artifacts.
"""
import functools
import http.server
import json
import os
import re
import shutil
import subprocess
import threading
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urljoin, urlparse

import numpy as np
import pytest
import yaml

from conftest import ROOT, skip_or_fail

HTML = ROOT / "_build" / "html"
SCREENSHOTS = ROOT / "_build" / "screenshots"
ARTIFACTS = ROOT / "build" / "screenshots"   # three pages' screenshots, kept as CI artifacts
ARTIFACT_PAGES = ("notebooks/04_matching", "notebooks/07_adapgraspnet", "notebooks/12_reproduction_report")
STAGED_NOTEBOOKS = ROOT / "build" / "book" / "notebooks"
CHROMIUM = "/usr/bin/chromium"
WINDOW = (1280, 1600)  # a laptop's window (issue 29): where the old 676 px column made ~110 blocks scroll
FIGURE_CHAPTERS = {"notebooks/01_grasp_representation", "notebooks/02_judging_a_grasp"}
IMAGE_MAGIC = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"GIF8", b"<svg", b"<?xml")
MIN_FIGURE_PX = 300      # a figure narrower than this on the page is too small to read
MIN_ASPECT = 0.24        # height / width below this: a strip of panels each too small to read
RAW_TABLE = re.compile(r"\|\s*:?(-{3,}|—)")
FILE_NAME = re.compile(r"^\S*\.(png|jpe?g|gif|svg|pdf)$", re.IGNORECASE)   # an alt text that is a file name
REPORT_PAGE = "notebooks/12_reproduction_report"
# Header cells that each chapter's results tables start with (one entry per expected table).
EXPECTED_TABLES = {
    "notebooks/07_adapgraspnet": [("", "GP (%)", "FW-MAE (px)")],
    "notebooks/08_reproducing_tables": [("Method", "FW-MAE (pixel) paper"), ("Method", "GP (%) paper"),
                                        ("Epochs (paper)", "ours: epoch")],
    "notebooks/10_fragile_objects": [("category", "kind", "damage limit (N)"), ("Method", "Unstable", "Damaged"),
                                     ("Method", "Success", "Failure"), ("Object", "Column", "Outcome(s)")],
    "notebooks/11_safety_in_clutter": [("Scenario",)],
    REPORT_PAGE: [("Claim", "Paper", "Verdict"), ("Method", "Quantity", "Paper", "Ours")],
}
# The blocks of a cell, its code and its output, that must fit the text column (a wider one
# scrolls sideways). The column: the article's content box (the theme's `article.bd-article`).
CODE_BLOCKS = ("main .cell_input pre, main .cell_output pre, main .cell_output div.output, "
               "main .cell_output table, main .cell_output .highlight")
COLUMN = "main article.bd-article"
# Run in every page after load: sizes of the figures as laid out; the text column's content width
# (on <body>, data-column-width); and each code or output block's content width (scrollWidth,
# data-block-width) and box width (clientWidth, data-box-width), for the dumped DOM.
MEASURE = (b"<script>var CODE_BLOCKS = " + json.dumps(CODE_BLOCKS).encode() + b", COLUMN = "
           + json.dumps(COLUMN).encode() + b""";
window.addEventListener("load", function () {
  document.querySelectorAll("main img").forEach(function (im) {
    var r = im.getBoundingClientRect();
    im.setAttribute("data-rendered-width", Math.round(r.width));
    im.setAttribute("data-rendered-height", Math.round(r.height));
    im.setAttribute("data-natural-width", im.naturalWidth);
  });
  var col = document.querySelector(COLUMN);
  if (col) {
    var cs = getComputedStyle(col);
    document.body.setAttribute("data-column-width",
      Math.round(col.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight)));
  }
  document.querySelectorAll(CODE_BLOCKS).forEach(function (el) {
    el.setAttribute("data-block-width", el.scrollWidth);
    el.setAttribute("data-box-width", el.clientWidth);
    el.setAttribute("data-block-text", (el.textContent || "").trim().slice(0, 60));
  });
  document.body.setAttribute("data-measured", "1");
});</script>""")


def toc_files():
    """Every page of _toc.yml (root first), as paths without suffix: 'book/intro', 'notebooks/01_...'."""
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    files = [toc["root"]]

    def walk(entries):
        for e in entries or []:
            if "file" in e:
                files.append(str(Path(e["file"]).with_suffix("")))
            walk(e.get("sections"))

    walk(toc.get("chapters"))
    for part in toc.get("parts") or []:
        walk(part.get("chapters"))
    return files


PAGES = toc_files()


def machine_paths():
    """Absolute folders of this machine that must not appear on a page: the clone, the home folder."""
    paths = {str(ROOT)}
    home = os.path.expanduser("~")
    if home not in ("/", "") and len(home) > 1:
        paths.add(home.rstrip("/") + "/")
    return sorted(paths)


def chromium_flags(profile_dir):
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--window-size={WINDOW[0]},{WINDOW[1]}", "--hide-scrollbars",
            f"--user-data-dir={profile_dir}"]


class _MeasuringHandler(http.server.SimpleHTTPRequestHandler):
    """Serves the book; HTML pages get the MEASURE script before </body>."""

    def log_message(self, *args):
        pass

    def send_head(self):
        path = self.translate_path(self.path)
        if not path.endswith(".html") or not os.path.isfile(path):
            return super().send_head()
        body = Path(path).read_bytes().replace(b"</body>", MEASURE + b"</body>", 1)
        self.send_response(200)
        self.send_header("Content-Type", "text/html; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        import io

        return io.BytesIO(body)


@pytest.fixture(scope="module")
def server():
    if not (HTML / "index.html").exists():
        skip_or_fail(f"no built book at {HTML} (run: bash scripts/book)")
    if not Path(CHROMIUM).exists():
        skip_or_fail(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    handler = functools.partial(_MeasuringHandler, directory=str(HTML))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def profile_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("chromium-profile")
    yield d
    shutil.rmtree(d, ignore_errors=True)


def chromium(profile_dir, *args, timeout=90):
    r = subprocess.run([CHROMIUM, *chromium_flags(profile_dir), *args], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"chromium {' '.join(args)} exited {r.returncode}: {r.stderr[-2000:]}"
    return r.stdout


class PageParser(HTMLParser):
    """Collects, from a dumped DOM: title, first h1, images, paragraphs, tables and links of <main>."""

    def __init__(self):
        super().__init__()
        self.title, self.h1 = "", ""
        self.images, self.math_rendered, self.math_source = [], 0, 0
        self.resources = []  # every script, stylesheet, image and frame the page loads
        self.paragraphs, self.tables, self.links = [], [], []
        self.text = []       # all visible text of <main>
        self.measured = False
        self.column_width = None   # content width of the text column (px), from the measuring script
        self.blocks = []     # code and output blocks: (tag, content width, box width, text), px
        self.h2 = []         # the section headings of <main>
        self._in_title = self._in_h1 = self._in_body = False
        self._h2 = None
        self._main_depth = 0
        self._p = None       # text of the open <p>
        self._cell = None    # text of the open <th>/<td>
        self._row = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("script", "img", "iframe") and a.get("src"):
            self.resources.append(a["src"])
        elif tag == "link" and a.get("href") and (a.get("rel") or "") in ("stylesheet", "preload", "icon"):
            self.resources.append(a["href"])
        if tag == "title" and not self._in_body and not self.title:
            self._in_title = True  # the document title, not an SVG icon's <title>
        elif tag == "body":
            self._in_body = True
            self.measured = a.get("data-measured") == "1"
            if a.get("data-column-width"):
                self.column_width = int(a["data-column-width"])
        elif tag == "main":
            self._main_depth += 1
        elif tag == "h1" and self._main_depth and not self.h1:
            self._in_h1 = True
        elif tag == "img" and self._main_depth:
            self.images.append(a)
        elif tag == "p" and self._main_depth:
            self._p = []
        elif tag == "table" and self._main_depth:
            self.tables.append({"header": [], "rows": []})
        elif tag == "tr" and self.tables and self._main_depth:
            self._row = []
        elif tag in ("th", "td") and self._row is not None:
            self._cell = []
        elif tag == "a" and self._main_depth and a.get("href"):
            self.links.append(a["href"])
        if a.get("data-block-width") and self._main_depth:
            self.blocks.append((tag, int(a["data-block-width"]), int(a.get("data-box-width") or 0),
                                a.get("data-block-text", "")))
        if tag == "h2" and self._main_depth:
            self._h2 = []
        if tag == "mjx-container":
            self.math_rendered += 1
        if "math" in (a.get("class") or "").split():
            self.math_source += 1

    def handle_endtag(self, tag):
        if tag == "title":
            self._in_title = False
        elif tag == "main":
            self._main_depth -= 1
        elif tag == "h1":
            self._in_h1 = False
        elif tag == "h2" and self._h2 is not None:
            self.h2.append("".join(self._h2).replace("#", "").replace("\u00b6", "").strip())
            self._h2 = None
        elif tag == "p" and self._p is not None:
            self.paragraphs.append("".join(self._p))
            self._p = None
        elif tag in ("th", "td") and self._cell is not None:
            self._row.append(("th" if tag == "th" else "td", "".join(self._cell).strip()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            t = self.tables[-1]
            if self._row and all(kind == "th" for kind, _ in self._row) and not t["header"]:
                t["header"] = [text for _, text in self._row]
            else:
                t["rows"].append([text for _, text in self._row])
            self._row = None

    def handle_data(self, data):
        if self._in_title:
            self.title += data
        if self._in_h1:
            self.h1 += data
        if self._main_depth:
            self.text.append(data)
        if self._p is not None:
            self._p.append(data)
        if self._cell is not None:
            self._cell.append(data)
        if self._h2 is not None:
            self._h2.append(data)


def figure_outputs(page: str) -> int:
    """Number of image outputs in the executed notebook behind a chapter page (0 for Markdown pages)."""
    nb = STAGED_NOTEBOOKS / (Path(page).name + ".ipynb")
    if not page.startswith("notebooks/") or not nb.exists():
        return 0
    cells = json.loads(nb.read_text())["cells"]
    removed = {"remove-output", "remove-cell"}  # outputs the book deliberately does not show
    return sum(1 for c in cells if c["cell_type"] == "code"
               and not removed & set(c.get("metadata", {}).get("tags", []))
               for o in c.get("outputs", []) if any(k.startswith("image/") for k in o.get("data", {})))


def _has_header(tables, expected) -> bool:
    return any(tuple(t["header"][:len(expected)]) == tuple(expected) for t in tables)


def page_problems(p: PageParser, page: str, html_root: Path, page_url: str, server_url: str,
                  forbidden_paths, expected_tables=(), expected_figures: int = 0) -> list[str]:
    """Everything a reader would see wrong on one page (empty when the page is fine)."""
    bad = []
    if not p.title.strip() or "404" in p.title:
        bad.append(f"bad title {p.title!r}")
    if not p.h1.strip():
        bad.append("no heading in the main content")
    host = urlparse(server_url).netloc
    external = [r for r in p.resources if urlparse(urljoin(page_url, r)).netloc != host and not r.startswith("data:")]
    if external:
        bad.append(f"loads resources from the network: {external}")
    if p.math_source and not p.math_rendered:
        bad.append("math present but not rendered by MathJax (is the local copy served?)")
    raw = [t.strip()[:80] for t in p.paragraphs if RAW_TABLE.search(t)]
    if raw:
        bad.append(f"a Markdown table reached the page as raw pipes: {raw[0]!r}")
    for expected in expected_tables:
        if not _has_header(p.tables, expected):
            bad.append(f"no <table> with header {list(expected)} (tables: {[t['header'] for t in p.tables]})")
    text = "".join(p.text)
    for path in forbidden_paths:
        if path in text:
            i = text.index(path)
            bad.append(f"shows a path of the build machine: {text[max(0, i - 20):i + 60]!r}")
    if "pybullet build time" in text:
        bad.append("shows pybullet's 'pybullet build time' banner")
    for im in p.images:
        src = im.get("src", "")
        alt = (im.get("alt") or "").strip()
        if not alt or FILE_NAME.match(alt) or alt == Path(unquote(urlparse(src).path)).name:
            bad.append(f"image {src} has no alt text that says what it shows (alt {alt!r}): give its cell "
                       f"mystnb figure/image metadata")
        target = urlparse(urljoin(page_url, src))
        if target.netloc != host:
            bad.append(f"image {src} is not served by the book")
            continue
        f = html_root / unquote(target.path).lstrip("/")
        if not (f.is_file() and f.stat().st_size > 0 and f.read_bytes()[:8].lstrip().startswith(IMAGE_MAGIC)):
            bad.append(f"image {src} -> {f} is missing, empty or not an image")
            continue
        if p.measured:
            w, h = int(im.get("data-rendered-width", 0)), int(im.get("data-rendered-height", 0))
            if int(im.get("data-natural-width", 0)) <= 0:
                bad.append(f"image {src} did not load")
            elif w < MIN_FIGURE_PX:
                bad.append(f"figure {src} is {w} px wide on the page (< {MIN_FIGURE_PX})")
            elif h < MIN_ASPECT * w:
                bad.append(f"figure {src} is a thin strip ({w} x {h} px): its panels are too small to read")
    bad += block_problems(p)
    if page.startswith("notebooks/") and not any(h.startswith("Exercises") for h in p.h2):
        bad.append(f"no 'Exercises' section (sections: {p.h2})")
    if len(p.images) < expected_figures:
        bad.append(f"{len(p.images)} images shown, the notebook has {expected_figures} figures")
    for href in p.links:
        u = urlparse(urljoin(page_url, href))
        if u.netloc == host and u.path.endswith(".html"):
            if not (html_root / unquote(u.path).lstrip("/")).is_file():
                bad.append(f"link {href} leads nowhere")
    return bad


def block_problems(p: PageParser) -> list[str]:
    """Code and output blocks that do not fit: wider than the text column (the reader scrolls
    it sideways, whatever its own box), or scrolling inside their own box."""
    if not p.measured:
        return []
    if p.blocks and not p.column_width:
        return [f"the text column ({COLUMN}) was not measured: is this the theme's page?"]
    bad = []
    for tag, width, box, snippet in p.blocks:
        if width > p.column_width + 1:
            bad.append(f"a code or output block ({tag}) is {width} px wide, the text column {p.column_width} px: "
                       f"{snippet!r}")
        elif width > box + 1:
            bad.append(f"a code or output block ({tag}) scrolls sideways: {width} px wide in a {box} px box: "
                       f"{snippet!r}")
    return bad


def report_problems(p: PageParser, report: dict) -> list[str]:
    """The report page shows one row, with one verdict, per claim of report.json."""
    from adapgrasp_lite.book import report as R

    t = next((t for t in p.tables if t["header"][:3] == ["Claim", "Paper", "Verdict"]), None)
    if t is None:
        return ["no claims table"]
    bad = []
    if len(t["rows"]) != len(report["claims"]):
        bad.append(f"{len(t['rows'])} claim rows, report.json has {len(report['claims'])} claims")
    for row, claim in zip(t["rows"], report["claims"]):
        if row[0] != claim["claim"] or row[2] not in R.VERDICTS or row[2] != claim["verdict"]:
            bad.append(f"claim row {row[:3]} does not match {claim['claim']!r}: {claim['verdict']}")
    return bad


def screenshot_path(page) -> Path:
    return SCREENSHOTS / (page.replace("/", "__") + ".png")


RENDER_WORKERS = 3   # pages loaded at a time: a Chromium run of ~7 s spends most of it waiting


@pytest.fixture(scope="module")
def rendered(server, profile_dir):
    """page -> (the DOM Chromium dumped, the screenshot it took), for every page of PAGES: one
    Chromium run per page loads it once and writes both after the same virtual-time budget (two
    runs per page cost about 7 s each on two cores), RENDER_WORKERS pages at a time, each run with
    a profile folder of its own (two Chromiums must not share one). Both tests of a page read its
    run; a run that failed fails that page's tests only, with its error."""
    from concurrent.futures import ThreadPoolExecutor

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)

    def render(page):
        html_file = HTML / f"{page}.html"
        if not html_file.exists():
            return AssertionError(f"{page}: {html_file} was not built")
        shot = screenshot_path(page)
        shot.unlink(missing_ok=True)   # the check reads this run's file, never an older one
        try:
            dom = chromium(profile_dir / page.replace("/", "__"), "--virtual-time-budget=8000", "--dump-dom",
                           f"--screenshot={shot}", urljoin(server, f"{page}.html"))
        except (AssertionError, subprocess.SubprocessError, OSError) as e:
            return e
        return dom, shot

    with ThreadPoolExecutor(RENDER_WORKERS) as pool:
        done = dict(zip(PAGES, pool.map(render, PAGES)))

    def get(page):
        if isinstance(done[page], BaseException):
            raise done[page]
        return done[page]

    return get


def _load_page(page, server, rendered):
    p = PageParser()
    p.feed(rendered(page)[0])
    return p, urljoin(server, f"{page}.html")


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_page_reads_as_a_reader_sees_it(page, server, rendered):
    p, url = _load_page(page, server, rendered)
    assert p.measured, f"{page}: the measuring script did not run (page never finished loading?)"
    problems = page_problems(p, page, HTML, url, server, machine_paths(), EXPECTED_TABLES.get(page, ()),
                             figure_outputs(page))
    if page in FIGURE_CHAPTERS and not p.images:
        problems.append("a chapter with figures shows none")
    if page == REPORT_PAGE:
        profile = os.environ.get("PROFILE", "book")
        from adapgrasp_lite.experiments import reproduce

        report = json.loads((reproduce.results_dir(profile) / "report.json").read_text())
        problems += report_problems(p, report)
    assert not problems, f"{page}:\n  " + "\n  ".join(problems)


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_screenshot_is_a_non_blank_png(page, rendered):
    import cv2

    _, shot = rendered(page)
    assert shot.is_file(), f"{page}: Chromium wrote no screenshot"
    assert shot.read_bytes()[:8] == IMAGE_MAGIC[0], "screenshot is not a PNG"
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (WINDOW[1], WINDOW[0])
    # a rendered page has text: many distinct colours and a real spread of intensity
    assert img.std() > 10
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    if page in ARTIFACT_PAGES:   # kept for people to look at: CI keeps build/
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, ARTIFACTS / shot.name)


# ----------------------------------------------------------------------------------------------
# The checks themselves, on hand-made pages with the defects the book used to have
# ----------------------------------------------------------------------------------------------
def _page(body: str, tmp_path: Path, images=(), column: int | None = 960) -> PageParser:
    for name, data in images:
        (tmp_path / name).write_bytes(data)
    p = PageParser()
    col = "" if column is None else f" data-column-width='{column}'"
    p.feed(f"<html><head><title>A page</title></head><body data-measured='1'{col}><main><h1>Heading</h1>{body}"
           f"</main></body></html>")
    return p


def _png(w, h):
    import cv2

    return cv2.imencode(".png", np.full((h, w, 3), 200, np.uint8))[1].tobytes()


def test_page_checks_catch_the_old_defects(tmp_path):
    url, server = "http://127.0.0.1:1/notebooks/x.html", "http://127.0.0.1:1/"
    (tmp_path / "notebooks").mkdir()
    check = functools.partial(page_problems, page="notebooks/x", html_root=tmp_path, page_url=url,
                              server_url=server, forbidden_paths=["/home/builder/clone"])
    good_img = [("notebooks/fig.png", _png(800, 400))]
    exercises = "<section><h2>Exercises<a class='headerlink'>#</a></h2><ol><li>x</li></ol></section>"
    good = _page("<p>Text.</p><img src='fig.png' alt='A plot of GP against epoch' data-rendered-width='800' "
                 "data-rendered-height='400' "
                 "data-natural-width='1600'><table><thead><tr><th>Method</th><th>GP (%) paper</th></tr></thead>"
                 "<tbody><tr><td>a</td><td>1</td></tr></tbody></table>"
                 # blocks that fit: a 79-column line (~640 px), one exactly as wide as the column
                 "<div class='cell_input'><pre data-block-width='640' data-box-width='956'>x</pre></div>"
                 "<div class='cell_output'><pre data-block-width='960' data-box-width='960'>y</pre></div>"
                 + exercises, tmp_path, good_img)
    assert check(good, expected_tables=[("Method", "GP (%) paper")]) == []
    assert len(good.blocks) == 2 and good.column_width == 960
    unmeasured = _page("<pre data-block-width='640' data-box-width='956'>x</pre>" + exercises, tmp_path, column=None)
    assert any("text column" in x and "not measured" in x for x in check(unmeasured))
    # the defects of the old book, one at a time: each is reported
    cases = {
        "raw pipes": ("<p>| Method | FW-MAE (pixel) paper |\n|—|—|\n| GG-CNN-M | 18.79 |</p>", "raw pipes"),
        "raw pipes, dashes": ("<p>| a | b | |---|---| | 1 | 2 |</p>", "raw pipes"),
        "no table": ("<p>no table here</p>", "no <table> with header"),
        "machine path": ("<pre>PosixPath('/home/builder/clone/runs/book/ggcnn/checkpoint.pt')</pre>", "path of the build"),
        "banner": ("<pre>pybullet build time: Jan 29 2025 23:17:20</pre>", "pybullet build time"),
        "tiny figure": ("<img src='fig.png' data-rendered-width='150' data-rendered-height='120' "
                        "data-natural-width='400'>", "px wide"),
        "strip": ("<img src='fig.png' data-rendered-width='800' data-rendered-height='145' "
                  "data-natural-width='1600'>", "thin strip"),
        "missing image": ("<img src='nothere.png' data-rendered-width='800' data-rendered-height='400' "
                          "data-natural-width='0'>", "missing"),
        "dead link": ("<a href='99_nothing.html'>x</a>", "leads nowhere"),
        "wide output": ("<div class='cell_output'><pre data-block-width='1210' data-box-width='790' "
                        "data-block-text='profile: book | Profile(...)'>x</pre></div>", "the text column 960 px"),
        # the old check's blind spot: a 90-column code line fits its 1040 px box, not the 960 px column
        "code wider than the column": ("<div class='cell_input'><pre data-block-width='1010' data-box-width='1040' "
                                       "data-block-text='print(...)'>x</pre></div>", "1010 px wide, the text column"),
        "scrolls in its box": ("<div class='cell_output'><pre data-block-width='700' data-box-width='600' "
                               "data-block-text='a table'>x</pre></div>", "scrolls sideways"),
        "no exercises": ("<section><h2>Summary</h2></section>", "no 'Exercises' section"),
        "alt is the file name": ("<img src='../_images/3f2a.png' alt='../_images/3f2a.png' data-rendered-width='800' "
                                 "data-rendered-height='400' data-natural-width='1600'>", "no alt text"),
        "no alt": ("<img src='fig.png' data-rendered-width='800' data-rendered-height='400' "
                   "data-natural-width='1600'>", "no alt text"),
    }
    for name, (body, expect) in cases.items():
        body = body if name == "no exercises" else body + exercises
        problems = check(_page(body, tmp_path, good_img), expected_tables=[("Method", "GP (%) paper")]
                         if name == "no table" else ())
        assert any(expect in x for x in problems), f"{name}: not caught ({problems})"


def test_report_check_needs_one_verdict_per_claim(tmp_path):
    report = {"claims": [{"claim": "A holds", "verdict": "supported"}, {"claim": "B holds", "verdict": "contradicted"}]}
    head = "<tr><th>Claim</th><th>Paper</th><th>Verdict</th></tr>"
    ok = _page(f"<table>{head}<tr><td>A holds</td><td>P</td><td>supported</td></tr>"
               f"<tr><td>B holds</td><td>P</td><td>contradicted</td></tr></table>", tmp_path)
    assert report_problems(ok, report) == []
    short = _page(f"<table>{head}<tr><td>A holds</td><td>P</td><td>supported</td></tr></table>", tmp_path)
    assert report_problems(short, report)
    wrong = _page(f"<table>{head}<tr><td>A holds</td><td>P</td><td>maybe</td></tr>"
                  f"<tr><td>B holds</td><td>P</td><td>contradicted</td></tr></table>", tmp_path)
    assert report_problems(wrong, report)

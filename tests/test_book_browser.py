"""The rendered book in a real browser: headless Chromium (Debian's package) loads every page.

Needs a built book (`bash scripts/book`, HTML in `_build/html`) and `/usr/bin/chromium`;
skips without them, except under CI, where either missing is a failure. The book is served
from a localhost http.server thread; Chromium runs JavaScript (MathJax included) and dumps
the resulting DOM, which is checked page by page:

- the page has a title and a first heading;
- every <img> in the main content resolves to an existing, non-empty image file;
- a notebook chapter shows at least as many images as its executed notebook has figure outputs,
  and the chapters in FIGURE_CHAPTERS have at least one;
- the page loads no script, stylesheet or image from another host, and pages with math have it
  rendered by the local MathJax (the book needs no network);
- a screenshot of a chapter is a valid, non-blank PNG.
"""
import functools
import http.server
import json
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
STAGED_NOTEBOOKS = ROOT / "build" / "book" / "notebooks"
CHROMIUM = "/usr/bin/chromium"
FIGURE_CHAPTERS = {"notebooks/01_grasp_representation", "notebooks/02_judging_a_grasp"}
IMAGE_MAGIC = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"GIF8", b"<svg", b"<?xml")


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


def chromium_flags(profile_dir):
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--user-data-dir={profile_dir}"]


@pytest.fixture(scope="module")
def server():
    if not (HTML / "index.html").exists():
        skip_or_fail(f"no built book at {HTML} (run: bash scripts/book)")
    if not Path(CHROMIUM).exists():
        skip_or_fail(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    handler = functools.partial(_QuietHandler, directory=str(HTML))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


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
    """Collects the title, the first h1 and the images inside <main> of a dumped DOM."""

    def __init__(self):
        super().__init__()
        self.title, self.h1 = "", ""
        self.images, self.math_rendered, self.math_source = [], 0, 0
        self.resources = []  # every script, stylesheet, image and frame the page loads
        self._in_title = self._in_h1 = self._in_body = False
        self._main_depth = 0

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
        elif tag == "main":
            self._main_depth += 1
        elif tag == "h1" and self._main_depth and not self.h1:
            self._in_h1 = True
        elif tag == "img" and self._main_depth:
            self.images.append(a.get("src", ""))
        elif tag == "mjx-container":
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

    def handle_data(self, data):
        if self._in_title:
            self.title += data
        if self._in_h1:
            self.h1 += data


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


@pytest.mark.parametrize("page", PAGES)
def test_page_renders_with_its_figures(page, server, profile_dir):
    html_file = HTML / f"{page}.html"
    assert html_file.exists(), f"{page}: {html_file} was not built"
    url = urljoin(server, f"{page}.html")
    dom = chromium(profile_dir, "--virtual-time-budget=8000", "--dump-dom", url)
    p = PageParser()
    p.feed(dom)
    assert p.title.strip() and "404" not in p.title, f"{page}: bad title {p.title!r}"
    assert p.h1.strip(), f"{page}: no heading in the main content"
    external = [r for r in p.resources if urlparse(urljoin(url, r)).netloc != urlparse(server).netloc
                and not r.startswith("data:")]
    assert not external, f"{page}: loads resources from the network: {external}"
    for src in p.images:
        target = urlparse(urljoin(url, src))
        assert target.netloc == urlparse(server).netloc, f"{page}: image {src} is not served by the book"
        f = HTML / unquote(target.path).lstrip("/")
        assert f.is_file() and f.stat().st_size > 0, f"{page}: image {src} -> {f} is missing or empty"
        assert f.read_bytes()[:8].lstrip().startswith(IMAGE_MAGIC), f"{page}: {f} is not an image"
    expected = figure_outputs(page)
    assert len(p.images) >= expected, f"{page}: {len(p.images)} images shown, the notebook has {expected} figures"
    if page in FIGURE_CHAPTERS:
        assert p.images, f"{page}: a chapter with figures shows none"
    if p.math_source:
        assert p.math_rendered, f"{page}: math present but not rendered by MathJax (is the local copy served?)"


def test_screenshot_is_a_non_blank_png(server, profile_dir, tmp_path):
    import cv2

    page = next((p for p in PAGES if p in FIGURE_CHAPTERS), PAGES[0])
    shot = tmp_path / "page.png"
    chromium(profile_dir, "--virtual-time-budget=8000", "--window-size=1280,1600", "--hide-scrollbars",
             f"--screenshot={shot}", urljoin(server, f"{page}.html"))
    assert shot.read_bytes()[:8] == IMAGE_MAGIC[0], "screenshot is not a PNG"
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (1600, 1280)
    # a rendered page has text and figures: many distinct colours and a real spread of intensity
    assert img.std() > 10
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50

"""Open a report.html in headless Chromium (Debian's chromium) and check what a reader sees.

One call per report, from any test:

    from report_browser import check_report

    page = check_report(out / "report.html", tmp_path, banner="Verdict: agree",
                        tables={"Summary: agree": ["difference", "limit", "result"]}, min_images=2)
    page.tables["Summary: agree"].column("result")       # -> ["pass", "pass", ...]

It asserts that the page is self-contained (every src/href a data: URI, no <script>), that Chromium
logs no console message (script errors, CSP violations, failed loads), that the screenshot is not
blank and shows each embedded image (its most common colour is on the screen), that the banner
(id "verdict" or "status", eurocalib.report) starts with `banner`, that each named table is there
with the named columns, and (units=True) that every numeric column of every table says its unit:
in the header ("rotation [deg]"), in a "unit" column, or in the cells ("0.03 px"). Integer
columns are counts and need none. It returns the Page (DOM text, tables, images, screenshot).

The screenshot is taken of a `window` = (width, height) viewport, tall enough for the page by
default; set EUROCALIB_SCREENSHOTS=DIR to keep a copy of every screenshot (to look at them).
Chromium missing: the test is skipped with the path it looked for.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--enable-logging=stderr", "--v=0"]
_NUMBER = re.compile(r"^[-+\u2212]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_INTEGER = re.compile(r"^[-+]?\d+$")
_UNIT_IN_HEADER = re.compile(r"\[[^\]]+\]")


def _chromium(url: str, tmp: Path, name: str, *args) -> subprocess.CompletedProcess:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"chromium not found at {CHROMIUM} (Debian package chromium)")
    cmd = [CHROMIUM, *_FLAGS, f"--user-data-dir={tmp / (name + '-profile')}", *args, url]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"chromium failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    return proc


def console_messages(stderr: str) -> list[str]:
    """Chromium logs every console message, uncaught exception, CSP violation and failed load as a
    "...:CONSOLE(...)..." line on stderr."""
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln]


def _render(html_path: Path, tmp: Path, name: str, window, dom: bool):
    """One chromium run: (console lines, screenshot HxWx3 BGR, the DOM after loading or None)."""
    import cv2

    shot = Path(tmp) / f"{name}.png"
    proc = _chromium(Path(html_path).resolve().as_uri(), Path(tmp), name, f"--window-size={window[0]},{window[1]}",
                     f"--screenshot={shot}", *(["--dump-dom"] if dom else []))
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None, f"no screenshot written: {proc.stderr[-2000:]}"
    keep = os.environ.get("EUROCALIB_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(keep) / f"{Path(html_path).parent.name}-{name}.png")
    return console_messages(proc.stderr), img, (proc.stdout if dom else None)


def render_in_chromium(html_path: Path, tmp: Path, name: str = "shot", window=(1200, 1600)):
    """Screenshot html_path in headless chromium; returns (console lines, screenshot HxWx3 BGR)."""
    return _render(html_path, tmp, name, window, dom=False)[:2]


@dataclass
class DomTable:
    title: str
    header: list
    rows: list  # lists of cell texts
    classes: list  # per row, per cell: the td's class attribute

    def column(self, name: str) -> list:
        j = self.header.index(name)
        return [r[j] for r in self.rows if j < len(r)]


@dataclass
class Page:
    text: str  # every text node, whitespace collapsed
    banner: str | None
    tables: dict  # data-title -> DomTable
    images: list  # [{"alt", "src"}]
    captions: list
    screenshot: np.ndarray | None = None
    screenshot_path: Path | None = None
    console: list = field(default_factory=list)


class _Dom(HTMLParser):
    """Just what the checks need: texts, the banner, tables (data-title, th, td + class), imgs."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.texts, self.tables, self.images, self.captions = [], {}, [], []
        self.banner_parts, self.in_banner = [], 0
        self.table = None
        self.cell = None
        self.row = None
        self.in_caption = False
        self.caption = []
        self.skip = 0  # inside <style>/<title>

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("style", "title"):
            self.skip += 1
        if self.in_banner:
            self.in_banner += 1 if tag not in ("br", "img", "meta") else 0
        elif tag == "div" and a.get("id") in ("verdict", "status"):
            self.in_banner = 1
        if tag == "table":
            self.table = DomTable(a.get("data-title", ""), [], [], [])
        elif tag == "tr" and self.table is not None:
            self.row = ([], [])
        elif tag in ("td", "th") and self.table is not None:
            self.cell = ([], tag, a.get("class") or "")
        elif tag == "img":
            self.images.append({"alt": a.get("alt", ""), "src": a.get("src", "")})
        elif tag == "figcaption":
            self.in_caption, self.caption = True, []

    def handle_endtag(self, tag):
        if tag in ("style", "title"):
            self.skip -= 1
        if self.in_banner:
            self.in_banner -= 1
        if tag in ("td", "th") and self.cell is not None and self.row is not None:
            text = " ".join("".join(self.cell[0]).split())
            if self.cell[1] == "th":
                self.table.header.append(text)
            else:
                self.row[0].append(text)
                self.row[1].append(self.cell[2])
            self.cell = None
        elif tag == "tr" and self.row is not None:
            if self.row[0]:
                self.table.rows.append(self.row[0])
                self.table.classes.append(self.row[1])
            self.row = None
        elif tag == "table" and self.table is not None:
            self.tables[self.table.title] = self.table
            self.table = None
        elif tag == "figcaption":
            self.in_caption = False
            self.captions.append(" ".join("".join(self.caption).split()))

    def handle_data(self, data):
        if self.skip:
            return
        self.texts.append(data)
        if self.in_banner:
            self.banner_parts.append(data)
        if self.cell is not None:
            self.cell[0].append(data)
        if self.in_caption:
            self.caption.append(data)


def parse_page(dom: str) -> Page:
    p = _Dom()
    p.feed(dom)
    banner = " ".join(" ".join(p.banner_parts).split()) or None
    return Page(" ".join(" ".join(p.texts).split()), banner, p.tables, p.images, p.captions)


def columns_without_units(page: Page, ignore=()) -> list[str]:
    """"table / column" of every column with non-integer numbers and no unit: none in the header
    ("[unit]"), no "unit" column in the table, and bare numbers in the cells."""
    out = []
    for title, t in page.tables.items():
        if title in ignore or "unit" in t.header:
            continue
        for j, h in enumerate(t.header):
            if j == 0 or _UNIT_IN_HEADER.search(h):
                continue
            cells = [r[j] for r in t.rows if j < len(r)]
            bare = [c for c in cells if _NUMBER.match(c.replace(",", ""))]
            if any(not _INTEGER.match(c) for c in bare):
                out.append(f"{title} / {h}")
    return out


def _dominant_colour(png: bytes):
    """The most common colour of an image (BGR), ignoring near-white background; None if none."""
    import cv2

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.size, "an embedded image does not decode"
    px = img.reshape(-1, 3)
    px = px[px.min(axis=1) < 200]
    if len(px) < 100:
        return None
    q = (px // 16).astype(np.int32)
    keys, counts = np.unique(q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2], return_counts=True)
    k = keys[np.argmax(counts)]
    sel = px[(q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2]) == k]
    return sel.mean(axis=0)


def check_report(html_path, tmp, *, banner: str | None = None, tables: dict | None = None,
                 texts=(), min_images: int = 0, units: bool = True, ignore_units=(),
                 window=(1280, 5000), name: str | None = None) -> Page:
    """Render html_path in Chromium and assert what the module docstring lists; returns the Page.

    banner: the banner must start with it ("Verdict: agree"); tables: data-title -> columns that
    must be in its header; texts: strings that must appear in the page's text; min_images: at
    least this many embedded images; ignore_units: table titles the unit rule does not apply to.
    """
    import cv2

    html_path, tmp = Path(html_path), Path(tmp)
    name = name or html_path.parent.name
    source = html_path.read_text()
    refs = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', source)
    assert all(r.startswith("data:") for r in refs), f"external references: {[r for r in refs if not r.startswith('data:')]}"
    assert "<script" not in source.lower()
    # the screenshot and the DOM (--dump-dom, serialised after loading) of one chromium run
    console, img, dom = _render(html_path, tmp, name, window, dom=True)
    assert console == [], "console messages:\n" + "\n".join(console)
    # not blank: over the page's height (the window is taller than most pages), text and plots
    # make the pixels vary a lot and many differ from the background
    grey = img.mean(axis=2)
    ink = np.abs(grey - np.median(grey)) > 40
    rows = np.flatnonzero(ink.any(axis=1))
    assert rows.size, f"screenshot {tmp / name}.png is blank"
    grey, ink = grey[: rows[-1] + 1], ink[: rows[-1] + 1]
    assert grey.std() > 10, f"screenshot looks blank (pixel std {grey.std():.2f})"
    assert ink.mean() > 0.005, "too few non-background pixels"
    page = parse_page(dom)
    page.screenshot, page.screenshot_path, page.console = img, tmp / f"{name}.png", console
    assert len(page.images) >= min_images, f"{len(page.images)} images, expected >= {min_images}"
    for i, im in enumerate(page.images):
        head, _, data = im["src"].partition(",")
        assert head.startswith("data:image/") and head.endswith(";base64"), head
        if head.startswith("data:image/svg"):
            continue
        colour = _dominant_colour(base64.b64decode(data))
        if colour is not None:
            # pixels within 14 of the colour in every channel: |v - c| < 14 for an integer v is
            # floor(c - 14) + 1 <= v <= ceil(c + 14) - 1, inRange's inclusive bounds
            near = cv2.inRange(img, np.floor(colour - 14) + 1, np.ceil(colour + 14) - 1)
            assert cv2.countNonZero(near) > 200, f"image {i} ({im['alt']!r}) not visible in the screenshot {page.screenshot_path}"
    if banner is not None:
        assert page.banner and page.banner.startswith(banner), f"banner {page.banner!r}, expected {banner!r}..."
    for title, cols in (tables or {}).items():
        assert title in page.tables, f"no table {title!r}; tables: {list(page.tables)}"
        missing = [c for c in cols if c not in page.tables[title].header]
        assert not missing, f"table {title!r} lacks columns {missing}; header {page.tables[title].header}"
    for t in texts:
        assert t in page.text, f"{t!r} not in the page"
    if units:
        bad = columns_without_units(page, ignore_units)
        assert not bad, f"numeric columns without a unit: {bad}"
    return page

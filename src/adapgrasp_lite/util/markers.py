"""Which of our outputs a file is: the structured marker each format carries, parsed.

`outputs.Guard` replaces an existing file without `--force` only when it is one of ours of the
same kind as what is being written. That is decided by parsing the file, never by looking for
the tool's name anywhere in its bytes (a notes file that mentions `adapgrasp-lite predict` is
not one of our outputs):

- JSON: a JSON object whose key `written_by` holds the marker (`outputs.marker(command)`);
- notebook (`.ipynb`, nbformat 4): `metadata.adapgrasp_lite.written_by`, and its
  `sources_sha256` still equal to the SHA-256 of the cells' types and sources (a notebook
  someone edited after we wrote it is theirs now);
- PNG: a `tEXt` chunk "Comment" (ours, `fileio.with_comment`) or "Software" (matplotlib's);
- JPEG: a COM segment before the image data;
- PDF: the `/Creator` string of the trailer's `/Info` dictionary;
- SVG: the RDF `dc:creator/cc:Agent/dc:title` matplotlib writes.

`read(path)` -> `(kind, markers)`: the format found in the bytes ("json", "ipynb", "png",
"jpeg", "pdf", "svg" or None) and the set of marker strings found there.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import struct
from pathlib import Path

from adapgrasp_lite.util import fileio

SCAN_BYTES = 256 << 20   # a file larger than this is not one of our small outputs
NOTEBOOK_KEY = "adapgrasp_lite"   # the notebook metadata entry of our executed copies

KIND_OF_SUFFIX = {".json": "json", ".ipynb": "ipynb", ".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg",
                  ".pdf": "pdf", ".svg": "svg"}


def kind_of_name(path) -> str | None:
    """The format our writers give a file of this name (by its suffix), or None."""
    return KIND_OF_SUFFIX.get(Path(path).suffix.lower())


def sources_sha256(nb: dict) -> str:
    """SHA-256 of a notebook's cell types and sources (what a reader edits)."""
    cells = [[c.get("cell_type"), c.get("source")] for c in nb.get("cells", []) if isinstance(c, dict)]
    return hashlib.sha256(json.dumps(cells, sort_keys=True).encode()).hexdigest()


def mark_notebook(nb: dict, mark: str) -> dict:
    """`nb` (changed in place) with our marker and the digest of its sources in its metadata."""
    nb.setdefault("metadata", {})[NOTEBOOK_KEY] = {"written_by": mark, "sources_sha256": sources_sha256(nb)}
    return nb


def _json(data: bytes):
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None, set()
    if not isinstance(doc, dict):
        return "json", set()
    if "nbformat" in doc and "cells" in doc:
        meta = doc.get("metadata")
        ours = meta.get(NOTEBOOK_KEY) if isinstance(meta, dict) else None
        if (isinstance(ours, dict) and isinstance(ours.get("written_by"), str)
                and ours.get("sources_sha256") == sources_sha256(doc)):
            return "ipynb", {ours["written_by"]}
        return "ipynb", set()
    mark = doc.get("written_by")
    return "json", ({mark} if isinstance(mark, str) else set())


def _png(data: bytes) -> set:
    out, pos = set(), 8
    while pos + 8 <= len(data):
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if ctype == b"tEXt" and b"\0" in body:
            key, text = body.split(b"\0", 1)
            if key in (b"Comment", b"Software"):
                out.add(text.decode("latin-1"))
        if ctype == b"IEND":
            break
        pos += 12 + length
    return out


def _jpeg(data: bytes) -> set:
    out, pos = set(), 2
    while pos + 4 <= len(data) and data[pos] == 0xFF:
        code = data[pos + 1]
        if code == 0xFF:          # fill byte
            pos += 1
            continue
        if code in (0xD8, 0x01) or 0xD0 <= code <= 0xD7:   # markers without a length
            pos += 2
            continue
        if code in (0xDA, 0xD9):  # start of scan / end of image: no more header segments
            break
        length = struct.unpack(">H", data[pos + 2:pos + 4])[0]
        if code == 0xFE:
            out.add(data[pos + 4:pos + 2 + length].decode("latin-1"))
        pos += 2 + length
    return out


_PDF_ESCAPES = {b"n": b"\n", b"r": b"\r", b"t": b"\t", b"b": b"\b", b"f": b"\f", b"(": b"(", b")": b")",
                b"\\": b"\\"}


def _pdf_string(data: bytes, start: int):
    """(the literal string `( ... )` starting at `data[start]`, unescaped, the index after it)
    (PDF 7.3.4.2), or (None, start) when there is none."""
    if data[start:start + 1] != b"(":
        return None, start
    out, depth, i = bytearray(), 1, start + 1
    while i < len(data):
        c = data[i:i + 1]
        if c == b"\\":
            m = re.match(rb"[0-7]{1,3}", data[i + 1:i + 4])
            if m:
                out.append(int(m.group(), 8) & 0xFF)
                i += 1 + len(m.group())
            else:
                out += _PDF_ESCAPES.get(data[i + 1:i + 2], b"")
                i += 2
            continue
        depth += (c == b"(") - (c == b")")
        if depth == 0:
            return bytes(out), i + 1
        out += c
        i += 1
    return None, start


def _pdf(data: bytes) -> set:
    """The /Creator of the Info dictionary the last trailer names (classic cross-reference
    tables, as matplotlib writes; a PDF without them has no marker we read)."""
    trailers = list(re.finditer(rb"trailer\s*<<(.*?)>>", data, re.DOTALL))
    ref = re.search(rb"/Info\s+(\d+)\s+(\d+)\s+R", trailers[-1].group(1)) if trailers else None
    if ref is None:
        return set()
    obj = re.search(rb"(?<![0-9])" + ref.group(1) + rb"\s+" + ref.group(2) + rb"\s+obj\s*<<", data)
    i = obj.end() if obj else len(data)
    while i < len(data) and data[i:i + 2] != b">>":   # the dictionary's top level, strings skipped whole
        m = re.compile(rb"/Creator\s*").match(data, i)
        if m:
            text, _ = _pdf_string(data, m.end())
            return {text.decode("latin-1")} if text is not None else set()
        text, end = _pdf_string(data, i)
        i = end if text is not None else i + 1
    return set()


def _svg(data: bytes) -> set:
    import xml.etree.ElementTree as ET

    ns = {"dc": "http://purl.org/dc/elements/1.1/", "cc": "http://creativecommons.org/ns#"}
    try:
        root = ET.fromstring(data)
    except ET.ParseError:
        return set()
    if not root.tag.endswith("svg"):
        return set()
    return {t.text for t in root.findall(".//dc:creator/cc:Agent/dc:title", ns) if t.text}


def sniff(data: bytes) -> str | None:
    """The format of encoded bytes: "png", "jpeg", "pdf", "svg", "json" (or "ipynb", decided by
    `read`), or None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    if data[:2] == b"\xff\xd8":
        return "jpeg"
    if data[:5] == b"%PDF-":
        return "pdf"
    head = data[:512].lstrip()
    if head[:1] in (b"{", b"["):
        return "json"
    if head[:5] == b"<?xml" or head[:4] == b"<svg":
        return "svg"
    return None


def read(path) -> tuple[str | None, set]:
    """(format, markers) of the regular file `path`; (None, set()) for anything we cannot read
    or parse, a file larger than SCAN_BYTES, or not a regular file."""
    try:
        if not fileio.is_regular(path) or os.stat(path).st_size > SCAN_BYTES:
            return None, set()
        data = fileio.read_bytes(path)
    except OSError:
        return None, set()
    kind = sniff(data)
    if kind == "json":
        return _json(data)
    parse = {"png": _png, "jpeg": _jpeg, "pdf": _pdf, "svg": _svg}.get(kind)
    try:
        return kind, (parse(data) if parse else set())
    except (struct.error, ValueError, IndexError):
        return kind, set()

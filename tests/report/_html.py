"""Reading a written report without a browser: its figures, its page data, its tables."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path


def figures(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    m = re.search(r"const PHALANX_FIGURES = (\{.*?\});\nconst PHALANX_CONFIG", text, re.S)
    assert m, "no figures in the page"
    return json.loads(m.group(1))


def data(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="phalanx-data">(.*?)</script>', text, re.S)
    assert m, "no page data"
    return json.loads(m.group(1))


def per_panel(fig: dict) -> dict[str, int]:
    counts: dict[str, int] = {}
    for tr in fig["data"]:
        key = tr["meta"]["panel"]
        counts[key] = counts.get(key, 0) + 1
    return counts


class Tags(HTMLParser):
    """Every tag with its attributes, and the table cells with a data-value."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.cells: list[dict] = []
        self._table: list[str | None] = []
        self._row: dict | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table":
            self._table.append(a.get("id"))
        elif tag == "tr":
            self._row = {}
        elif tag == "td" and self._row is not None:
            col = a.get("data-col")
            if col is not None:
                self._row[col] = a.get("data-value", None)
                if col == "robot" or col == "controller":
                    self._pending = col

    def handle_data(self, text):
        if getattr(self, "_pending", None) and self._row is not None:
            self._row[self._pending] = text
            self._pending = None

    def handle_endtag(self, tag):
        if tag == "table" and self._table:
            self._table.pop()
        elif tag == "tr" and self._row:
            self.cells.append({"table": self._table[-1] if self._table else None, **self._row})
            self._row = None


def parse(page: Path) -> Tags:
    p = Tags()
    p.feed(page.read_text(encoding="utf-8"))
    return p

"""The report page: sections of text, key-value tables, figures and tables, rendered by the
jinja2 template ``templates/report.html.j2`` (autoescaped). Tables longer than
:data:`PAGE_ROWS` rows are paged in the browser and printed whole (the rows of the other
pages are hidden by a class that ``@media print`` shows); the page never holds more than
:data:`MAX_ROWS` rows of one table (the CSV next to it holds all)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TEMPLATES = Path(__file__).resolve().parent / "templates"
PAGE_ROWS = 15
MAX_ROWS = 600


def cell_text(value) -> tuple[str, bool]:
    """(text, numeric) of one table cell: 4 significant digits, '-' for NaN."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value)), False
    if isinstance(value, (int, np.integer)):
        return str(int(value)), True
    if isinstance(value, (float, np.floating)):
        if math.isnan(value):
            return "-", True
        return f"{float(value):.4g}", True
    return str(value), False


@dataclass
class Section:
    id: str
    title: str
    blocks: list = field(default_factory=list)
    labels: dict = field(default_factory=dict)     # column name -> header in words

    def text(self, text: str) -> None:
        self.blocks.append({"kind": "text", "text": text})

    def note(self, text: str) -> None:
        self.blocks.append({"kind": "note", "text": text})

    def kv(self, rows: list) -> None:
        self.blocks.append({"kind": "kv", "rows": [(str(k), str(v)) for k, v in rows]})

    def file(self, filename: str, caption: str) -> None:
        self.blocks.append({"kind": "file", "file": filename, "caption": caption})

    def figure(self, record: dict) -> None:
        """A figure: its title (drawn in the PNG) as the image's alt text, its caption (how to
        read it) under it."""
        self.blocks.append({"kind": "figure", "file": record["file"], "title": record["title"],
                            "caption": record["caption"]})

    def table(self, frame, csv: str | None = None, caption: str = "") -> None:
        total = len(frame)
        shown = frame.head(MAX_ROWS)
        rows = [[cell_text(v) for v in row] for row in shown.itertuples(index=False)]
        self.blocks.append({"kind": "table", "id": f"{self.id}-t{len(self.blocks)}",
                            "columns": [self.labels.get(c, str(c).replace("_", " "))
                                        for c in frame.columns],
                            "rows": rows, "paged": total > PAGE_ROWS, "csv": csv,
                            "caption": caption, "truncated": total > MAX_ROWS,
                            "total": total})


class Page:
    def __init__(self, outdir: Path):
        self.outdir = Path(outdir)
        self.sections = []
        self.files = []
        self.labels = {}

    def section(self, id_: str, title: str) -> Section:
        section = Section(id_, title, labels=self.labels)
        self.sections.append(section)
        return section

    def csv(self, frame, filename: str) -> str:
        frame.to_csv(self.outdir / filename, index=False)
        self.files.append(filename)
        return filename

    def render(self, title: str) -> Path:
        import jinja2
        env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES),
                                 autoescape=jinja2.select_autoescape(["html", "j2"]),
                                 trim_blocks=True, lstrip_blocks=True)
        page = env.get_template("report.html.j2").render(
            title=title, sections=self.sections, page_rows=PAGE_ROWS)
        path = self.outdir / "index.html"
        path.write_text(page, encoding="utf-8")
        return path

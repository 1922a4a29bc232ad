"""A self-contained HTML report: every figure is embedded, nothing is loaded from the web.

A report is a list of :class:`Section`; each holds paragraphs, tables and matplotlib
figures in the order they were added. ``write_report`` turns them into one HTML file.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on the machines that build reports
import matplotlib.pyplot as plt  # noqa: E402

from pipeline.io import atomic_write  # noqa: E402

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
h1 { border-bottom: 2px solid #444; } h2 { margin-top: 2em; border-bottom: 1px solid #aaa; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.7em; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figcaption { font-size: 0.9em; color: #555; }
.note { color: #555; font-size: 0.9em; }
"""


@dataclass
class Section:
    """One titled part of the report; ``items`` are rendered in order."""

    title: str
    items: list[str] = field(default_factory=list)

    def text(self, paragraph: str, note: bool = False) -> Section:
        cls = ' class="note"' if note else ""
        self.items.append(f"<p{cls}>{html.escape(paragraph)}</p>")
        return self

    def table(self, header: list[str], rows: list[list], caption: str = "") -> Section:
        head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows
        )
        cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
        self.items.append(f"<table>{cap}<tr>{head}</tr>{body}</table>")
        return self

    def figure(self, fig, caption: str) -> Section:
        """Embed a matplotlib figure as a PNG and close it."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        self.items.append(
            f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
        return self


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return str(v)


def render(title: str, sections: list[Section]) -> str:
    """The whole report as one HTML document."""
    toc = "".join(
        f'<li><a href="#s{i}">{html.escape(s.title)}</a></li>' for i, s in enumerate(sections)
    )
    body = "".join(
        f'<h2 id="s{i}">{html.escape(s.title)}</h2>' + "".join(s.items)
        for i, s in enumerate(sections)
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1><ul>{toc}</ul>"
        f"{body}</body></html>\n"
    )


def write_report(path: Path, title: str, sections: list[Section]) -> None:
    """Write the report atomically."""
    text = render(title, sections)
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))

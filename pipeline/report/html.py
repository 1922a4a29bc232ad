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

#: The widest a figure's PNG may be, in pixels: a figure is drawn at :data:`DPI` and, where it
#: comes out wider, drawn again at a lower resolution. The page shows it no wider than its text
#: column either way (``img { max-width: 100% }``).
MAX_FIGURE_PX = 1200
DPI = 110

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em;
       color: #222; }
h1 { border-bottom: 2px solid #444; margin-bottom: 0.2em; }
h2 { margin-top: 2em; border-bottom: 1px solid #aaa; }
.provenance { font-size: 0.85em; color: #444; background: #f4f4f4; padding: 0.4em 0.7em;
              border-left: 3px solid #888; overflow-wrap: anywhere; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.7em; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
.table { max-width: 100%; overflow-x: auto; }
figure { margin: 1em 0; } figcaption { font-size: 0.9em; color: #555; }
img { max-width: 100%; height: auto; display: block; }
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
        self.items.append(f'<div class="table"><table>{cap}<tr>{head}</tr>{body}</table></div>')
        return self

    def figure(self, fig, caption: str, photo: bool = False) -> Section:
        """Embed a matplotlib figure (at most :data:`MAX_FIGURE_PX` wide) and close it: a PNG,
        or with ``photo`` (a camera picture, where PNG is five times larger) a JPEG."""
        mime, image = ("image/jpeg", figure_jpeg(fig)) if photo else ("image/png", figure_png(fig))
        data = base64.b64encode(image).decode("ascii")
        self.items.append(
            f'<figure><img alt="{html.escape(caption)}" src="data:{mime};base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
        return self


def png_size(png: bytes) -> tuple[int, int]:
    """(width, height) in pixels of the PNG ``png`` (from its IHDR chunk)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def figure_png(fig, max_px: int = MAX_FIGURE_PX, dpi: float = DPI) -> bytes:
    """``fig`` as PNG bytes at ``dpi``, or at the lower resolution that makes it ``max_px``
    wide where it would be wider; closes the figure."""
    return _figure_bytes(fig, max_px, dpi, jpeg=False)


def figure_jpeg(fig, max_px: int = MAX_FIGURE_PX, dpi: float = DPI, quality: int = 88) -> bytes:
    """:func:`figure_png`'s picture as a JPEG of ``quality``."""
    return _figure_bytes(fig, max_px, dpi, jpeg=True, quality=quality)


def _figure_bytes(fig, max_px: int, dpi: float, jpeg: bool, quality: int = 88) -> bytes:
    try:
        for _ in range(3):  # bbox_inches="tight" may shift the width a little: converge
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
            width = png_size(buf.getvalue())[0]
            if width <= max_px:
                break
            dpi *= (max_px - 0.5) / width
        if jpeg:
            buf = io.BytesIO()
            fig.savefig(buf, format="jpeg", dpi=dpi, bbox_inches="tight",
                        pil_kwargs={"quality": quality})  # fmt: skip
        return buf.getvalue()
    finally:
        plt.close(fig)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return str(v)


def render(title: str, sections: list[Section], provenance: str = "") -> str:
    """The whole report as one HTML document; ``provenance`` (where it came from) is the line
    under the title. Each section is a ``<section>`` holding its heading and items."""
    toc = "".join(
        f'<li><a href="#s{i}">{html.escape(s.title)}</a></li>' for i, s in enumerate(sections)
    )
    body = "".join(
        f'<section id="s{i}"><h2>{html.escape(s.title)}</h2>' + "".join(s.items) + "</section>"
        for i, s in enumerate(sections)
    )
    prov = f'<p class="provenance">{html.escape(provenance)}</p>' if provenance else ""
    return (
        f"<!doctype html><html><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{prov}<ul>{toc}</ul>{body}</body></html>\n"
    )


def write_report(path: Path, title: str, sections: list[Section], provenance: str = "") -> None:
    """Write the report atomically."""
    text = render(title, sections, provenance)
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))

"""The offline HTML template of ``dvc plots show`` / ``dvc plots diff`` (issue 21).

DVC's default page loads vega, vega-lite and vega-embed from a CDN, so it is blank without a
network. :data:`TEMPLATE` (``.dvc/plots/offline.html``, set as ``plots.html_template`` in
``.dvc/config``) carries the three libraries' minified builds inline instead, copied from
their npm packages by this module::

    npm install --prefix /tmp/vega vega@5 vega-lite@5 vega-embed@6
    python -m pipeline.report.offline_plots /tmp/vega/node_modules

The major versions are the ones DVC's own page loads (vega 5, vega-lite 5, vega-embed 6): DVC
writes vega-lite v5 specs. The template has DVC's ``{plot_divs}`` placeholder and no
``{scripts}`` one, so DVC adds no CDN ``<script src>``.

The same command writes :data:`LOG_TEMPLATES`, DVC's ``linear`` and ``scatter`` plot templates
with a logarithmic y axis (``template: linear_logy`` in ``dvc.yaml``; DVC finds them in
``.dvc/plots/``): loss curves and tuning objectives span orders of magnitude.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TEMPLATE = Path(".dvc/plots/offline.html")
#: Template name -> the DVC template it is derived from (y axis made logarithmic).
LOG_TEMPLATES = {"linear_logy": "linear", "scatter_logy": "scatter"}
#: npm package -> the minified browser build inside it (UMD: defines window.vega etc.).
PACKAGES = {
    "vega": "build/vega.min.js",
    "vega-lite": "build/vega-lite.min.js",
    "vega-embed": "build/vega-embed.min.js",
}
#: The placeholders DVC's HTML writer fills (dvc_render.html.HTML).
PLACEHOLDERS = ("{plot_divs}", "{scripts}", "{refresh_tag}")

PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
{{refresh_tag}}
<title>DVC plots (pinball-lab, offline)</title>
<!--
  dvc plots show / diff template for pinball-lab, made by
  `python -m pipeline.report.offline_plots NODE_MODULES` (see .dvc/plots/README.md).
  Inlined, unmodified, from their npm packages:
{packages}
  Each is Copyright (c) 2015, University of Washington Interactive Data Lab, under the
  BSD 3-Clause licence (below). The builds bundle small dependencies of their own, under
  ISC (d3-*), MIT (fast-json-patch, json-stringify-pretty-compact), 0BSD (tslib) and the
  Unlicense (robust-predicates).

{licence}
-->
{scripts}
<style>
  body {{ font-family: sans-serif; margin: 16px; }}
  body > div {{ display: inline-block; vertical-align: top; margin: 0 24px 24px 0; }}
  table {{ border-spacing: 15px; }}
</style>
</head>
<body>
{{plot_divs}}
</body>
</html>
"""


def package_info(node_modules: Path, name: str) -> dict:
    """Name, version, licence and minified build of npm package ``name``."""
    meta = json.loads((node_modules / name / "package.json").read_text())
    build = node_modules / name / PACKAGES[name]
    return {"name": name, "version": meta["version"], "license": meta.get("license"),
            "build": build}  # fmt: skip


def build(node_modules: Path) -> str:
    """The template's text, from the packages installed under ``node_modules``."""
    infos = [package_info(node_modules, n) for n in PACKAGES]
    scripts = []
    for info in infos:
        js = info["build"].read_text(encoding="utf-8")
        for bad in ("</script", "<!--", *PLACEHOLDERS):
            if bad in js:  # would end the element early, or be filled in by DVC
                raise ValueError(f"{info['build']} contains {bad!r}: cannot inline it as is")
        scripts.append(f"<script>/* {info['name']} {info['version']} */\n{js}\n</script>")
    licence = (node_modules / "vega-lite" / "LICENSE").read_text(encoding="utf-8").strip()
    lines = [
        f"    {i['name']} {i['version']} ({i['license']}), {PACKAGES[i['name']]}" for i in infos
    ]
    return PAGE.format(
        packages="\n".join(lines),
        licence="\n".join(f"  {line}".rstrip() for line in licence.replace("--", "-").splitlines()),
        scripts="\n".join(scripts),
    )


def log_y_template(base: str) -> dict:
    """DVC's vega-lite template ``base`` (``linear``, ``scatter``) with every y encoding of the
    plotted field on a logarithmic scale."""
    import copy

    from dvc_render.vega_templates import TEMPLATES

    content = copy.deepcopy(next(t for t in TEMPLATES if t.DEFAULT_NAME == base).DEFAULT_CONTENT)

    def walk(node):
        if isinstance(node, dict):
            y = node.get("y")
            if isinstance(y, dict) and y.get("field") == "<DVC_METRIC_Y>":
                y["scale"] = {"type": "log"}
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(content)
    return content


def write_log_templates(folder: Path) -> list[Path]:
    """Write :data:`LOG_TEMPLATES` as ``<name>.json`` under ``folder``."""
    out = []
    for name, base in LOG_TEMPLATES.items():
        path = folder / f"{name}.json"
        path.write_text(json.dumps(log_y_template(base), indent=2) + "\n", encoding="utf-8")
        out.append(path)
    return out


def versions(text: str) -> dict[str, str]:
    """The package versions a template says it inlines (its ``/* name version */`` lines)."""
    out = {}
    for name in PACKAGES:
        marker = f"<script>/* {name} "
        at = text.find(marker)
        if at >= 0:
            out[name] = text[at + len(marker) :].split(" ", 1)[0]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m pipeline.report.offline_plots", description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "node_modules", type=Path, help="where npm installed vega, vega-lite, vega-embed"
    )
    ap.add_argument("--out", type=Path, default=ROOT / TEMPLATE, help="default: %(default)s")
    args = ap.parse_args(argv)
    try:
        text = build(args.node_modules)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"{args.out}: {len(text.encode()) / 1e6:.2f} MB, {versions(text)}")
    for path in write_log_templates(args.out.parent):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

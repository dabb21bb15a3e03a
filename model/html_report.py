"""The skeleton of robocal's HTML reports: one self-contained page, figures embedded.

A report is a view: the writers of each report kind (``identify.html_report``,
``doe.design_html``, ``doe.evaluate_html``) read the result objects and the
JSON documents the commands write, and put their numbers on the page; this
module only lays the page out. The page fetches nothing: no script, no font,
no style sheet, no image from anywhere; every figure is an ``<img>`` whose
``src`` is a ``data:`` URI of an SVG drawn by matplotlib (Agg backend, fonts
as paths). It reads on a laptop screen and prints to PDF from a browser
(``@media print``: no page break inside a figure or a table row).

Every number taken from a JSON report sits in an element with a
``data-key`` attribute naming its place in that document (``rho0``,
``parameters.3.deviation``, ``residuals.after.distance.rms``), so that a reader
(or a test) can check the page against the file.
"""

import base64
import html
import io
import math

__all__ = ["pyplot", "figure", "number", "table", "section", "page", "escape", "other_values"]

escape = html.escape

_CSS = """
:root { color-scheme: light; }
body { font-family: "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; font-size: 15px; line-height: 1.4;
       color: #1a1a1a; background: #fff; margin: 0 auto; padding: 1.2em 2em 3em; max-width: 1150px; }
h1 { font-size: 1.6em; margin: 0.2em 0 0.3em; }
h2 { font-size: 1.2em; margin: 1.6em 0 0.5em; border-bottom: 1px solid #bbb; padding-bottom: 0.15em; }
p.subtitle { color: #555; margin: 0 0 0.8em; }
p.verdict { font-size: 1.1em; font-weight: bold; padding: 0.6em 0.9em; border-radius: 4px;
            border-left: 6px solid; margin: 0.8em 0 1.2em; }
p.verdict.ok { background: #e8f5e9; border-color: #2e7d32; }
p.verdict.warn { background: #fff4e5; border-color: #e65100; }
p.verdict.bad { background: #fdecea; border-color: #b71c1c; }
table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.55em; }
th { background: #f2f2f2; text-align: left; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap;
         font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; }
tr.flag td { background: #fdecea; }
figure { margin: 0.6em 0 1.4em; }
figure img { max-width: 100%; height: auto; display: block; }
figcaption { color: #444; font-size: 0.9em; margin-top: 0.3em; max-width: 60em; }
pre { background: #f7f7f7; border: 1px solid #ddd; padding: 0.6em; white-space: pre-wrap; font-size: 0.82em; }
ul.warnings li { color: #8a3b00; }
dl.provenance { display: grid; grid-template-columns: max-content auto; gap: 0.15em 1em; font-size: 0.9em; }
dl.provenance dt { font-weight: 600; }
dl.provenance dd { margin: 0; font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; word-break: break-all; }
@media print {
  body { max-width: none; padding: 0; font-size: 11pt; }
  h2 { break-after: avoid; }
  figure, tr, p.verdict { break-inside: avoid; }
}
@page { margin: 15mm; }
"""


def pyplot():
    """matplotlib.pyplot with the non-interactive Agg backend (imported here, on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams["svg.fonttype"] = "path"      # text as outlines: no font needed to view the page
    plt.rcParams["svg.hashsalt"] = "robocal"   # the same figure gives the same bytes
    return plt


def figure(fig, caption, alt):
    """An HTML ``<figure>`` holding matplotlib figure ``fig`` as an embedded SVG; closes ``fig``."""
    plt = pyplot()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="svg", bbox_inches="tight", metadata={"Date": None})
    plt.close(fig)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return (f'<figure><img src="data:image/svg+xml;base64,{data}" alt="{escape(alt)}">'
            f"<figcaption>{caption}</figcaption></figure>")


def number(value, fmt, key=None, tag="td"):
    """A table cell (or ``tag``) showing ``value`` with format ``fmt``; ``key`` is its JSON path.

    ``None`` and non-finite values show as a dash.
    """
    attrs = ' class="num"'
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        text = "–"
    else:
        text = format(value, fmt)
        if key is not None:
            attrs += f' data-key="{escape(str(key))}"'
    return f"<{tag}{attrs}>{escape(text)}</{tag}>"


def table(header, rows, flagged=()):
    """An HTML table: ``header`` strings, ``rows`` of cell HTML (a ``<td>`` string, or text to escape).

    Rows whose index is in ``flagged`` are highlighted (outliers, parameters at a bound).
    """
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    body = []
    for i, row in enumerate(rows):
        cells = "".join(c if isinstance(c, str) and c.startswith("<td") else f"<td>{escape(str(c))}</td>"
                        for c in row)
        cls = ' class="flag"' if i in flagged else ""
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def other_values(document, shown, skip=("schema_version",)):
    """Rows for the document's top-level scalars not yet on the page (keys a later version adds).

    Numbers are keyed cells; strings and booleans are text; lists of numbers are joined.
    """
    rows = []
    for key, value in document.items():
        if key in shown or key in skip:
            continue
        if isinstance(value, bool) or isinstance(value, str):
            rows.append([key, str(value)])
        elif isinstance(value, (int, float)):
            rows.append([key, number(value, "d" if isinstance(value, int) else ".6g", key)])
        elif isinstance(value, list) and all(isinstance(v, str) for v in value):
            rows.append([key, ", ".join(value) or "none"])
        elif isinstance(value, list) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                         for v in value):
            rows.append([key, ", ".join(format(v, ".6g") for v in value)])
    return rows


def section(title, *parts):
    """A titled section of the page from HTML fragments."""
    return f"<section><h2>{escape(title)}</h2>{''.join(parts)}</section>"


def _provenance(prov):
    rows = [("robocal", prov["robocal"]), ("command", prov["command"]), ("date", prov["date"]),
            ("Python", prov["python"])]
    rows += [(name, version) for name, version in prov["packages"].items()]
    items = "".join(f"<dt>{escape(k)}</dt><dd>{escape(str(v))}</dd>" for k, v in rows)
    inputs = table(["input", "file", "bytes", "SHA-256"],
                   [[f["role"], f["path"], str(f["bytes"]), f["sha256"]] for f in prov["inputs"]])
    return section("Provenance", f'<dl class="provenance">{items}</dl>', inputs)


def page(title, subtitle, verdict, sections, provenance):
    """The whole HTML document.

    Parameters
    ----------
    title, subtitle : str
    verdict : (str, str)
        Level (``"ok"``, ``"warn"`` or ``"bad"``) and the verdict sentence.
    sections : list of str
        HTML of the sections, in order.
    provenance : dict
        :func:`model.provenance.provenance`.
    """
    level, text = verdict
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>"
            f"<h1>{escape(title)}</h1><p class=\"subtitle\">{escape(subtitle)}</p>"
            f"<p class=\"verdict {level}\" id=\"verdict\">{escape(text)}</p>"
            + "".join(sections) + _provenance(provenance) + "</body></html>\n")

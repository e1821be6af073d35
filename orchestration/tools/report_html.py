"""``report.html``: the reproduction report as one self-contained page a reader opens anywhere.

:func:`write_html` renders the ``report.md`` of an output folder with Python-Markdown (tables,
heading anchors, a table of contents), embeds every figure it links as a base64 ``data:`` URI
(so the page needs no file beside it and no network), makes every table sortable by a click on
its header (a few lines of inline JavaScript, no library) and links each table from the
contents.  The page is written under a temporary name and renamed when complete.
"""
from __future__ import annotations

import base64
import html
import re
from pathlib import Path
from typing import Union

import markdown

from orchestration.util.output import atomic_write_text

__all__ = ["render_html", "write_html"]

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 78em;
       margin: 1.5em auto; padding: 0 1em; line-height: 1.45; color: #1b1b1b; }
h1 { border-bottom: 2px solid #444; } h2 { border-bottom: 1px solid #bbb; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #eee; cursor: pointer; user-select: none; }
th.sorted-asc::after { content: " \\25B2"; } th.sorted-desc::after { content: " \\25BC"; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; border: 1px solid #ddd; }
code { background: #f3f3f3; padding: 0 0.2em; }
nav.toc { background: #f7f7f7; border: 1px solid #ddd; padding: 0.5em 1em; }
"""

# Sort a table by the clicked column: numbers numerically (the first number in the cell),
# text alphabetically; a second click reverses.  Written here because the page must work
# offline with no library.
_SCRIPT = """
document.querySelectorAll("table").forEach(function (table) {
  var head = table.tHead; if (!head) return;
  Array.prototype.forEach.call(head.rows[0].cells, function (th, col) {
    th.title = "click to sort";
    th.addEventListener("click", function () {
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var asc = !th.classList.contains("sorted-asc");
      Array.prototype.forEach.call(head.rows[0].cells, function (c) {
        c.classList.remove("sorted-asc", "sorted-desc"); });
      th.classList.add(asc ? "sorted-asc" : "sorted-desc");
      function key(row) {
        var text = row.cells[col] ? row.cells[col].textContent.trim() : "";
        var m = text.match(/^[-+]?\\d*\\.?\\d+(e[-+]?\\d+)?/i);
        return m ? [0, parseFloat(m[0]), text] : [1, 0, text.toLowerCase()];
      }
      rows.sort(function (a, b) {
        var ka = key(a), kb = key(b), r = ka[0] - kb[0] || ka[1] - kb[1] ||
          (ka[2] < kb[2] ? -1 : ka[2] > kb[2] ? 1 : 0);
        return asc ? r : -r;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
});
"""

_IMG = re.compile(r'<img([^>]*?)src="([^"]+)"')


def _embed_images(body: str, folder: Path) -> str:
    """Every ``<img src="file">`` of a local PNG/SVG/JPEG becomes a ``data:`` URI; a missing
    file is named in the page instead of leaving a broken link."""
    types = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg",
             ".jpeg": "image/jpeg"}

    def repl(m: re.Match) -> str:
        src = html.unescape(m.group(2))
        if src.startswith("data:"):
            return m.group(0)
        path = folder / src
        mime = types.get(path.suffix.lower())
        if mime is None or not path.is_file():
            return f'<img{m.group(1)}alt="missing figure {html.escape(src)}" src="data:,"'
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return f'<img{m.group(1)}src="data:{mime};base64,{data}"'

    return _IMG.sub(repl, body)


def _table_links(body: str) -> str:
    """Give every table an id and list the tables after the contents."""
    count = [0]

    def repl(_m: re.Match) -> str:
        count[0] += 1
        return f'<table id="table-{count[0]}">'

    body = re.sub(r"<table>", repl, body)
    return body


def render_html(text: str, folder: Union[str, Path], title: str = "pza-cosim report") -> str:
    """The whole page for the Markdown ``text`` whose figures are in ``folder``."""
    folder = Path(folder)
    md = markdown.Markdown(extensions=["tables", "toc", "sane_lists"],
                           extension_configs={"toc": {"toc_depth": "2"}})
    body = md.convert(text)
    body = _table_links(_embed_images(body, folder))
    # the tables under each section heading, for the contents
    tables = []
    section = ""
    for m in re.finditer(r'<h2 id="([^"]+)">(.*?)</h2>|<table id="(table-\d+)">', body):
        if m.group(1):
            section = re.sub(r"<[^>]+>", "", m.group(2))
        else:
            tables.append((m.group(3), section))
    links = "".join(f'<li><a href="#{tid}">table {i + 1}: {html.escape(html.unescape(sec))}</a>'
                    f"</li>" for i, (tid, sec) in enumerate(tables))
    toc = (f'<nav class="toc"><strong>Contents</strong>{md.toc}'
           f"<strong>Tables</strong> (click a column header to sort)<ul>{links}</ul></nav>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            f"{toc}\n{body}\n<script>{_SCRIPT}</script>\n</body>\n</html>\n")


def write_html(out_dir: Union[str, Path], source: str = "report.md",
               target: str = "report.html") -> Path:
    """``out_dir/report.html`` from ``out_dir/report.md`` (atomically: temporary name, then
    renamed)."""
    out_dir = Path(out_dir)
    src = out_dir / source
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no report to render (run `pza-cosim reproduce` first)")
    page = render_html(src.read_text(encoding="utf-8"), out_dir)
    path = out_dir / target
    return atomic_write_text(path, page)

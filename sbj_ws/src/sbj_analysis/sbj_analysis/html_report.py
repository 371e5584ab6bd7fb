"""report.html: the report as one self-contained page (figures as data: URIs, CSS inline).

The page renders the document report.py builds from the report dict (the same blocks as
report.md), the figures the analysis wrote, and a table of every impact. It references nothing
outside itself: no script, no font, no stylesheet, no image by URL; its Content-Security-Policy
forbids loading anything but data: images and media, so it reads the same offline. Every string
is HTML-escaped (topic names and paths come from the bag).
"""

from __future__ import annotations

import base64
from collections.abc import Mapping, Sequence
import html
import math
from pathlib import Path
import re
from typing import Any

from sbj_analysis.document import (
    Block,
    BulletList,
    Code,
    Heading,
    Paragraph,
    Strong,
    Table,
    Text,
    plain,
    spans,
)
from sbj_analysis.errors import AnalysisError
from sbj_analysis.report import clean, report_document, write_atomic

HTML_NAME = 'report.html'

#: How each figure type is embedded: (MIME type, element). Browsers show all of these offline.
MEDIA_TYPES: dict[str, tuple[str, str]] = {
    '.png': ('image/png', 'img'),
    '.gif': ('image/gif', 'img'),
    '.jpg': ('image/jpeg', 'img'),
    '.jpeg': ('image/jpeg', 'img'),
    '.webp': ('image/webp', 'img'),
    '.svg': ('image/svg+xml', 'img'),
    '.mp4': ('video/mp4', 'video'),
    '.webm': ('video/webm', 'video'),
}

#: Captions of the figures analyze writes, by the start of their file name.
CAPTIONS: tuple[tuple[str, str], ...] = (
    ('fig4_nominal_vs_measured', "Fig. 4: phi, phi', z_p, z_p' over one swing, measured against "
                                 'the nominal trajectory'),
    ('fig5_paddle_trajectories', 'Fig. 5: received paddle trajectories relative to their impact, '
                                 'over the nominal z_p'),
    ('fig6_push_response', "Fig. 6: phi and phi' around a push, measured against the nominal"),
    ('deviation_histograms', "Deviations at the nominal impacts (Δφ, Δφ') per amplitude, with "
                             'the interval (23)'),
    ('amplitude_sweep', 'Active and target amplitude and the measured peaks over time'),
    ('animation', 'Pendulum, paddle and ball (animation)'),
)

# The page loads nothing but its own data: images and media; inline style only.
_CSP = ("default-src 'none'; img-src data:; media-src data:; style-src 'unsafe-inline'; "
        "base-uri 'none'; form-action 'none'")

_STYLE = """
body { font-family: system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif; margin: 0;
       color: #1d1d1f; background: #fafafa; line-height: 1.45; }
main { max-width: 72rem; margin: 0 auto; padding: 1rem 1.5rem 3rem; }
h1 { font-size: 1.6rem; border-bottom: 2px solid #3465a4; padding-bottom: .3rem; }
h2 { font-size: 1.25rem; margin-top: 2rem; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05rem; }
nav ul { display: flex; flex-wrap: wrap; gap: .3rem 1.2rem; padding: 0; list-style: none; }
code { font-family: ui-monospace, 'DejaVu Sans Mono', monospace; font-size: .9em;
       background: #eef; padding: 0 .2em; border-radius: 3px; word-break: break-all; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: .6rem 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ccc; padding: .2rem .5rem; text-align: left; }
th { background: #e8edf5; }
tbody tr:nth-child(even) { background: #f2f2f2; }
ul#missing li { color: #a40000; }
tr.outside td { color: #a40000; }
figure { margin: 1.2rem 0; background: #fff; border: 1px solid #ddd; padding: .6rem;
         display: inline-block; max-width: 100%; box-sizing: border-box; }
figure img, figure video { max-width: 100%; height: auto; display: block; }
figcaption { font-size: .9rem; color: #444; margin-top: .3rem; }
footer { margin-top: 2rem; font-size: .85rem; color: #666; }
"""


def _text(text: Text) -> str:
    out = []
    for span in spans(text):
        if isinstance(span, Code):
            out.append(f'<code>{html.escape(span.text)}</code>')
        elif isinstance(span, Strong):
            out.append(f'<strong>{html.escape(span.text)}</strong>')
        else:
            out.append(html.escape(span))
    return ''.join(out)


def anchor(text: Text) -> str:
    """Return the id of a heading: its words in lower case joined by hyphens."""
    return re.sub(r'[^a-z0-9]+', '-', plain(text).lower()).strip('-') or 'section'


def _id(name: str) -> str:
    return f' id="{html.escape(name)}"' if name else ''


def _table(table: Table, row_classes: Sequence[str] = ()) -> str:
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in table.header)
    rows = []
    for n, row in enumerate(table.rows):
        cls = row_classes[n] if n < len(row_classes) and row_classes[n] else ''
        attr = f' class="{html.escape(cls)}"' if cls else ''
        rows.append(f'<tr{attr}>' + ''.join(f'<td>{_text(c)}</td>' for c in row) + '</tr>')
    return (f'<div class="scroll"><table{_id(table.name)}><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table></div>')


def caption(name: str) -> str:
    """Return the caption of a figure file the analysis writes (its name if unknown)."""
    for prefix, text in CAPTIONS:
        if name.startswith(prefix):
            return text
    return name


def data_uri(name: str, data: bytes) -> tuple[str, str]:
    """Return the data: URI of a figure file and the element that shows it (img or video)."""
    suffix = Path(name).suffix.lower()
    if suffix not in MEDIA_TYPES:
        raise AnalysisError(f'report.html: cannot embed {name!r}: not one of the figure types '
                            f'{", ".join(sorted(MEDIA_TYPES))}')
    mime, element = MEDIA_TYPES[suffix]
    return f'data:{mime};base64,{base64.b64encode(data).decode("ascii")}', element


def _figure(name: str, data: bytes) -> str:
    uri, element = data_uri(name, data)
    label = html.escape(name)
    if element == 'img':
        media = f'<img src="{uri}" alt="{label}" decoding="sync">'
    else:
        media = f'<video src="{uri}" controls loop muted autoplay playsinline></video>'
    return (f'<figure id="figure-{label}">{media}<figcaption>{html.escape(caption(name))} '
            f'(<code>{label}</code>)</figcaption></figure>')


def _block(block: Block, figures: Mapping[str, bytes]) -> str:
    if isinstance(block, Heading):
        level = min(max(block.level, 1), 6)
        ident = '' if level == 1 else _id(anchor(block.text))
        return f'<h{level}{ident}>{_text(block.text)}</h{level}>'
    if isinstance(block, Paragraph):
        return f'<p>{_text(block.text)}</p>'
    if isinstance(block, BulletList):
        items = []
        for item in block.items:
            sub = ''.join(f'<li>{_text(s)}</li>' for s in item.sub)
            items.append(f'<li>{_text(item.text)}{f"<ul>{sub}</ul>" if sub else ""}</li>')
        return f'<ul{_id(block.name)}>{"".join(items)}</ul>'
    if isinstance(block, Table):
        return _table(block)
    if not block.names:
        return '<p>(none)</p>'
    return ('<div id="figures">'
            + '\n'.join(_figure(name, figures[name]) for name in block.names) + '</div>')


def _deg(value: Any, digits: int) -> str:
    if value is None or not math.isfinite(value):
        return '-'
    return f'{math.degrees(value):+.{digits}f}'


def impact_table(report: Mapping[str, Any]) -> tuple[Table, list[str]]:
    """Return the table of every recomputed impact, and the row classes (outside (23))."""
    origin = report['bag']['time_origin'] or 0.0
    rows: list[tuple[Text, ...]] = []
    classes = []
    for row in report['deviation']['impacts']:
        within = row.get('within_tolerance')
        rows.append((str(row['index']), f'{row["time"] - origin:.3f}',
                     'left' if row['side'] > 0 else 'right', _deg(row['amplitude'], 2),
                     _deg(row['delta_phi'], 3), _deg(row['delta_phi_dot'], 2),
                     'yes' if row['inside_interval'] else 'no',
                     _deg(row.get('difference_delta_phi'), 5),
                     _deg(row.get('difference_delta_phi_dot'), 4),
                     '-' if within is None else ('yes' if within else 'NO')))
        classes.append('' if row['inside_interval'] else 'outside')
    header = ('impact', 't [s]', 'side', 'amplitude [deg]', 'Δφ [deg]', "Δφ' [deg/s]",
              'inside (23)', 'node - recomputed Δφ [deg]', "node - recomputed Δφ' [deg/s]",
              'within tolerance')
    return Table(header, tuple(rows), name='impacts'), classes


def render_html(report: Mapping[str, Any], figures: Mapping[str, bytes]) -> str:
    """Return report.html of a cleaned report dict and the bytes of its figures (by name)."""
    missing = [name for name in report['plots'] if name not in figures]
    if missing:
        raise AnalysisError(f'report.html: no data for the figure(s) {", ".join(missing)}')
    blocks = report_document(report)
    title = plain(blocks[0].text) if isinstance(blocks[0], Heading) else 'SBJ run analysis'
    sections = [b for b in blocks if isinstance(b, Heading) and b.level == 2]
    nav = ''.join(f'<li><a href="#{anchor(h.text)}">{_text(h.text)}</a></li>' for h in sections)
    body = [_block(blocks[0], figures), f'<nav><ul>{nav}'
            '<li><a href="#every-impact">Every impact</a></li></ul></nav>']
    body += [_block(b, figures) for b in blocks[1:]]
    table, classes = impact_table(report)
    interval = report['interval']
    body += ['<h2 id="every-impact">Every impact</h2>',
             f'<p>The deviation recomputed at each nominal impact; rows outside the interval (23) '
             f'(|Δφ| &lt;= {interval["delta_phi_deg"]:.2f} deg, |Δφ\'| &lt;= '
             f'{interval["delta_phi_dot_deg_s"]:.1f} deg/s) in red.</p>',
             f'<details{" open" if len(table.rows) <= 100 else ""}><summary>'
             f'{len(table.rows)} impacts</summary>{_table(table, classes)}</details>']
    footer = (f'<footer>{html.escape(str(report.get("generated_by", "")))}, schema '
              f'{html.escape(str(report.get("schema", "")))}; every figure is embedded in this '
              'file.</footer>')
    return ('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            '<link rel="icon" href="data:,">\n'
            f'<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n'
            '<body>\n<main>\n' + '\n'.join(body) + f'\n{footer}\n</main>\n</body>\n</html>\n')


def write_html(out: Path, report: Mapping[str, Any]) -> Path:
    """Write out/report.html atomically, embedding the figures named in report['plots']."""
    data = clean(report)
    figures = {}
    for name in data['plots']:
        try:
            figures[name] = (out / name).read_bytes()
        except OSError as err:
            raise AnalysisError(f'report.html: cannot read the figure {out / name}: '
                                f'{err.strerror}; run the analysis again') from err
    return write_atomic(out / HTML_NAME, render_html(data, figures))

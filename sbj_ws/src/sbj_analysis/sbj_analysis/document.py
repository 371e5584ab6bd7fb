"""The report as a list of blocks (headings, paragraphs, lists, tables, figures).

report.py builds one document from the report dict; report.md is its markdown (`to_markdown`)
and report.html its HTML (html_report.py), so both show the same content. Text is plain
strings with two marks, `Code` and `Strong`; the HTML renderer escapes every string, the
markdown one writes them as they are (as report.md always has).
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses


@dataclasses.dataclass(frozen=True)
class Code:
    """Text shown as code (a topic, a path)."""

    text: str


@dataclasses.dataclass(frozen=True)
class Strong:
    """Text shown bold."""

    text: str


Span = str | Code | Strong
#: A run of text: one span or several in a row.
Text = Span | tuple[Span, ...]


@dataclasses.dataclass(frozen=True)
class Heading:
    """A section heading; level 1 is the title."""

    level: int
    text: Text


@dataclasses.dataclass(frozen=True)
class Paragraph:
    """One paragraph."""

    text: Text


@dataclasses.dataclass(frozen=True)
class Item:
    """A list item, with an optional list under it."""

    text: Text
    sub: tuple[Text, ...] = ()


@dataclasses.dataclass(frozen=True)
class BulletList:
    """A bullet list; `name` identifies it in the HTML (the id of the ul)."""

    items: tuple[Item, ...]
    name: str = ''


@dataclasses.dataclass(frozen=True)
class Table:
    """A table with a header row; `name` identifies it in the HTML (the id of the table)."""

    header: tuple[str, ...]
    rows: tuple[tuple[Text, ...], ...]
    name: str = ''


@dataclasses.dataclass(frozen=True)
class Figures:
    """The figures the analysis wrote, by file name (a list in markdown, images in HTML)."""

    names: tuple[str, ...]


Block = Heading | Paragraph | BulletList | Table | Figures


def bullets(texts: Sequence[Text], name: str = '') -> BulletList:
    """Return a bullet list of plain items."""
    return BulletList(tuple(Item(t) for t in texts), name)


def spans(text: Text) -> tuple[Span, ...]:
    """Return a text as its spans."""
    return text if isinstance(text, tuple) else (text,)


def plain(text: Text) -> str:
    """Return the characters of a text without its marks."""
    return ''.join(s if isinstance(s, str) else s.text for s in spans(text))


def _md_text(text: Text) -> str:
    out = []
    for span in spans(text):
        if isinstance(span, Code):
            out.append(f'`{span.text}`')
        elif isinstance(span, Strong):
            out.append(f'**{span.text}**')
        else:
            out.append(span)
    return ''.join(out)


def table_markdown(table: Table) -> list[str]:
    """Return a table as markdown lines."""
    lines = ['| ' + ' | '.join(table.header) + ' |', '|' + '---|' * len(table.header)]
    lines += ['| ' + ' | '.join(_md_text(cell) for cell in row) + ' |' for row in table.rows]
    return lines


def _block_markdown(block: Block) -> list[str]:
    if isinstance(block, Heading):
        return ['#' * block.level + ' ' + _md_text(block.text)]
    if isinstance(block, Paragraph):
        return [_md_text(block.text)]
    if isinstance(block, BulletList):
        lines = []
        for item in block.items:
            lines.append(f'- {_md_text(item.text)}')
            lines += [f'  - {_md_text(sub)}' for sub in item.sub]
        return lines
    if isinstance(block, Table):
        return table_markdown(block)
    return [f'- {name}' for name in block.names] or ['(none)']


def to_markdown(blocks: Sequence[Block]) -> str:
    """Return the document as markdown, one blank line between blocks."""
    return '\n\n'.join('\n'.join(_block_markdown(b)) for b in blocks) + '\n'

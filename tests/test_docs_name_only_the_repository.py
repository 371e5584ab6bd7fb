"""No file of the repository points its reader at a file outside it.

The project was written with notes of its own beside the repository (a folder a user of the
project does not have). What users need of them is said in the docs in the project's words;
this test fails if a file of the repository (tracked, or new and not ignored) names such a
file, or cites "the notes" as a source.
"""

from __future__ import annotations

from pathlib import Path
import re
import subprocess

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Paths outside the repository, and the names of the notes that lived there.
OUTSIDE_PATHS = [
    r'\.\./shared', r'\bshared/notes\b', r'(?<![\w.-])notes/', r'(?<![\w.-])seeds/',
    r'\bmodel-reference\b', r'\bros2-on-pypi\b', r'\bros2cli-semantics\b',
    r'\bcanopen-cia402\b', r'(?<![\w-])style\.md\b', r'/work/', r'/tmp/prompts',
]
#: Sentences that cite those notes as a source without naming a file (across a line break too).
CITED_NOTES = [
    r'\b(?:the|shared|ball|model|lead\'s|workspace\'s|project\'s)\s+(?:\#:?\s*)?notes\b',
    r'\bnotes\'\s', r'\(notes\)', r'#\s*notes:',
]
PATTERN = re.compile('|'.join(OUTSIDE_PATHS + CITED_NOTES), re.IGNORECASE)

#: Files other work is rewriting right now, which still cite the notes; each entry must go as
#: soon as the file no longer matches (a test below fails on an entry that is out of date).
PENDING = {
}


def tracked_text_files() -> list[str]:
    listed = subprocess.run(['git', 'ls-files', '-z', '--cached', '--others',
                             '--exclude-standard'], cwd=REPO, capture_output=True, check=True,
                            timeout=60).stdout.decode().split('\0')
    return [name for name in listed if name and (REPO / name).is_file()]


def references_outside(text: str) -> list[tuple[int, str]]:
    """Return (line number, words) of every reference outside the repository, in text order."""
    found = {}
    for match in PATTERN.finditer(text):
        number = text.count('\n', 0, match.start()) + 1
        found.setdefault(number, ' '.join(match.group().split()))
    return sorted(found.items())


def file_hits() -> dict[str, list[tuple[int, str]]]:
    hits = {}
    for name in tracked_text_files():
        if name == Path(__file__).relative_to(REPO).as_posix():
            continue  # the patterns themselves
        try:
            text = (REPO / name).read_text(encoding='utf-8')
        except UnicodeDecodeError:
            continue  # binary: images, bags, tables
        found = references_outside(text)
        if found:
            hits[name] = found
    return hits


def test_no_file_names_a_file_outside_the_repository() -> None:
    hits = {name: found for name, found in file_hits().items() if name not in PENDING}
    assert not hits, 'files pointing outside the repository (say it in the docs instead):\n' + \
        '\n'.join(f'{name}:{number}: {line}' for name, found in hits.items()
                  for number, line in found)


def test_every_pending_file_still_needs_its_entry() -> None:
    hits = file_hits()
    stale = [name for name, phrase in PENDING.items()
             if name not in hits or not any(phrase in words
                                            for _, words in hits[name])]
    assert not stale, f'remove these from PENDING, they no longer cite the notes: {stale}'


@pytest.mark.parametrize('line', [
    'see ../shared/notes/ros2-on-pypi.md for the traps',
    'as the notes say',
    "the notes' figures",
    '# notes: 1.23 - 1.31',
    'the workspace\'s model reference (shared notes)',
    'described in style.md',
    'copy seeds/params.yaml',
    '(notes)',
])
def test_a_reference_outside_is_found(line: str) -> None:
    found = references_outside(f'first line\n{line}\n')
    assert [number for number, _ in found] == [2], found


def test_a_reference_across_a_line_break_is_found() -> None:
    assert references_outside('scaling them all (see the model\nnotes). By default') == \
        [(1, 'model notes')]
    assert references_outside('# as the\n# notes say') == [(1, 'the # notes')]


@pytest.mark.parametrize('line', [
    "the analysis' `notes` say what was left out",
    "report['notes'] lists them",
    "notes = list(recording.notes)",
    '| condition | nominal | notes |',
    'the report\'s notes: what was left out',
    'docs/architecture.md, "ROS 2 from wheels"',
    'the feasibility study of the ball',
])
def test_the_project_s_own_words_pass(line: str) -> None:
    assert references_outside(line) == []

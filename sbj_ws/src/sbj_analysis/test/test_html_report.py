"""report.html: one self-contained page, checked as text and in headless Chromium.

The browser test opens the page from a file:// URL in Debian's chromium (driven by the
playwright package, never a downloaded browser), blocks every request that is not file: or
data:, and checks that nothing was requested, every image decoded at the size of its file, the
console shows no error, and the tables have a row per statistic, push, impact and hop.
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import os
from pathlib import Path
import struct
from typing import Any

import pytest
from sbj_analysis.analyze import main
from sbj_analysis.errors import AnalysisError
from sbj_analysis.html_report import render_html, write_html
from sbj_analysis.synthetic import JugglingTruth, write_juggling_bag

CHROMIUM = Path('/usr/bin/chromium')
# This machine's network is closed: nothing in the browser may try to reach it.
CHROMIUM_ARGS = ['--disable-gpu', '--disable-background-networking',
                 '--disable-component-update', '--disable-sync', '--no-first-run',
                 '--disable-quic']
VIEWPORT = {'width': 1280, 'height': 900}
BROWSER_TIMEOUT_MS = 60_000  # a loaded 2-core machine starts Chromium in a few seconds
HOSTILE = '</code><script>alert("bag")</script><img src=x onerror=alert(1)>&amp;'


@pytest.fixture(scope='module')
def analysed(tmp_path_factory: pytest.TempPathFactory) -> tuple[JugglingTruth, dict[str, Any],
                                                                 Path]:
    root = tmp_path_factory.mktemp('html')
    truth = write_juggling_bag(root / 'bag', trace=True)
    out = root / 'analysis'
    with contextlib.redirect_stdout(io.StringIO()):
        assert main([str(root / 'bag'), '--out', str(out), '--html', '--animate',
                     '--animate-seconds', '1']) == 0
    return truth, json.loads((out / 'report.json').read_text()), out


def _image_size(data: bytes) -> tuple[int, int]:
    """Return (width, height) of a PNG or GIF from its header."""
    if data[:8] == b'\x89PNG\r\n\x1a\n':
        width, height = struct.unpack('>II', data[16:24])
        return int(width), int(height)
    assert data[:6] in (b'GIF87a', b'GIF89a'), data[:8]
    width, height = struct.unpack('<HH', data[6:10])
    return int(width), int(height)


def test_the_page_embeds_every_figure_and_references_nothing(analysed: Any) -> None:
    truth, report, out = analysed
    assert report['trace']['impacts'] == report['trace']['complete'] == truth.traced
    assert report['trace']['fallbacks'] == len(truth.fallback_reasons)
    page = (out / 'report.html').read_text(encoding='utf-8')
    assert {'fig4_nominal_vs_measured.png', 'fig6_push_response.png',
            'animation.gif'} <= set(report['plots'])
    for name in report['plots']:
        encoded = base64.b64encode((out / name).read_bytes()).decode('ascii')
        assert f'base64,{encoded}"' in page, name
    assert page.count('<img ') == len(report['plots'])
    for reference in ('http://', 'https://', 'src="/', "src='/", 'href="/', '<script',
                      '<link rel="stylesheet"', '@import', 'url('):
        assert reference not in page, reference
    assert '## ' not in page  # rendered, not markdown pasted into the page
    assert 'Tracking at the nominal impacts (paper Section V.A)' in page
    assert 'Critical path' in page and 'impact -&gt; plan received by the plant' in page
    assert not list(out.glob('.*.tmp'))


def test_strings_from_the_bag_are_escaped(analysed: Any) -> None:
    _, report, out = analysed
    hostile = json.loads(json.dumps(report))
    hostile['bag']['path'] = f'/data/run {HOSTILE}'
    hostile['bag']['topics'][HOSTILE] = {'type': f'pkg/msg/{HOSTILE}', 'count': 1}
    hostile['missing'] = [{'item': HOSTILE, 'detail': f'not in the bag: {HOSTILE}'}]
    hostile['notes'] = [HOSTILE]
    hostile['service']['last_fallback_reason'] = HOSTILE
    figures = {name: (out / name).read_bytes() for name in report['plots']}
    page = render_html(hostile, figures)
    assert '<script' not in page and '<img src=x' not in page
    assert page.count('<img ') == len(report['plots'])
    shown = html.escape(HOSTILE)
    assert page.count(shown) >= 6  # topic (twice), type, missing item and detail, note, reason
    assert f'<title>SBJ run analysis: {html.escape(Path(hostile["bag"]["path"]).name)}</title>' \
        in page


def test_a_missing_or_unknown_figure_is_refused(analysed: Any, tmp_path: Path) -> None:
    _, report, out = analysed
    figures = {name: (out / name).read_bytes() for name in report['plots']}
    with pytest.raises(AnalysisError, match='no data for the figure'):
        render_html(report, {})
    with pytest.raises(AnalysisError, match=r"cannot embed 'trace\.csv'"):
        render_html({**report, 'plots': [*report['plots'], 'trace.csv']},
                    {**figures, 'trace.csv': b'1,2'})
    with pytest.raises(AnalysisError, match='cannot read the figure'):
        write_html(tmp_path, report)
    assert not (tmp_path / 'report.html').exists()


def _launch_args() -> list[str]:
    # Chromium's sandbox cannot start as root; elsewhere it stays on.
    return (['--no-sandbox'] if os.geteuid() == 0 else []) + CHROMIUM_ARGS


def test_the_page_in_headless_chromium(analysed: Any, tmp_path: Path) -> None:
    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed: apt-get install -y chromium")
    try:
        from playwright.sync_api import Request, Route, sync_playwright
    except ImportError:
        pytest.skip('the playwright package is missing: pip install playwright (the pin is in '
                    'requirements/constraints.txt)')
    truth, report, out = analysed
    console: list[tuple[str, str]] = []
    page_errors: list[str] = []
    blocked: list[str] = []
    requested: list[str] = []

    def guard(route: Route) -> None:
        url = route.request.url
        if url.startswith(('file:', 'data:')):
            route.continue_()
        else:
            blocked.append(url)
            route.abort()

    def note_request(request: Request) -> None:
        requested.append(request.url)

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                             args=_launch_args(), timeout=BROWSER_TIMEOUT_MS)
        try:
            context = browser.new_context(viewport=VIEWPORT, service_workers='block')
            context.set_default_timeout(BROWSER_TIMEOUT_MS)
            # The guard sees what a page asks for: proved on a page that asks the network.
            probe = context.new_page()
            probe.route('**/*', guard)
            probe.set_content('<img src="http://127.0.0.1:9/probe.png">')
            probe.wait_for_function('() => document.images[0].complete')
            assert blocked == ['http://127.0.0.1:9/probe.png']
            probe.close()
            blocked.clear()

            page = context.new_page()
            page.on('console', lambda message: console.append((message.type, message.text)))
            page.on('pageerror', lambda error: page_errors.append(str(error)))
            page.on('request', note_request)
            page.route('**/*', guard)
            page.goto((out / 'report.html').as_uri(), wait_until='load')
            page.wait_for_function('() => Array.from(document.images).every(i => i.complete)')
            images = page.evaluate('() => Array.from(document.images).map(i => ({alt: i.alt, '
                                   'complete: i.complete, width: i.naturalWidth, '
                                   'height: i.naturalHeight}))')
            rows = page.evaluate('() => Object.fromEntries(Array.from('
                                 "document.querySelectorAll('table[id]')).map(t => "
                                 "[t.id, t.tBodies[0].rows.length]))")
            headings = page.evaluate("() => Array.from(document.querySelectorAll('h2'))"
                                     '.map(h => h.textContent)')
            fallbacks = page.evaluate("() => document.querySelectorAll('#service ul li').length")
            shot = tmp_path / 'report.png'
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()

    assert blocked == [] and page_errors == []
    assert [u for u in requested if not u.startswith(('file:', 'data:'))] == []
    assert [m for m in console if m[0] == 'error'] == []
    assert [m for m in console if m[0] == 'warning'] == []

    assert sorted(i['alt'] for i in images) == sorted(report['plots'])
    for image in images:
        assert image['complete'] and image['width'] > 0, image
        assert (image['width'], image['height']) == _image_size(
            (out / image['alt']).read_bytes()), image

    assert rows['statistics'] == len(report['statistics']) == 2
    assert rows['pushes'] == len(report['pushes']) == 1
    assert rows['steps'] == len(report['amplitude']['steps'])
    assert rows['impacts'] == len(report['deviation']['impacts']) == len(truth.impacts)
    assert report['trace']['impacts'] == truth.traced
    assert rows['hops'] == len(report['trace']['hops']) + 2  # and the two totals
    assert rows['topics'] == len(report['bag']['topics'])
    assert fallbacks == len(truth.fallback_reasons)
    for heading in ('Missing or damaged', 'Tracking at the nominal impacts (paper Section V.A)',
                    'Amplitude', 'Push recovery', 'Ball', 'Table service', 'Critical path',
                    'Plots', 'Every impact'):
        assert heading in headings

    png = shot.read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'
    width, height = _image_size(png)
    assert width == VIEWPORT['width']
    # Full page: the tables and six figures reach far below one viewport.
    assert height > 3 * VIEWPORT['height']

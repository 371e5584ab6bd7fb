"""The main job fails, naming the step, when one of its steps does not happen."""

from __future__ import annotations

import json
from pathlib import Path
import re
import subprocess

from graph_harness import build_tables
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_a_push_that_cannot_happen_fails_the_demo_with_the_step_named(tmp_path: Path) -> None:
    build_tables([20.0, 21.0])
    out = tmp_path / 'demo'
    result = subprocess.run(
        ['ros2', 'run', 'sbj_bringup', 'demo', '--out', str(out), '--juggle-s', '2',
         '--peak-amplitude-deg', '21', '--hold-s', '1', '--recovery-s', '1',
         # -2 s: the demo then always picks the last impact, whose push time is past. With
         # -0.6 a schedule that arrived late (a slow machine) made it pick the coming impact,
         # and the push happened.
         '--push-request-lead-s', '-2.0', '--foxglove-port', '0'],
        capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    assert 'demo: FAILED: step "push (V.C)" did not happen: 3 attempts: refused:' in \
        result.stderr, result.stderr[-3000:]
    assert 'NOT DONE push (V.C)' in result.stdout
    # The live view ran beside the graph (on a free port here) and said where to connect.
    assert re.search(r'live view: in the Foxglove app, .* ws://127\.0\.0\.1:\d+;', result.stdout)
    assert (out / 'report.html').stat().st_size > 10_000
    # The report printed has the critical path, hop by hop, from the demo's own bag.
    traced = re.search(r'\| \*\*impact -> plan received by the plant\*\* \| total \| (\d+) \|',
                       result.stdout)
    assert traced is not None and int(traced.group(1)) >= 5, result.stdout[-3000:]
    assert '| deviation_received -> request_sent | commander: supervisor |' in result.stdout
    steps = json.loads((out / 'steps.json').read_text())
    assert [(s['step'], s['happened']) for s in steps] == [
        ('juggle at 20 deg', True), ('step to 21 deg', True), ('step to 20 deg', True),
        ('take the ball away', True), ('push (V.C)', False), ('analyse the bag', True)]

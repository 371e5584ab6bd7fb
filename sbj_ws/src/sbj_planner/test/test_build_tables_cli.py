"""build_tables refuses an output folder it cannot write before it builds anything."""

from __future__ import annotations

from pathlib import Path

import pytest
from sbj_planner.build_tables import main


def test_an_unwritable_out_folder_is_refused_at_once(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    assert main(['--amplitudes-deg', '20', '--out', str(blocker / 'tables')]) == 1
    err = capsys.readouterr().err
    assert f'build_tables: cannot write tables into {blocker / "tables"}' in err
    assert 'give a folder you can write with --out' in err

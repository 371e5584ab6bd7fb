"""The plot_nominal command: writes Fig. 4, rejects bad arguments, reports model errors."""

from __future__ import annotations

from pathlib import Path

import pytest
from sbj_model import plot_nominal


def test_writes_the_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / 'figures' / 'fig4.png'
    assert plot_nominal.main(['--amplitude-deg', '20', '-o', str(output)]) == 0
    assert output.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'wrote' in capsys.readouterr().out


@pytest.mark.parametrize(('argv', 'words'), [
    (['--amplitude-deg', 'twenty'], "'twenty' is not a number"),
    (['--amplitude-deg', '120'], 'outside (0, 90) deg'),
    (['--solver', 'snopt'], "invalid choice: 'snopt'"),
    (['--intervals', '1'], 'at least 2 intervals'),
    (['--bogus'], 'unrecognized arguments'),
])
def test_bad_arguments_exit_2(argv: list[str], words: str,
                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        plot_nominal.main(argv)
    assert info.value.code == 2
    assert words in capsys.readouterr().err


@pytest.mark.parametrize(('argv', 'words'), [
    (['--amplitude-deg', '40'], 'the ball needs'),
    (['--params', '/nonexistent/params.yaml'], 'cannot read the parameter file'),
])
def test_model_errors_exit_1_without_traceback(tmp_path: Path, argv: list[str], words: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    code = plot_nominal.main([*argv, '-o', str(tmp_path / 'x.png')])
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith('plot_nominal: error: ') and words in err
    assert 'Traceback' not in err
    assert not (tmp_path / 'x.png').exists()

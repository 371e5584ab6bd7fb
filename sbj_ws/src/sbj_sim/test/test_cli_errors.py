"""Bad command-line input is refused with a sentence before any work is done."""

from __future__ import annotations

from pathlib import Path

import pytest
from sbj_sim.simulate import main


@pytest.mark.parametrize(('argv', 'message'), [
    (['--push-at-s', 'nan'], '--push-at-s must lie in [0, --duration-s)'),
    (['--bias-gain', '-5'], '--bias-gain must lie in [0, 1]'),
    (['--amplitude-step', 'nan:25'], '--amplitude-step takes a time >= 0 s'),
    (['--push-deg', '1e9,0'], '--push-deg must lie within 20 deg and 300 deg/s'),
    (['--latency-ms', '80'], '--latency-ms must lie in [0, 45)'),
    (['--report', '/nonexistent_sbj_folder/r.json'],
     '--report /nonexistent_sbj_folder/r.json: the folder /nonexistent_sbj_folder does not '
     'exist'),
    (['--latency', 'gauss:3'], 'give fixed:MS, normal:MEAN_MS,STD_MS'),
])
def test_simulate_refuses_bad_arguments_before_it_runs(argv: list[str], message: str,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err


def test_simulate_refuses_a_plot_into_a_file_as_folder(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(SystemExit):
        main(['--plot', str(blocker / 'out.png')])
    assert 'does not exist' in capsys.readouterr().err

"""Truncated and partial bags are analysed as far as they go; bad input fails clearly."""

from __future__ import annotations

import json
from pathlib import Path
import shutil

import pytest
from sbj_analysis.analyze import main
from sbj_analysis.synthetic import JugglingTruth, write_juggling_bag
from sbj_analysis.topics import BALL_STATE, IMPACT_SCHEDULE, JOINT_STATES


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> JugglingTruth:
    return write_juggling_bag(tmp_path_factory.mktemp('full') / 'bag', n_impacts=24,
                              step_to_deg=None, push_at=None, drop_at=None)


def test_bag_cut_in_half_without_metadata(bag: JugglingTruth, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / 'killed'
    cut.mkdir()
    (mcap,) = bag.path.glob('*.mcap')
    data = mcap.read_bytes()
    (cut / mcap.name).write_bytes(data[:len(data) // 2])
    assert not (cut / 'metadata.yaml').exists()

    assert main([str(cut), '--out', str(tmp_path / 'out'), '--no-plots']) == 0
    report = json.loads((tmp_path / 'out' / 'report.json').read_text())
    assert report['bag']['complete'] is False
    assert report['bag']['reader'] == 'mcap-scan'
    items = [m['item'] for m in report['missing']]
    assert 'storage' in items and 'end of the recording' in items
    details = ' '.join(m['detail'] for m in report['missing'])
    assert 'metadata.yaml' in details and 'cut off' in details
    # The first half is there: some impacts, each equal to the injected deviation.
    rows = report['deviation']['impacts']
    assert 0 < len(rows) < len(bag.impacts)
    truth = {i.index: i for i in bag.impacts}
    for row in rows:
        assert row['delta_phi'] == pytest.approx(truth[row['index']].delta_phi, abs=2e-6)
    assert report['bag']['last_time'] < bag.end - 5.0
    markdown = capsys.readouterr().out
    assert '## Missing or damaged' in markdown and 'INCOMPLETE' in markdown


def test_missing_topics_are_listed(tmp_path: Path) -> None:
    write_juggling_bag(tmp_path / 'partial', n_impacts=12, step_to_deg=None, push_at=None,
                       drop_at=None, topics={JOINT_STATES, IMPACT_SCHEDULE})
    assert main([str(tmp_path / 'partial'), '--out', str(tmp_path / 'out'), '--no-plots']) == 0
    report = json.loads((tmp_path / 'out' / 'report.json').read_text())
    missing = {m['item'] for m in report['missing']}
    assert {'/sbj/impact_deviation', '/sbj/commander/status', BALL_STATE,
            '/sbj/paddle_trajectory'} <= missing
    assert report['bag']['complete'] is True
    assert len(report['statistics']) == 1 and report['statistics'][0]['impacts'] == 12
    assert report['drops']['available'] is False
    assert report['service']['fallbacks'] is None


def test_single_mcap_file_is_read(bag: JugglingTruth, tmp_path: Path) -> None:
    (mcap,) = bag.path.glob('*.mcap')
    shutil.copy(mcap, tmp_path / 'run.mcap')
    assert main([str(tmp_path / 'run.mcap'), '--out', str(tmp_path / 'out'), '--no-plots']) == 0
    report = json.loads((tmp_path / 'out' / 'report.json').read_text())
    assert report['bag']['complete'] is True
    assert len(report['deviation']['impacts']) == len(bag.impacts)


def test_errors_say_what_is_wrong(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / 'nowhere')]) == 1
    assert 'does not exist' in capsys.readouterr().err

    (tmp_path / 'notabag').mkdir()
    (tmp_path / 'notabag' / 'readme.txt').write_text('hello')
    assert main([str(tmp_path / 'notabag')]) == 1
    assert 'is not a bag' in capsys.readouterr().err

    (tmp_path / 'fake.mcap').write_bytes(b'not an mcap file at all')
    assert main([str(tmp_path / 'fake.mcap')]) == 1
    assert 'not an MCAP file' in capsys.readouterr().err

    write_juggling_bag(tmp_path / 'nostates', n_impacts=6, step_to_deg=None, push_at=None,
                       drop_at=None, topics={IMPACT_SCHEDULE, BALL_STATE})
    assert main([str(tmp_path / 'nostates'), '--out', str(tmp_path / 'o')]) == 1
    err = capsys.readouterr().err
    assert 'no usable /sbj/joint_states' in err and 'record' in err

    with pytest.raises(SystemExit) as exit_info:
        main(['--animate-seconds'])
    assert exit_info.value.code == 2


def test_runs_without_sbj_model(bag: JugglingTruth, tmp_path: Path,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    # A laptop with only rosbags, numpy and matplotlib: importing sbj_model fails.
    monkeypatch.setitem(sys.modules, 'sbj_model', None)
    assert main([str(bag.path), '--out', str(tmp_path / 'out')]) == 0
    report = json.loads((tmp_path / 'out' / 'report.json').read_text())
    assert any('sbj_model is not importable' in n for n in report['notes'])
    assert 'fig4_nominal_vs_measured.png' in report['plots']
    assert len(report['statistics']) == 1



@pytest.mark.parametrize('flag', ['--tolerance-deg', '--tolerance-deg-s', '--max-sample-gap-s'])
def test_non_finite_tolerances_are_refused(flag: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main([str(tmp_path), flag, 'nan'])
    assert exit_.value.code == 2
    assert f'{flag} must be a positive number, got nan' in capsys.readouterr().err


def test_a_chunk_that_fails_its_crc_is_skipped_and_said(bag: JugglingTruth,
                                                       tmp_path: Path) -> None:
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer
    from sbj_analysis.bagio import read_bag

    (source,) = bag.path.glob('*.mcap')
    target = tmp_path / 'crc.mcap'
    with source.open('rb') as stream, target.open('wb') as out:
        writer = Writer(out, chunk_size=64 * 1024)  # computes every chunk's CRC
        writer.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for record in StreamReader(stream).records:
            kind = type(record).__name__
            if kind == 'Schema':
                schemas[record.id] = writer.register_schema(record.name, record.encoding,
                                                            record.data)
            elif kind == 'Channel':
                channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schemas[record.schema_id])
            elif kind == 'Message':
                writer.add_message(channels[record.channel_id], record.log_time, record.data,
                                   record.publish_time)
        writer.finish()
    whole = read_bag(target)
    assert not [p for p in whole.problems if 'CRC' in p]
    data = bytearray(target.read_bytes())
    data[len(data) // 3] ^= 0x10
    target.write_bytes(bytes(data))
    garbled = read_bag(target)
    assert any('fails its CRC check (garbled); its messages were skipped' in p
               for p in garbled.problems), garbled.problems
    assert sum(len(v) for v in garbled.messages.values()) < sum(
        len(v) for v in whole.messages.values())

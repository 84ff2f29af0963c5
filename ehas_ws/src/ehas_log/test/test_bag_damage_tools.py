"""The bag tools on bad input: a FIFO, flipped bytes in zstd/lz4 chunk data, an unusable -o.

Every case ends in one line naming the problem (or, with --recover, a skip that is counted),
never a traceback and never a hang.
"""
import contextlib
import os
import signal

import numpy as np
import pytest
from mcap.reader import make_reader

from ehas_log.bag import info, plot, repair, replay
from ehas_log.bag.episode_log import write_run

TOOLS = {'info': info.main, 'plot': plot.main, 'replay': replay.main}


@contextlib.contextmanager
def _deadline(seconds):
    """Fail instead of hanging (a FIFO without writer blocks open() forever)."""
    def expire(signum, frame):
        raise AssertionError(f'no answer within {seconds} s')
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _run(capsys, tool, argv):
    with _deadline(60):
        code = TOOLS[tool](argv) if tool in TOOLS else repair.main(argv)
    captured = capsys.readouterr()
    assert 'Traceback' not in captured.err + captured.out
    return code, captured


def test_a_fifo_is_refused_by_every_tool(tmp_path, capsys):
    fifo = tmp_path / 'run.mcap'
    os.mkfifo(fifo)
    cases = [(tool, [str(fifo), *recover]) for tool in TOOLS for recover in ([], ['--recover'])]
    cases.append(('repair', [str(fifo), str(tmp_path / 'out.mcap')]))
    for tool, argv in cases:
        if tool == 'plot':
            argv += ['-o', str(tmp_path / 'figures')]
        code, captured = _run(capsys, tool, argv)
        lines = captured.err.strip().splitlines()
        assert code != 0 and len(lines) == 1 and 'not a regular file' in lines[0], (tool, argv)
    assert len(cases) == 7 and not (tmp_path / 'out.mcap').exists()


def _flip_chunk_data(source, target, chunk):
    data = bytearray(source.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle:middle + 4] = bytes(255 - b for b in data[middle:middle + 4])
    target.write_bytes(bytes(data))


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_flipped_bytes_in_chunk_data_give_one_line_or_a_counted_skip(tmp_path, capsys,
                                                                      compression):
    time = np.arange(0.0, 1.5, 1e-3)
    source = tmp_path / 'run.mcap'
    write_run(source, time, 0.01 * np.sin(time), 0.01 * np.sin(time), np.cos(time),
              load=100 * time, compression=compression, chunk_size=64 * 1024)
    with open(source, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) >= 3
    damaged = tmp_path / 'bitrot.mcap'
    _flip_chunk_data(source, damaged, chunks[1])
    where = f'chunk at byte {chunks[1].chunk_start_offset}'
    figures = str(tmp_path / 'figures')
    for tool in TOOLS:
        argv = [str(damaged)] + (['-o', figures] if tool == 'plot' else [])
        code, captured = _run(capsys, tool, argv)
        lines = captured.err.strip().splitlines()
        ours = [line for line in lines if line.startswith(f'{tool}:')]
        assert code != 0 and len(ours) == 1 and where in ours[0], (tool, captured.err)
    code, captured = _run(capsys, 'info', [str(damaged), '--recover'])
    assert code == 0 and f'Damage:            {where} skipped' in captured.out
    assert 'Skipped:           1 damaged chunk(s), 0 message(s) without channel' in captured.out
    code, captured = _run(capsys, 'plot', [str(damaged), '--recover', '--no-chattering', '-o',
                                           figures])
    assert code == 0 and 'lost states in 1 gap(s)' in captured.err
    assert captured.out.split()[-1].endswith('valve_command.png')
    code, captured = _run(capsys, 'repair', [str(damaged), str(tmp_path / 'repaired.mcap')])
    assert code == 0 and '1 damaged chunk(s) skipped' in captured.out


def test_replay_plays_what_a_damaged_file_holds_with_recover(tmp_path, capsys, ros_env):
    time = np.arange(0.0, 1.0, 1e-3)
    source = tmp_path / 'run.mcap'
    write_run(source, time, 0 * time, 0 * time, 0 * time, compression='zstd')
    with open(source, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    damaged = tmp_path / 'bitrot.mcap'
    _flip_chunk_data(source, damaged, summary.chunk_indexes[0])
    code, captured = _run(capsys, 'replay', [str(damaged), '--recover', '-r', '50'])
    kept = summary.statistics.message_count - sum(
        count for count in [_chunk_messages(source, summary.chunk_indexes[0])])
    assert code == 0 and f'playing {kept} messages' in captured.err
    assert '1 damaged part(s) skipped (1 chunk(s), 0 message(s) without channel)' in captured.err


def _chunk_messages(path, chunk):
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    with open(path, 'rb') as stream:
        stream.seek(chunk.chunk_start_offset)
        record = next(StreamReader(stream, skip_magic=True, emit_chunks=True).records)
    assert isinstance(record, Chunk)
    return sum(isinstance(item, Message) for item in breakup_chunk(record))


def test_plot_reports_an_unusable_output_directory_in_one_line(tmp_path, capsys):
    time = np.arange(0.0, 1.0, 1e-3)
    source = tmp_path / 'run.mcap'
    write_run(source, time, 0 * time, 0 * time, 0 * time)
    occupied = tmp_path / 'file'
    occupied.write_text('')
    for output in ('/proc/x', str(occupied)):
        code, captured = _run(capsys, 'plot', [str(source), '-o', output])
        lines = captured.err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and 'cannot create the output directory' in lines[0]


def test_replay_skips_messages_that_do_not_decode_and_refuses_an_offset_past_the_end(
        tmp_path, capsys, ros_env):
    from ehas_log.bag import BagWriter
    from std_msgs.msg import String
    forged = tmp_path / 'forged.mcap'
    with BagWriter(forged) as bag:
        bag.add_topic('/actuator/state', 'sensor_msgs/msg/JointState')
        bag.add_topic('/text', 'std_msgs/msg/String')
        for k in range(10):
            bag.write('/text', String(data=f'm{k}'), 1_000_000 * k)
            # Five valid CDR headers followed by bytes that are no JointState.
            if k % 2:
                bag.write('/actuator/state', b'\x00\x01\x00\x00' + b'\xff' * 40, 1_000_000 * k)
    code, captured = _run(capsys, 'replay', [str(forged), '-r', '50'])
    assert code == 0, captured.err
    assert ("skipped 5 message(s) whose CDR does not decode as their type: "
            "{'/actuator/state': 5}") in captured.err
    assert 'playing 10 messages' in captured.err and 'published 10 messages' in captured.err
    code, captured = _run(capsys, 'replay', [str(forged), '--start-offset', '50'])
    assert code == 2
    assert captured.err.strip().endswith('--start-offset 50 s is beyond the end of '
                                         f'{forged}, which spans 0.009 s')


def test_plot_episode_of_a_log_without_episodes_is_refused(tmp_path, capsys):
    time = np.arange(0.0, 0.1, 1e-3)
    path = tmp_path / 'run.mcap'
    write_run(path, time, time, time, time)
    code, captured = _run(capsys, 'plot', [str(path), '--episode', '7', '-o',
                                           str(tmp_path / 'figures')])
    assert code == 2 and "episode 7 asked for, but the log has no episode/status" in captured.err

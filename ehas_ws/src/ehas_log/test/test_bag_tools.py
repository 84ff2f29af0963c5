"""scripts/info and scripts/plot on logs of the contract topics."""
import subprocess
import sys

import numpy as np
import pytest

from ehas_log.bag import info, plot
from ehas_log.bag.episode_log import write_run

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _log(path, label, chatter_until):
    time = np.arange(0.0, 2.0, 1e-3)
    reference = 0.02 * np.clip(time, 0, 1)
    command = np.cos(time) + 0.2 * np.sin(2 * np.pi * 40 * time) * ((time > 1.0)
                                                                     & (time < chatter_until))
    write_run(path, time, reference, reference - 1e-4, command, load=300 * time,
              metadata={'label': label, 'X0': 235e-5, 'seed': 5})


def test_info_lists_topics_counts_and_metadata(tmp_path, capsys):
    path = tmp_path / 'run.mcap'
    _log(path, 'FLC', 1.8)
    assert info.main([str(path)]) == 0
    text = capsys.readouterr().out
    assert 'Messages:          10000' in text
    assert 'Duration:          1.999000000 s' in text
    assert 'Chunks:' in text and '(zstd)' in text
    assert '/actuator/state' in text and 'sensor_msgs/msg/JointState  count 2000' in text
    assert 'reliable/volatile' in text
    assert "X0: 0.00235" in text and "label: 'FLC'" in text
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    assert info.main([str(broken)]) == 1
    refusal = capsys.readouterr().err
    assert 'truncated' in refusal and '--recover' in refusal
    # --recover reads past the damage in these tools only; the repair is what others open.
    assert 'scripts/repair IN OUT' in refusal
    assert info.main(['--recover', str(broken)]) == 0
    described = capsys.readouterr().out
    assert 'Damage:' in described
    assert f'Repair:            scripts/repair {broken} OUT' in described


def test_plot_writes_the_figures_with_runs_overlaid(tmp_path):
    first, second = tmp_path / 'flc.mcap', tmp_path / 'pso.mcap'
    _log(first, 'FLC', 1.8)
    _log(second, 'PSO-FLC', 1.2)
    output = tmp_path / 'figures'
    result = subprocess.run([sys.executable, '-m', 'ehas_log.bag.plot', str(first),
                             str(second), '-o', str(output)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    names = [line.rsplit('/', 1)[-1] for line in result.stdout.split()]
    assert names == ['load.png', 'position.png', 'error.png', 'error_zoom.png',
                     'valve_command.png']
    for name in names:
        data = (output / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    with pytest.raises(SystemExit):
        plot.main([str(first), '--labels', 'a', 'b'])


def test_plot_reports_a_log_without_contract_topics(tmp_path, capsys):
    from ehas_log.bag import BagWriter
    path = tmp_path / 'other.mcap'
    with BagWriter(path) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/String')
    assert plot.main([str(path), '-o', str(tmp_path)]) == 2
    assert 'no actuator/state topic' in capsys.readouterr().err

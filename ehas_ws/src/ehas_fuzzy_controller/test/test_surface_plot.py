"""draw_surface command line."""
import pytest

from ehas_fuzzy_controller import surface_plot
from ehas_fuzzy_controller.errors import FuzzyControllerError


@pytest.mark.parametrize('table_name', ['literal', 'odd_symmetric'])
def test_main_writes_a_png(tmp_path, table_name):
    out = tmp_path / f'{table_name}.png'
    assert surface_plot.main(['--out', str(out), '--rules', table_name, '--points', '21']) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bad_arguments():
    with pytest.raises(SystemExit):
        surface_plot.main(['--rules', 'symmetric'])
    with pytest.raises(SystemExit):
        surface_plot.main(['--points', '1'])
    with pytest.raises(FuzzyControllerError, match='rule_table'):
        surface_plot.draw_surface('x.png', 'upside-down')

"""scripts/ros2cli_venv.sh: the real ros2 CLI's venv for the tests, or a clear refusal."""
import shutil
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[4] / 'scripts' / 'ros2cli_venv.sh'


def test_without_the_vendored_archives_it_refuses_with_one_line_and_exit_3(tmp_path):
    # A clone outside the workspace: no ../shared/vendor beside it.
    clone = tmp_path / 'clone'
    (clone / 'scripts').mkdir(parents=True)
    shutil.copy(SCRIPT, clone / 'scripts' / SCRIPT.name)
    result = subprocess.run(['bash', str(clone / 'scripts' / SCRIPT.name), sys.executable],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 3 and result.stdout == ''
    assert result.stderr.splitlines() == [
        f'scripts/ros2cli_venv.sh: {clone}/../shared/vendor/install-ros2cli.sh is absent']


def test_without_an_interpreter_it_says_how_to_call_it():
    result = subprocess.run(['bash', str(SCRIPT)], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and 'usage: scripts/ros2cli_venv.sh VENV_PYTHON' in result.stderr

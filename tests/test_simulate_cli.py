"""`python -m driver simulate` as a user runs it: files written, errors reported."""
import csv
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_driver(*args, **environment):
    """`python -m driver *args` in a child process (the repository on its path, `environment` added)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / 'fmu_src')]), **environment)
    return subprocess.run([sys.executable, '-m', 'driver', *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)


def test_simulate_shipped_scene_writes_csv_npz_png(tmp_path):
    proc = run_driver('simulate', 'flexible_pendulum', '--end-time', '0.05', '--out', str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert '50 steps' in proc.stdout and 'steps/s' in proc.stdout
    with open(tmp_path / 'flexible_pendulum.csv') as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ['time [s]', 'tip.x [m]', 'tip.y [m]', 'tip.z [m]']
    assert len(rows) == 1 + 51 and float(rows[-1][0]) == 0.05
    assert (tmp_path / 'flexible_pendulum.npz').stat().st_size > 0
    assert (tmp_path / 'flexible_pendulum.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bad_scene_is_rejected_before_the_run(tmp_path):
    scene = tmp_path / 'broken.toml'
    text = (ROOT / 'models' / 'flexible_pendulum.toml').read_text().replace('E = 210e9', 'E = -210e9')
    scene.write_text(text)
    proc = run_driver('simulate', str(scene), '--out', str(tmp_path))
    assert proc.returncode == 2
    assert 'materials.steel.E: must be positive, got -210000000000.0' in proc.stderr
    assert not list(tmp_path.glob('*.csv'))


def test_unknown_scene_name_lists_the_shipped_scenes():
    proc = run_driver('simulate', 'no_such_scene')
    assert proc.returncode != 0 and 'flexible_pendulum' in proc.stderr

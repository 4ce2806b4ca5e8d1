"""The kernel cache (fmu_src/fmu_common/kernel_loader.py) never fails an import: a file where the cache folder should be,
a read-only folder (a read-only bind mount when the suite runs as root, which ignores permissions; a chmod
otherwise), a kernel copy whose bytes differ from the source: each falls back to the system's temporary
folder with one warning, or repairs the copy.  Stale digest folders are removed, recent ones kept.  Every
case runs in a fresh interpreter (a kernel module is loaded once per process) on a small kernel file, and
calls its kernel."""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KERNEL = '''import numba


@numba.njit(cache=True)
def twice(x):
    return 2.0 * x
'''
#: a kernel taking a named tuple of its own module, as the engine's kernels take their typed records
RECORD_KERNEL = '''from collections import namedtuple

import numba

Scale = namedtuple('Scale', 'factor')


@numba.njit(cache=True)
def scaled(record, x):
    return record.factor * x


def twice(x):
    return scaled(Scale(2.0), x)
'''
PROBE = """
import json, sys, warnings
sys.path.insert(0, {fmu_src!r})
from fmu_common import kernel_loader
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter('always')
    loaded = kernel_loader.load({source!r}, 'probe_kernels')
value = loaded.module.twice(21.0)
print(json.dumps(dict(value=value, folder=str(loaded.folder), warnings=[str(w.message) for w in caught],
                      compiled=kernel_loader.REPORT.count)))
"""


def load_in_fresh_interpreter(tmp_path, cache, source=None):
    """{value, folder, warnings, compiled} of loading and calling the probe kernel with FLEXMBS_CACHE_DIR=cache,
    the system's temporary folder in tmp_path (so the fallback is a folder of this test); and its stderr."""
    if source is None:
        source = tmp_path / 'probe_source.py'
        source.write_text(KERNEL)
    env = dict(os.environ, FLEXMBS_CACHE_DIR=str(cache), TMPDIR=str(tmp_path / 'tmp'))
    env.pop('NUMBA_CACHE_DIR', None)
    (tmp_path / 'tmp').mkdir(exist_ok=True)
    out = subprocess.run([sys.executable, '-c', PROBE.format(fmu_src=str(ROOT / 'fmu_src'), source=str(source))],
                         capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def assert_fell_back(result, tmp_path):
    assert result['value'] == 42.0
    assert Path(result['folder']).is_relative_to(tmp_path / 'tmp')
    assert len(result['warnings']) == 1 and 'not usable' in result['warnings'][0]


def test_a_usable_cache_compiles_once_and_announces_it(tmp_path):
    first, stderr = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert first['value'] == 42.0 and first['warnings'] == [] and first['compiled'] == 1
    assert Path(first['folder']).parent == tmp_path / 'cache'
    assert 'compiling kernels into' in stderr and 'compiled probe_kernels.twice' in stderr
    second, stderr = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert second['folder'] == first['folder'] and second['compiled'] == 0 and stderr == ''


def test_a_kernel_taking_a_named_tuple_of_its_module_is_loaded_from_the_cache(tmp_path):
    """numba's index names the kernel's argument types, here a class of the kernel module: it unpickles only with
    the module imported, and is not taken for a corrupt one (which would compile the kernel in every process)."""
    source = tmp_path / 'probe_source.py'
    source.write_text(RECORD_KERNEL)
    first, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache', source)
    assert first['value'] == 42.0 and first['compiled'] == 1
    second, stderr = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache', source)
    assert second['value'] == 42.0 and second['compiled'] == 0 and stderr == ''


def test_a_file_where_the_cache_folder_should_be(tmp_path):
    (tmp_path / 'cache').write_text('not a folder')
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert_fell_back(result, tmp_path)


def test_a_file_where_the_digest_folder_should_be(tmp_path):
    first, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    shutil.rmtree(first['folder'])
    Path(first['folder']).write_text('not a folder')
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert_fell_back(result, tmp_path)


@pytest.fixture
def read_only(tmp_path):
    """A function making a folder read-only for this process: a read-only bind mount as root (root ignores
    permissions), else chmod; undone at the end."""
    undo = []

    def make(folder):
        if os.geteuid() == 0:
            mounted = subprocess.run(['mount', '--bind', str(folder), str(folder)], capture_output=True)
            remounted = mounted.returncode == 0 and subprocess.run(
                ['mount', '-o', 'remount,bind,ro', str(folder)], capture_output=True).returncode == 0
            if mounted.returncode == 0:
                undo.append(lambda: subprocess.run(['umount', str(folder)], check=True))
            if not remounted:
                pytest.skip('running as root without the right to mount a read-only bind mount')
        else:
            for path in [folder, *folder.rglob('*')]:
                path.chmod(0o555 if path.is_dir() else 0o444)
            undo.append(lambda: [p.chmod(0o755) for p in [folder, *folder.rglob('*')] if p.is_dir()])
        probe = folder / 'probe'
        with pytest.raises(OSError):
            probe.write_text('')
    yield make
    for step in reversed(undo):
        step()


def test_a_read_only_cache_that_holds_the_kernel_copy(tmp_path, read_only):
    """The case of the issue: the copy exists, the folder is read-only (formerly: `<kernel>.lock` failed)."""
    first, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    read_only(tmp_path / 'cache')
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert_fell_back(result, tmp_path)


def test_an_empty_read_only_cache(tmp_path, read_only):
    (tmp_path / 'cache').mkdir()
    read_only(tmp_path / 'cache')
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert_fell_back(result, tmp_path)


def test_a_corrupt_kernel_copy_is_replaced_by_the_source(tmp_path):
    """A truncated or edited copy would import (or compile) other code than the source: it is rewritten."""
    first, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    copy = Path(first['folder']) / 'probe_kernels.py'
    copy.write_text(KERNEL.replace('2.0 * x', '3.0 * x')[:-10])
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert result['value'] == 42.0 and result['folder'] == first['folder'] and result['warnings'] == []
    assert copy.read_text() == KERNEL


def test_corrupt_numba_cache_files_are_recompiled(tmp_path):
    """numba's index and data files overwritten with garbage: the index is discarded, the kernel compiles again."""
    first, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    files = list((Path(first['folder']) / '__pycache__').glob('*.nb*'))
    assert files
    for f in files:
        f.write_bytes(b'garbage')
    result, _ = load_in_fresh_interpreter(tmp_path, tmp_path / 'cache')
    assert result['value'] == 42.0 and result['folder'] == first['folder']


def test_stale_digest_folders_are_pruned_recent_ones_kept(tmp_path):
    from fmu_common import kernel_loader
    base = tmp_path / 'cache'
    stale, recent, other = base / 'probe_kernels-00stale', base / 'probe_kernels-01recent', base / 'other-00stale'
    for folder in (stale, recent, other):
        folder.mkdir(parents=True)
        (folder / kernel_loader.LAST_USED).write_text('')
    old = time.time() - (kernel_loader.STALE_DAYS + 1) * 86400.0
    for folder in (stale, other):
        os.utime(folder / kernel_loader.LAST_USED, (old, old))
    result, _ = load_in_fresh_interpreter(tmp_path, base)
    assert not stale.exists() and recent.is_dir() and other.is_dir()      # only this kernel file's folders
    assert Path(result['folder']).is_dir()

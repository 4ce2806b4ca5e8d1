"""Requests on a dask cluster whose worker shares no files with the client (issue 26, item 5).

A `dask scheduler` and a `dask worker` are started as separate processes.  The worker runs in
its own working directory, with its own HOME, TMPDIR, kernel cache (FLEXMBS_CACHE_DIR) and build
folder (FLEXDESIGN_BUILD_DIR); it imports this tree's packages (PYTHONPATH) and nothing else of
it.  Its kernel cache is a copy of the client's kernel folders for this tree's kernel sources
(numba validates them by their content and stamp), so that the test does not spend a minute of
compile CPU; it is still a folder of its own.  An audit hook (`sys.addaudithook`, installed by
a `--preload` script) logs every file the worker process opens.

The client writes its scene to a temporary file, builds the requests from it (the scene, the
winter load case's scene and the FMU pair as payloads) and deletes it before the tasks run.
Checked: the worker's outcomes equal the serial ones in this process bit for bit; the worker
opened no file of the repository other than Python sources, nothing in the client's build
folder or kernel cache, and wrote the request's files into its own task folder and the unpacked
FMUs into its own TMPDIR.  Each co-simulation stops at END_TIME = 0.04 s (16 mechanism steps).
"""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from driver.build_fmus import build_folder
from driver.fmus import build_pair
from driver.load_cases import case_scene
from driver.runner import DaskRunner, Payload, Request, SerialRunner
from fmu_common import kernel_loader
from flexmbs.scene import load_scene

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / 'models' / 'tyrolean_weir_coarse_cases.toml'
END_TIME = 0.04
#: seconds to wait for the scheduler file and for the worker to join
START_TIMEOUT = 120.0

AUDIT = '''import os, sys
_log = os.open({log!r}, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
def _opened(event, args):
    if event == 'open' and isinstance(args[0], (str, bytes, os.PathLike)):
        os.write(_log, os.fsencode(os.path.abspath(args[0])) + b'\\n')
sys.addaudithook(_opened)
'''


def seed_kernel_cache(target):
    """Copy this tree's kernel folders from the client's kernel cache into `target` (mtimes kept)."""
    import flexmbs.compiled
    import hydraulics.compiled
    for name, source in (('flexmbs_kernels', flexmbs.compiled.SOURCE), ('hydraulics_kernels', hydraulics.compiled.SOURCE)):
        folder = f'{name}-{kernel_loader.digest(source)}'
        shutil.copytree(kernel_loader.cache_base() / folder, target / folder)


def requests(client_folder):
    """Two requests (the scene, and its winter load case) from a temporary copy of SCENE, deleted here."""
    copy = client_folder / SCENE.name
    shutil.copy(SCENE, copy)
    scene = load_scene(copy)
    fmus = tuple(Payload.of(p) for p in build_pair(copy, ndir=len(scene.design)))
    winter = Payload.of(case_scene(scene, scene.load_cases[0]).source)
    base = Payload.of(copy)
    copy.unlink()
    design = tuple(float(x) for x in scene.start)
    return [Request('scene', base, fmus, design, 100e6, 100.0, end_time=END_TIME),
            Request('winter', base, fmus, design, 100e6, 100.0, case=winter, end_time=END_TIME)]


def under(path, folder):
    return Path(path).is_relative_to(folder)


def test_a_worker_without_the_project_files_equals_serial(tmp_path):
    worker_home, client = tmp_path / 'worker', tmp_path / 'client'
    folders = {name: worker_home / name for name in ('tmp', 'kernels', 'build', 'cwd')}
    for folder in (client, *folders.values()):
        folder.mkdir(parents=True)
    reqs = requests(client)
    serial = SerialRunner().map(reqs, report=None)
    assert all(o.error is None for o in serial), [o.error for o in serial]
    seed_kernel_cache(folders['kernels'])
    log, preload = worker_home / 'opened.txt', worker_home / 'audit_open.py'
    preload.write_text(AUDIT.format(log=str(log)))
    scheduler_file = tmp_path / 'scheduler.json'
    env = dict(os.environ, HOME=str(worker_home), TMPDIR=str(folders['tmp']), PYTHONPATH=f'{REPO}:{REPO / "fmu_src"}',
               FLEXMBS_CACHE_DIR=str(folders['kernels']), FLEXDESIGN_BUILD_DIR=str(folders['build']))
    env.pop('XDG_CACHE_HOME', None)
    with open(tmp_path / 'scheduler.log', 'w') as scheduler_log, open(worker_home / 'worker.log', 'w') as worker_log:
        scheduler = subprocess.Popen([sys.executable, '-m', 'dask', 'scheduler', '--port', '0', '--no-dashboard',
                                      '--scheduler-file', str(scheduler_file)], cwd=tmp_path, stdout=scheduler_log,
                                     stderr=subprocess.STDOUT)
        worker = None
        try:
            t0 = time.monotonic()
            while not scheduler_file.is_file() and time.monotonic() - t0 < START_TIMEOUT:
                time.sleep(0.2)
            worker = subprocess.Popen([sys.executable, '-m', 'dask', 'worker', '--scheduler-file', str(scheduler_file),
                                       '--nworkers', '1', '--nthreads', '1', '--no-dashboard', '--preload', str(preload)],
                                      cwd=folders['cwd'], env=env, stdout=worker_log, stderr=subprocess.STDOUT)
            address = json.loads(scheduler_file.read_text())['address']
            from distributed import Client
            with Client(address) as probe:
                probe.wait_for_workers(1, timeout=START_TIMEOUT)
            runner = DaskRunner(address)
            try:
                t0 = time.perf_counter()
                parallel = runner.map(reqs, report=None)
                print(f'2 requests on the separate worker: {time.perf_counter() - t0:.1f} s')
            finally:
                runner.close()
        finally:
            for process in (worker, scheduler):
                if process is not None:
                    process.terminate()
                    process.wait(timeout=60)
    assert all(o.error is None for o in parallel), [o.error for o in parallel] + [(worker_home / 'worker.log').read_text()[-3000:]]
    for a, b in zip(serial, parallel):
        assert a.evaluation.labels == b.evaluation.labels and a.evaluation.mass == b.evaluation.mass
        assert np.array_equal(a.evaluation.mass_grad, b.evaluation.mass_grad)
        assert np.array_equal(a.evaluation.ks, b.evaluation.ks)
        assert np.array_equal(a.evaluation.ks_grad, b.evaluation.ks_grad)
    assert not np.array_equal(serial[0].evaluation.ks, serial[1].evaluation.ks)      # the winter case differs

    opened = set(log.read_text().splitlines())
    # the code it imports (Python sources, and the package metadata an editable install keeps in the tree)
    code = lambda p: Path(p).suffix in ('.py', '.pyc') or any(part.endswith(('.egg-info', '.dist-info'))
                                                            for part in Path(p).parts)
    forbidden = sorted(p for p in opened if (under(p, REPO) and not code(p))
                       or under(p, build_folder()) or under(p, kernel_loader.cache_base()) or under(p, client))
    assert forbidden == [], forbidden
    tasks = folders['build'] / 'tasks'
    wanted = {tasks / f'content-{p.sha256[:16]}' / p.name for p in (*reqs[0].fmus, reqs[0].scene, reqs[1].case)}
    assert wanted <= {Path(p) for p in opened}
    assert any(under(p, folders['tmp']) and p.endswith('modelDescription.xml') for p in opened)   # FMUs unpacked there


def test_engine_differences_name_what_differs():
    from driver.runner import engine, engine_differences
    here = engine()
    there = {'versions': dict(here['versions'], numpy='1.0.0'),
             'sources': dict(here['sources'], **{'flexmbs/scene.py': '0' * 64, 'driver/extra.py': '1' * 64})}
    del there['sources']['driver/runner.py']
    assert engine_differences(here, here) == []
    assert engine_differences(here, there) == [f"numpy 1.0.0 there, {here['versions']['numpy']} here",
                                               'driver/extra.py only there', 'driver/runner.py missing there',
                                               'flexmbs/scene.py differs']

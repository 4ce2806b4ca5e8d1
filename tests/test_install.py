"""flexdesign as a user installs it: a wheel (`pip wheel --no-deps` of this checkout) installed into a fresh
`python -m venv` (the dependencies come from the test's own environment's site-packages), every command run
from another directory, with no PYTHONPATH and the FMUs built into a build folder of their own.

The installed package must not need the checkout: its modules, the shipped scenes and the FMU wrapper
sources are found inside the venv (package data), the FMUs go to FLEXDESIGN_BUILD_DIR, and the outputs
to the working directory.  Also: `--help` and argument errors of every command import no kernels, and a
build names what it lacks (g++, a shared libpython) in one message, before building anything.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from driver.build_fmus import BuildError, apply_patch, missing_prerequisites, shipped

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ('simulate', 'cosim', 'optimize', 'study', 'build')
LIGHT = "import sys; from driver.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass\n" \
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'flexmbs', 'hydraulics', " \
        "'fmu_common', 'pythonfmu')))"


@pytest.fixture(scope='module')
def venv(tmp_path_factory):
    """(python of a fresh venv with the wheel of this checkout installed, a working directory outside the
    checkout, the environment of a user: no PYTHONPATH, a build folder of its own)."""
    tmp = tmp_path_factory.mktemp('install')
    source = tmp / 'source'                       # the checkout's files as a clone has them (no build/, no caches)
    files = subprocess.run(['git', '-C', str(ROOT), 'ls-files', '--cached', '--others', '--exclude-standard', '-z'],
                           check=True, capture_output=True, text=True).stdout.split('\0')
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '-q', '-w', str(tmp / 'wheel'), str(source)],
                   check=True, capture_output=True, cwd=tmp)
    subprocess.run([sys.executable, '-m', 'venv', str(tmp / 'venv')], check=True)
    python = tmp / 'venv' / 'bin' / 'python'
    # the dependencies come from this test's own environment, which may itself be a venv (.ci/run): its
    # site-packages on the new venv's path, as a path line (the .pth files there, the checkout's editable
    # install among them, are not processed)
    site = subprocess.run([str(python), '-c', 'import sysconfig; print(sysconfig.get_paths()["purelib"])'],
                          check=True, capture_output=True, text=True).stdout.strip()
    parent = {sysconfig.get_paths()[key] for key in ('purelib', 'platlib')}
    Path(site, '_dependencies_of_the_test_environment.pth').write_text('\n'.join(sorted(parent)) + '\n')
    wheel = next((tmp / 'wheel').glob('flexdesign-*.whl'))
    subprocess.run([str(python), '-m', 'pip', 'install', '-q', '--no-deps', '--ignore-installed', str(wheel)],
                   check=True, capture_output=True)     # --ignore-installed: a system-wide flexdesign stays shadowed
    cwd = tmp / 'work'
    cwd.mkdir()
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env['FLEXDESIGN_BUILD_DIR'] = str(tmp / 'fmus')
    return python, cwd, env


def run(venv, *args, **kwargs):
    python, cwd, env = venv
    return subprocess.run([str(python), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=1200,
                          **kwargs)


def short_lever(folder):
    """The shipped lever_cylinder scene run for 40 ms, as a user's scene file outside the checkout."""
    text = (shipped('models') / 'lever_cylinder.toml').read_text()
    assert 'end_time = 1.0 ' in text
    path = folder / 'short_lever.toml'
    path.write_text(text.replace('end_time = 1.0 ', 'end_time = 0.04'))
    return path


def test_the_installed_package_is_the_venv_s(venv):
    """Every module and shipped folder comes from the venv, none from the checkout."""
    out = run(venv, '-c', "import driver, flexmbs, hydraulics, fmu_common, mechanism_fmu\n"
                          "from fmu_common import fmi_xml, fmu_boundary, kernel_loader, progress\n"
                          "from driver.build_fmus import shipped\n"
                          "for m in (driver, flexmbs, hydraulics, fmu_common, fmi_xml, fmu_boundary, kernel_loader,\n"
                          "          progress, mechanism_fmu):\n"
                          "    print(m.__file__)\n"
                          "print(shipped('models')); print(shipped('fmu_wrapper'))")
    assert out.returncode == 0, out.stderr
    venv_root = venv[0].parent.parent
    for line in out.stdout.split():
        assert Path(line).is_relative_to(venv_root), line
    assert len(list(Path(out.stdout.split()[-2]).glob('*.toml'))) >= 8


@pytest.mark.parametrize('argv', [['--help'], *[[c, '--help'] for c in COMMANDS], ['optimize', '--max-iter', 'x'],
                                  ['simulate'], ['nonsense']])
def test_help_and_argument_errors_import_no_kernels(venv, argv):
    out = run(venv, '-c', LIGHT.format(argv=argv))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == '[]'
    assert ('usage:' in out.stdout + out.stderr) or argv[-1] == '--help'


def test_every_command_runs_from_another_directory(venv):
    """build, simulate, cosim, optimize and study of the installed package, in a working directory outside the
    checkout; the FMUs go to FLEXDESIGN_BUILD_DIR, the outputs where --out says."""
    python, cwd, env = venv
    scene = short_lever(cwd)
    fmus = Path(env['FLEXDESIGN_BUILD_DIR'])
    build = run(venv, '-m', 'driver', 'build', '--ndir', '3', '--scene', str(scene))
    assert build.returncode == 0, build.stderr[-3000:]
    assert 'building' in build.stdout and str(ROOT) not in build.stdout
    assert (fmus / 'HydraulicCylinder.fmu').is_file() and (fmus / 'FlexibleMechanism.fmu').is_file()
    commands = {
        'simulate': ['simulate', 'flexible_pendulum', '--end-time', '0.02', '--no-plot', '--out', 'sim'],
        'cosim': ['cosim', '--scene', str(scene), '--end-time', '0.02', '--directions', '0', '--no-plot',
                  '--out', 'cosim'],
        'optimize': ['optimize', str(scene), '--max-iter', '1', '--no-plot', '--out', 'opt'],
        'study': ['study', str(scene), '--samples', '1', '--workers', '0', '--end-time', '0.02', '--no-plot',
                  '--out', 'study'],
    }
    for name, args in commands.items():
        out = run(venv, '-m', 'driver', *args)
        assert out.returncode == 0, f'{name}: {out.stderr[-3000:]}'
    assert (cwd / 'sim' / 'flexible_pendulum.csv').is_file()
    assert (cwd / 'cosim' / 'lever_cylinder.ssp').is_file()
    assert (cwd / 'opt' / 'history.csv').is_file() and (cwd / 'study' / 'study.csv').is_file()
    assert list((fmus / 'scenes').glob('short_lever-*/FlexibleMechanism.fmu'))
    assert not (cwd / 'build').exists()


def test_the_flexdesign_script_is_the_driver(venv):
    script = venv[0].parent / 'flexdesign'
    out = subprocess.run([str(script), '--help'], cwd=venv[1], env=venv[2], capture_output=True, text=True)
    assert out.returncode == 0 and 'optimize' in out.stdout


def test_missing_prerequisites_are_named_with_how_to_get_them():
    """g++ and a shared libpython, both in one message; none missing on this machine."""
    config = dict(sysconfig.get_config_vars(), Py_ENABLE_SHARED=0)
    missing = missing_prerequisites(which=lambda name: None, config=config)
    assert len(missing) == 2
    assert 'g++' in missing[0] and 'apt-get install g++' in missing[0]
    assert 'shared libpython' in missing[1] and '--enable-shared' in missing[1]
    assert missing_prerequisites() == []


def test_the_wrapper_patch_is_applied_without_the_patch_binary_and_checked(tmp_path):
    """The Python patch gives the patched sources (every hunk marks itself `flexdesign patch`); a source that
    does not match a hunk's context is refused, never patched at another place."""
    wrapper = shipped('fmu_wrapper')
    patch = (wrapper / 'pythonfmu-0.7.0-flexdesign.patch').read_text()
    work = tmp_path / 'w'
    shutil.copytree(wrapper / 'pythonfmu-0.7.0', work)
    apply_patch(patch, work)
    for name in ('PySlaveInstance.cpp', 'PyState.hpp', 'fmi2.cpp'):
        original = (wrapper / 'pythonfmu-0.7.0' / 'src' / 'pythonfmu' / name).read_text()
        patched = (work / 'src' / 'pythonfmu' / name).read_text()
        assert 'flexdesign patch' in patched and 'flexdesign patch' not in original
    added = sum(1 for line in patch.splitlines() if line.startswith('+') and not line.startswith('+++'))
    removed = sum(1 for line in patch.splitlines() if line.startswith('-') and not line.startswith('---'))
    lines = lambda folder: sum(len(p.read_text().splitlines()) for p in (folder / 'src' / 'pythonfmu').iterdir())
    assert lines(work) - lines(wrapper / 'pythonfmu-0.7.0') == added - removed
    with pytest.raises(BuildError, match='does not match'):
        apply_patch(patch, work)                           # already patched: the context differs

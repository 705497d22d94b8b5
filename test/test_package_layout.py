"""Install layout: `ros2 run impedance_learning <exe>` works after `pip install .` and after `colcon build`.

`ros2 run` finds the prefix of a package through the ament index on
AMENT_PREFIX_PATH and runs the executable file `<prefix>/lib/<package>/<exe>`
(ros2run.api.get_executable_path). Both installs are made from a copy of this
working tree, into temporary directories, with nothing activated.
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'impedance_learning'
MARKER = Path('share/ament_index/resource_index/packages') / PACKAGE
PYTHON_LIB = Path('lib') / f'python{sys.version_info.major}.{sys.version_info.minor}' / 'site-packages'
# Added to the copies only: proves that config files added later get installed.
PROBES = ('config/zz_layout_probe.yaml', 'config/zz_layout_probe.urdf', 'config/scenarios/zz_layout_probe.yaml')
# Top-level entries of the working tree that are not sources.
NOT_SOURCES = {'.git', '.venv', '.pytest_cache', 'build', 'install', 'log', 'runs', 'bags'}


def _copy_sources(destination: Path) -> Path:
    """Copy the working tree (sources only) to destination, add the config probes, return it."""

    def ignore(directory, names):
        top = Path(directory) == REPO
        return {n for n in names if (top and n in NOT_SOURCES) or n == '__pycache__' or n.endswith('.egg-info')}

    shutil.copytree(REPO, destination, ignore=ignore)
    for probe in PROBES:
        (destination / probe).parent.mkdir(parents=True, exist_ok=True)
        (destination / probe).write_text('# layout probe\n')
    return destination


def _bare_env(**extra: str) -> dict[str, str]:
    """Return this environment with nothing activated: no venv, ROS or colcon variables, a system PATH."""
    env = {
        k: v for k, v in os.environ.items()
        if k not in {'VIRTUAL_ENV', 'PYTHONPATH', 'PYTHONHOME', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH',
                     'CMAKE_PREFIX_PATH', 'PYTHONDONTWRITEBYTECODE'}
        and not k.startswith('COLCON_')
    }
    env['PATH'] = '/usr/bin:/bin'
    env.update(extra)
    return env


def _run(cmd, *, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """Run cmd, capturing its output; fail the test with that output if it exits non-zero."""
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kwargs)
    assert done.returncode == 0, (
        f'{cmd} exited {done.returncode}\n--- stdout\n{done.stdout[-4000:]}\n--- stderr\n{done.stderr[-4000:]}')
    return done


def _console_scripts(site_packages: Path) -> list[str]:
    """Return the console script names that the install in site_packages declares."""
    (dist,) = [d for d in importlib.metadata.distributions(path=[str(site_packages)])
               if d.metadata['Name'].replace('-', '_') == PACKAGE]
    names = sorted(ep.name for ep in dist.entry_points if ep.group == 'console_scripts')
    assert 'impedance_cell' in names
    return names


def _ros2_run_resolve(prefix_path: str | Path, executable: str, monkeypatch) -> Path | None:
    """Resolve executable of PACKAGE as ros2run.api.get_executable_path does, with AMENT_PREFIX_PATH=prefix_path."""
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix_path))
    base = Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE
    matches = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        matches += [Path(dirpath, f) for f in sorted(filenames)
                    if f == executable and os.access(os.path.join(dirpath, f), os.X_OK)]
    assert len(matches) <= 1, f'ros2 run would refuse: several executables {matches}'
    return matches[0] if matches else None


# --- (b) `pip install .` into a venv -------------------------------------------------------------


@pytest.fixture(scope='module')
def pip_venv(tmp_path_factory) -> Path:
    """Return a fresh venv into which a copy of the sources was `pip install`ed (no deps: they live in .venv)."""
    tmp = tmp_path_factory.mktemp('pip')
    source = _copy_sources(tmp / 'src')
    venv = tmp / 'venv'
    env = _bare_env()
    _run([sys.executable, '-m', 'venv', '--without-pip', venv], env=env)
    # This venv's pip, run for the new venv's interpreter: a plain (not editable) `pip install .`.
    _run([sys.executable, '-m', 'pip', '--python', venv / 'bin' / 'python', 'install', '--no-deps',
          '--disable-pip-version-check', '--quiet', '.'], cwd=source, env=env)
    # Let the new venv import the dependencies installed in this one, after its own site-packages.
    deps = sysconfig.get_paths()['purelib']
    (venv / PYTHON_LIB / 'zz_test_deps.pth').write_text(f'import site; site.addsitedir({deps!r})\n')
    return venv


def test_pip_install_marks_venv_in_ament_index(pip_venv):
    """`pip install .` puts the ament index marker and package.xml under the venv prefix."""
    assert (pip_venv / MARKER).is_file()
    assert (pip_venv / 'share' / PACKAGE / 'package.xml').is_file()


def test_pip_install_ships_config(pip_venv):
    """`pip install .` installs config/*.yaml, *.urdf and config/scenarios/*.yaml, globbed at build time."""
    for probe in PROBES:
        assert (pip_venv / 'share' / PACKAGE / probe).is_file(), probe


def test_pip_install_installs_all_python_packages(pip_venv):
    """`pip install .` installs every package of the source tree (impedance_learning and each of its rooms,
    sim_node), but not test."""
    site = pip_venv / PYTHON_LIB
    packages = sorted(str(p.parent.relative_to(REPO)) for top in ('impedance_learning', 'sim_node')
                      for p in (REPO / top).rglob('__init__.py'))
    assert len(packages) >= 9, packages
    for package in packages:
        assert (site / package / '__init__.py').is_file(), package
    assert not (site / 'test').exists()


def test_the_console_scripts_are_the_executables_listed_once(pip_venv):
    """The installed console scripts are exactly impedance_learning/executables.py's nodes and commands."""
    import runpy

    listed = runpy.run_path(str(REPO / PACKAGE / 'executables.py'))
    assert _console_scripts(pip_venv / PYTHON_LIB) == sorted([*listed['NODES'], *listed['COMMANDS']])


def test_pip_install_has_executable_in_lib_for_every_console_script(pip_venv):
    """`pip install .` gives every console script an executable <venv>/lib/impedance_learning/<exe>."""
    for name in _console_scripts(pip_venv / PYTHON_LIB):
        launcher = pip_venv / 'lib' / PACKAGE / name
        assert launcher.is_file() and os.access(launcher, os.X_OK), launcher


def test_pip_install_executable_runs_with_the_venv_python_unactivated(pip_venv, tmp_path):
    """<venv>/lib/impedance_learning/impedance_cell --help exits 0 from a system PATH, importing the venv's copy."""
    done = _run([pip_venv / 'lib' / PACKAGE / 'impedance_cell', '--help'],
                cwd=tmp_path, env=_bare_env(PYTHONVERBOSE='1'), timeout=60)
    assert 'usage: impedance_cell' in done.stdout
    # The module came from the new venv's site-packages, so its interpreter was the new venv's Python.
    assert str(pip_venv / PYTHON_LIB / PACKAGE / 'cell' / 'cli.py') in done.stderr


def test_pip_installed_package_finds_its_installed_config(pip_venv, tmp_path):
    """Away from the source tree, the installed package loads the paper scenario from <venv>/share."""
    code = ('from impedance_learning.share import config_dir; from impedance_learning.experiment import scenario as s; '
            'print(config_dir()); print(s.load("paper").source)')
    done = _run([pip_venv / 'bin' / 'python', '-c', code], cwd=tmp_path, env=_bare_env(), timeout=60)
    share = pip_venv / 'share' / PACKAGE / 'config'
    assert done.stdout.split() == [str(share), str(share / 'scenarios' / 'paper.yaml')]


def test_ros2_run_resolves_pip_installed_executable(pip_venv, monkeypatch, tmp_path):
    """With AMENT_PREFIX_PATH=<venv>, ros2 run's lookup finds impedance_cell in the venv, and it runs."""
    path = _ros2_run_resolve(pip_venv, 'impedance_cell', monkeypatch)
    assert path == pip_venv / 'lib' / PACKAGE / 'impedance_cell'
    _run([path, '--help'], cwd=tmp_path, env=_bare_env(), timeout=60)


# --- (a) `colcon build` of a workspace --------------------------------------------------------------


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    """Return the install base of a `colcon build` (this venv's colcon) of a workspace holding a copy of the sources."""
    colcon = Path(sys.executable).parent / 'colcon'
    assert colcon.is_file(), f'no colcon beside {sys.executable}: install requirements.txt (scripts/setup_venv.sh)'
    tmp = tmp_path_factory.mktemp('colcon')
    _copy_sources(tmp / 'src' / PACKAGE)
    env = _bare_env(COLCON_HOME=str(tmp / 'colcon_home'))
    _run([colcon, '--log-base', tmp / 'log', 'build', '--base-paths', tmp / 'src', '--build-base', tmp / 'build',
          '--install-base', tmp / 'install', '--event-handlers', 'console_direct-'], cwd=tmp, env=env)
    return tmp / 'install'


def _colcon_env(install: Path) -> dict[str, str]:
    """Return the environment that sourcing install/local_setup.sh gives on top of a bare one."""
    done = _run(['/bin/sh', '-c', f'. "{install}/local_setup.sh" && env -0'], env=_bare_env(), timeout=60)
    return dict(item.split('=', 1) for item in done.stdout.split('\0') if '=' in item)


def test_colcon_build_marks_package_in_ament_index(colcon_install):
    """`colcon build` installs the ament index marker and share/impedance_learning/package.xml."""
    prefix = colcon_install / PACKAGE
    assert (prefix / MARKER).is_file()
    assert (prefix / 'share' / PACKAGE / 'package.xml').is_file()


def test_colcon_build_ships_config(colcon_install):
    """`colcon build` installs config/*.yaml, *.urdf and config/scenarios/*.yaml into share/impedance_learning."""
    for probe in PROBES:
        assert (colcon_install / PACKAGE / 'share' / PACKAGE / probe).is_file(), probe


def test_colcon_build_has_executable_in_lib_for_every_console_script(colcon_install):
    """`colcon build` puts every console script, executable, in install/impedance_learning/lib/impedance_learning."""
    prefix = colcon_install / PACKAGE
    for name in _console_scripts(prefix / PYTHON_LIB):
        executable = prefix / 'lib' / PACKAGE / name
        assert executable.is_file() and os.access(executable, os.X_OK), executable


def test_colcon_build_executable_runs_in_sourced_workspace(colcon_install, tmp_path):
    """After sourcing local_setup.sh, lib/impedance_learning/impedance_cell --help exits 0 using the install space."""
    env = _colcon_env(colcon_install)
    site = colcon_install / PACKAGE / PYTHON_LIB
    assert str(site) in env.get('PYTHONPATH', '').split(os.pathsep)
    env['PYTHONVERBOSE'] = '1'
    done = _run([colcon_install / PACKAGE / 'lib' / PACKAGE / 'impedance_cell', '--help'],
                cwd=tmp_path, env=env, timeout=60)
    assert 'usage: impedance_cell' in done.stdout
    assert str(site / PACKAGE / 'cell' / 'cli.py') in done.stderr


def test_ros2_run_resolves_colcon_installed_executable(colcon_install, monkeypatch):
    """With the AMENT_PREFIX_PATH that local_setup.sh sets, ros2 run's lookup finds impedance_cell."""
    ament_prefix_path = _colcon_env(colcon_install)['AMENT_PREFIX_PATH']
    assert str(colcon_install / PACKAGE) in ament_prefix_path.split(os.pathsep)
    path = _ros2_run_resolve(ament_prefix_path, 'impedance_cell', monkeypatch)
    assert path == colcon_install / PACKAGE / 'lib' / PACKAGE / 'impedance_cell'

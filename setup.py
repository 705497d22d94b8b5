"""Packaging of impedance_learning (ROS 2 ament_python).

``ros2 run impedance_learning <exe>`` runs ``<prefix>/lib/impedance_learning/<exe>``,
where ``<prefix>`` is the entry of AMENT_PREFIX_PATH that holds
``share/ament_index/resource_index/packages/impedance_learning``. Both ways of
installing this package produce that layout:

* ``colcon build`` runs ``setup.py install``; setup.cfg's ``install_scripts``
  puts the console scripts in ``<prefix>/lib/impedance_learning``.
* ``pip install .`` builds a wheel, and a wheel has no room for
  ``install_scripts``: pip always writes console scripts to ``<prefix>/bin``.
  So when a wheel is built (and only then), ``_ship_ros2_run_launchers`` adds
  one launcher per console script as a data file for
  ``<prefix>/lib/impedance_learning``. pip installs a wheel's data files under
  the prefix and keeps their executable bit, but rewrites the shebang of
  ``.data/scripts`` only, so the launcher is a /bin/sh script that execs the
  console script pip wrote in ``<prefix>/bin`` (whose shebang names the Python
  pip installed into: the venv's, activated or not).
"""

import os
import runpy
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'impedance_learning'

# The executables, 'name = module:function' (ros2 run <pkg> <name>), from the one list of them:
# impedance_learning/executables.py, read as a file (it imports only the standard library; the package's dependencies need
# not be installed to build it). The nodes start through impedance_learning/ros/entry.py, which holds
# SIGINT and SIGTERM back while their modules import.
_HERE = os.path.dirname(os.path.abspath(__file__))
CONSOLE_SCRIPTS = runpy.run_path(os.path.join(_HERE, PACKAGE, 'executables.py'))['console_scripts']()

_LAUNCHER = """#!/bin/sh
# ros2 run launcher of '{name}', written by impedance_learning's setup.py into
# the wheel: pip puts console scripts in <prefix>/bin, ros2 run looks in
# <prefix>/lib/impedance_learning. Run the one pip wrote for this prefix.
here=$(dirname -- "$(readlink -f -- "$0")")
exec "$here/../../bin/{name}" "$@"
"""


def _data_files():
    """Return the data files; globs, so files added to config/ later are installed too."""
    share = 'share/' + PACKAGE
    entries = [
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (share, ['package.xml']),
        (share + '/config', sorted(glob('config/*.yaml') + glob('config/*.urdf') + glob('config/*.xml'))),
        (share + '/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
        (share + '/config/foxglove', sorted(glob('config/foxglove/*.json'))),
    ]
    # An entry with no files would only make an empty directory.
    return [(destination, files) for destination, files in entries if files]


def _ship_ros2_run_launchers(command_class):
    """Return command_class that, before building a wheel, adds lib/<pkg>/<exe> launchers."""

    class ShipRos2RunLaunchers(command_class):

        def run(self):
            destination = 'lib/' + PACKAGE
            if not any(d == destination for d, _ in self.distribution.data_files):
                build_temp = self.get_finalized_command('build').build_temp
                launcher_dir = os.path.join(build_temp, 'ros2_run_launchers')
                os.makedirs(launcher_dir, exist_ok=True)
                launchers = []
                for spec in CONSOLE_SCRIPTS:
                    name = spec.split('=', 1)[0].strip()
                    path = os.path.join(launcher_dir, name)
                    with open(path, 'w', encoding='utf-8') as f:
                        f.write(_LAUNCHER.format(name=name))
                    os.chmod(path, 0o755)  # the wheel keeps the mode, pip restores +x
                    launchers.append(path)
                # In place: install_data may already hold this very list.
                self.distribution.data_files.append((destination, launchers))
            super().run()

    ShipRos2RunLaunchers.__name__ = command_class.__name__
    return ShipRos2RunLaunchers


def _cmdclass():
    """Return the cmdclass: bdist_wheel ships the launchers, where a wheel can be built at all."""
    cmdclass = {}
    try:
        from setuptools.command.bdist_wheel import bdist_wheel  # setuptools >= 70.1
    except ImportError:
        try:
            from wheel.bdist_wheel import bdist_wheel
        except ImportError:
            bdist_wheel = None
    if bdist_wheel is not None:
        cmdclass['bdist_wheel'] = _ship_ros2_run_launchers(bdist_wheel)
    # Not editable_wheel: setuptools' editable wheels drop data_files altogether
    # (no ament marker, no package.xml), so `pip install -e .` cannot serve ros2 run.
    return cmdclass


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=_data_files(),
    # The real pins live in requirements.txt, the one place.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='impedance_learning maintainers',
    maintainer_email='impedance-learning@users.noreply.github.com',
    description='Contact-impedance learning cell for ROS 2 Jazzy.',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
    cmdclass=_cmdclass(),
)

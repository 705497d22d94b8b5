"""The package's executables, listed once.

``setup.py`` reads this file as it is (it imports nothing) to make the console scripts, which ``ros2 run``
finds in ``<prefix>/lib/impedance_learning/``; the orchestrator starts the nodes from them, and the tests
check both installs against it. A node executable runs ``main()`` of its module through
``impedance_learning.ros.entry``, which holds SIGINT and SIGTERM back while the module imports.
"""

PACKAGE = "impedance_learning"

# executable -> (module whose main() runs it, the node's default name)
NODES = {
    "sim_node": ("impedance_learning.nodes.sim", "sim"),
    "controller_node": ("impedance_learning.nodes.controller", "controller"),
    "learner_node": ("impedance_learning.nodes.learner", "learner"),
    "env_id_node": ("impedance_learning.nodes.env_id", "env_id"),
    "recorder": ("impedance_learning.nodes.recorder", "recorder"),
}

# executable -> entry point of a command that is not a node
COMMANDS = {
    "impedance_cell": "impedance_learning.cell.cli:main",
}


def console_scripts() -> list[str]:
    """setuptools' console_scripts: 'name = module:function'."""
    return ([f"{name} = {target}" for name, target in COMMANDS.items()]
            + [f"{name} = impedance_learning.ros.entry:{name}" for name in NODES])

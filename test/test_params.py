"""impedance_learning/params.py: what run_node sets up in a node process before the node is built."""

import os
import subprocess
import sys
import textwrap

from impedance_learning import dds

# A factory that reports the process settings and stops as Ctrl-C would, inside run_node.
CHILD = textwrap.dedent("""
    import os, sys
    from impedance_learning.params import run_node

    def factory():
        print(os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE"), os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"),
              flush=True)
        raise KeyboardInterrupt

    sys.exit(run_node(factory, "params_probe", args=[]))
""")


def test_run_node_sets_the_dds_settings_before_the_node_is_built(tmp_path):
    """Before the node is built (and before rclpy.init, which reads them): the publication mode is
    synchronous and the cell's profile file is set; Ctrl-C then gives exit code 0."""
    env = {k: v for k, v in os.environ.items()
           if k not in (dds.PUBLICATION_MODE_VAR, dds.PROFILES_VAR, "FASTDDS_DEFAULT_PROFILES_FILE")}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    mode, profiles = out.stdout.split()
    assert mode == "SYNCHRONOUS"
    assert profiles.endswith(os.path.join("config", "fastdds_profiles.xml")) and os.path.isfile(profiles)

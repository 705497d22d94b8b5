"""The shipped Foxglove layout, ``config/foxglove/cell.json``, generated here (foxglove-sdk's ``foxglove.layouts``).

``python -m impedance_learning.cell.layout --write`` rewrites it; ``--check`` exits 1 if the file differs
from what this module gives (test_layout.py checks the same, and that every message path names a topic of
ros/interfaces.py and fields its type has). Panels: the 3D view (the URDF from ``/robot_description``
posed by ``/tf`` of ``impedance_cell view``, and ``/cell/markers``: the surface or crank, X_d and the
virtual X_d), the force F_c against F_d (``/controller/force_reference``) with env_id's estimate F_c-hat, E_e, M^-1(2,2) of the impedance, the
end-effector against X_d in x and y, and the trials table.
"""

from __future__ import annotations

import sys
from pathlib import Path

from impedance_learning.share import config_dir

LAYOUT_FILE = Path("foxglove") / "cell.json"

# (title, [(message path, label)]): the plots; each path is <topic>.<field>... as Foxglove writes it
PLOTS = (
    ("F_c against F_d, and F_c-hat, in world y (the surface's normal) and x [N]",
     [("/ft_sensor/wrench.wrench.force.y", "F_c y (measured)"), ("/controller/force_reference.wrench.force.y", "F_d y"),
      ("/env_id/force_estimate.wrench.force.y", "F_c-hat y (EIN)"), ("/ft_sensor/wrench.wrench.force.x", "F_c x"),
      ("/controller/force_reference.wrench.force.x", "F_d x")]),
    ("E_e (identification error)", [("/env_id/identification_error.data", "E_e")]),
    ("M^-1(2,2) of the impedance", [("/controller/impedance.data[11]", "M^-1(2,2)")]),
    ("tracking: end-effector against X_d [m]",
     [("/ee_pose.pose.position.x", "x"), ("/controller/reference.pose.position.x", "X_d x"),
      ("/ee_pose.pose.position.y", "y"), ("/controller/reference.pose.position.y", "X_d y")]),
)
TRIALS_PATH = "/controller/trials"
MARKERS_TOPIC = "/cell/markers"
DESCRIPTION_TOPIC = "/robot_description"
FIXED_FRAME = "world"


def message_paths() -> list[str]:
    """Every message path the layout names (what test_layout.py checks against the interfaces)."""
    return [p for _, series in PLOTS for p, _ in series] + [TRIALS_PATH, MARKERS_TOPIC, DESCRIPTION_TOPIC]


def layout():
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as L

    three_d = L.ThreeDeePanel(title="the cell", config=L.ThreeDeeConfig(
        fixed_frame=FIXED_FRAME, follow_tf=FIXED_FRAME,
        topics={MARKERS_TOPIC: L.BaseRendererRosMarkerTopicSettings(visible=True)},
        layers={"arm": L.BaseRendererUrdfLayerSettings(
            layer_id="foxglove.Urdf", label="arm (URDF)", instance_id="arm", source_type="topic",
            topic=DESCRIPTION_TOPIC, control_mode="transforms", visible=True)}))
    plots = [L.SplitItem(content=L.PlotPanel(title=title, config=L.PlotConfig(
        paths=[L.PlotSeries(value=path, label=label, enabled=True) for path, label in series], show_legend=True)))
        for title, series in PLOTS]
    trials = L.SplitItem(content=L.TablePanel(title="trials", config=L.TableConfig(topic_path=TRIALS_PATH)))
    return L.Layout(content=L.SplitContainer(direction="row", items=[
        L.SplitItem(proportion=1.2, content=three_d),
        L.SplitItem(proportion=1, content=L.SplitContainer(direction="column", items=plots + [trials]))]))


def layout_json() -> str:
    import json

    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m impedance_learning.cell.layout", description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"rewrite config/{LAYOUT_FILE}")
    ap.add_argument("--check", action="store_true", help="exit 1 if the file differs")
    a = ap.parse_args(argv)
    path = config_dir() / LAYOUT_FILE
    text = layout_json()
    if a.write:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote: {path}")
        return 0
    if a.check:
        same = path.is_file() and path.read_text() == text
        print(f"{path}: {'as generated' if same else 'differs from what cell/layout.py gives (--write)'}")
        return 0 if same else 1
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

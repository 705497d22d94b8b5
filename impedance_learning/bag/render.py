"""``impedance_cell render BAG OUT.png``: draw the cell's ``/cell/markers`` from a bag, as Foxglove's 3D
panel shows them from above (for a picture where no viewer is at hand).

One panel per chosen time (``--times``, seconds of sim time; default: the middle of each phase found in
``/controller/phase``); each shows the markers of the nearest ``/cell/markers`` message: links, joints,
environment, end-effector, X_d and the virtual X_d, with the end-effector's path from ``/ee_pose`` over
the preceding second.
"""

from __future__ import annotations

from pathlib import Path

from .reader import BagReadError, read_bag

MARKERS = "/cell/markers"


def _decode(type_name: str, data: bytes):
    from rclpy.serialization import deserialize_message

    from impedance_learning.ros import interfaces

    return deserialize_message(data, interfaces.message_class(type_name))


def render(bag: Path, out: Path, times: list[float] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info, msgs = read_bag(bag)
    if MARKERS not in info:
        raise BagReadError(f"{bag}: no {MARKERS} in the bag (recorded on the node graph?)")
    markers = [(t, _decode(info[MARKERS][0], d)) for t, tp, d in msgs if tp == MARKERS]
    poses = [(t, _decode(info["/ee_pose"][0], d).pose.position) for t, tp, d in msgs if tp == "/ee_pose"]
    if times is None:
        phases = [(t, _decode("std_msgs/msg/String", d).data) for t, tp, d in msgs if tp == "/controller/phase"]
        ends = [t for t, _ in phases[1:]] + [markers[-1][0]]
        times = [0.5e-9 * (a + b) for (a, name), b in zip(phases, ends) if name != "done"] or [markers[-1][0] * 1e-9]
    fig, axes = plt.subplots(1, len(times), figsize=(4.2 * len(times), 4.4), squeeze=False)
    for ax, t in zip(axes[0], times):
        log_time, arr = min(markers, key=lambda m: abs(m[0] - t * 1e9))
        trail = [(p.x, p.y) for tt, p in poses if log_time - 1e9 <= tt <= log_time]
        if trail:
            ax.plot(*zip(*trail), color="0.75", lw=1, label="end-point, last 1 s")
        for m in arr.markers:
            if m.action != 0:
                continue
            color = (m.color.r, m.color.g, m.color.b)
            xs, ys = [p.x for p in m.points], [p.y for p in m.points]
            if m.type == 4:  # LINE_STRIP
                ax.plot(xs, ys, color=color, lw=4 if m.id == 0 else 1.5)
            elif m.type == 5:  # LINE_LIST, per-point colours
                for i in range(0, len(m.points) - 1, 2):
                    c = m.colors[i] if m.colors else m.color
                    ax.plot(xs[i:i + 2], ys[i:i + 2], color=(c.r, c.g, c.b), lw=2)
            elif m.type == 7:  # SPHERE_LIST
                ax.scatter(xs, ys, s=60, color=color, zorder=3)
            elif m.type == 2:  # SPHERE
                label = {3: "end-effector", 4: "X_d", 5: "virtual X_d", 6: "crank handle"}.get(m.id)
                ax.scatter([m.pose.position.x], [m.pose.position.y], s=40, color=color, zorder=4, label=label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.08)
        ax.grid(alpha=0.3)
        ax.set_title(f"t = {log_time * 1e-9:.2f} s")
        ax.set_xlabel("x [m]")
    axes[0][0].set_ylabel("y [m]")
    axes[0][-1].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"/cell/markers of {Path(bag).name}")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out

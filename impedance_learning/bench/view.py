"""Does a Foxglove viewer slow a lockstep cell? (``python -m impedance_learning.bench.view``)

Lockstep runs of one scenario (default ``smoke``, ``run --no-record``) in rounds, alternated: alone, and with
``impedance_cell view`` serving the cell to a client subscribed to every channel it advertises (a WebSocket
client of Foxglove's protocol that takes every message, as Foxglove's app does with every panel open); with
``--also ARGS``, a further variant of the view in each round.
Prints each run's real-time factor and the medians; beside them, the same-run reference (the fixed Python
workload before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import impedance_learning  # noqa: F401  (first: the package's numeric kernels, portable.py)

SUBPROTOCOL = "foxglove.sdk.v1"


class Subscriber:
    """A client of the view that subscribes to every advertised channel and counts what it receives."""

    def __init__(self, port: int, topics: set[str] | None = None):
        self.port, self.topics, self.messages, self.bytes = port, topics, 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        from tornado.ioloop import IOLoop

        IOLoop().run_sync(self._go)

    async def _go(self) -> None:
        import asyncio

        from tornado.websocket import websocket_connect

        for _ in range(100):  # the view starts listening a moment after it starts
            try:
                conn = await websocket_connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL])
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            return
        next_id = 0
        while not self._stop.is_set():
            try:
                frame = await asyncio.wait_for(conn.read_message(), 0.2)
            except asyncio.TimeoutError:
                continue
            if frame is None:
                return
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    subs = [{"id": next_id + i, "channelId": c["id"]} for i, c in enumerate(
                        c for c in op["channels"] if self.topics is None or c["topic"] in self.topics)]
                    next_id += len(subs)
                    await conn.write_message(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                self.messages += 1
                self.bytes += len(frame)
        conn.close()


def layout_topics() -> set[str]:
    """The topics the shipped layout (config/foxglove/cell.json) names, and /tf (its 3D panel's frames)."""
    import re

    text = (Path(__file__).resolve().parents[2] / "config" / "foxglove" / "cell.json").read_text()
    return set(re.findall(r'"(/[a-z_/]+)', text)) | {"/tf"}


def one_run(scenario: str, out: Path, port: int | None, view_args: list[str] = (),
            topics: set[str] | None = None) -> dict:
    """A lockstep run (the CLI) in this process's ROS domain, with the view (given ``view_args``) and a
    subscriber (of ``topics``, default every channel) if ``port``."""
    cli = [sys.executable, "-m", "impedance_learning.cell.cli"]
    view = sub = None
    if port is not None:
        view = subprocess.Popen(cli + ["view", "--port", str(port), "--wait", "120", *view_args],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sub = Subscriber(port, topics)
        sub.start()
    try:
        done = subprocess.run(cli + ["run", "--scenario", scenario, "--no-record", "--quiet", "--out", str(out)],
                              capture_output=True, text=True, timeout=1800)
    finally:
        if view is not None:
            view.send_signal(2)
            view.wait(timeout=30)
            sub.stop()
    run = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    return {"exit": done.returncode, "factor": run.get("real_time_factor"),
            "received": None if sub is None else (sub.messages, sub.bytes)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m impedance_learning.bench.view", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="smoke")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--port", type=int, default=18765)
    ap.add_argument("--also", action="append", default=[], metavar="ARGS",
                    help="a further variant in each round: the view given these arguments (e.g. '--rate 0')")
    ap.add_argument("--layout", action="store_true", help="a further variant: the client subscribed to the "
                    "shipped layout's topics only (as Foxglove's app with config/foxglove/cell.json)")
    ap.add_argument("--topics", action="append", default=[], metavar="T,T,...",
                    help="a further variant: the client subscribed to these topics only")
    ap.add_argument("--idle", action="store_true", help="a further variant: the view with a client that opens no "
                    "channel")
    a = ap.parse_args(argv)
    variants = [("alone", None, [], None), ("viewed", a.port, [], None)]
    if a.idle:
        variants.append(("viewed, no channel open", a.port, [], set()))
    variants += [(f"viewed, {x}", a.port, [], set(x.split(","))) for x in a.topics]
    variants += [(f"viewed {x}", a.port, x.split(), None) for x in a.also]
    if a.layout:  # (and each --also variant with the layout's topics)
        variants += [(f"viewed {x}, the layout's topics".replace(" ,", ","), a.port, x.split(), layout_topics())
                     for x in ["", *a.also]]
    from impedance_learning.bench.workloads import measure as reference
    from impedance_learning.ros.domains import pick_domain_id, release_domain

    base = Path(tempfile.mkdtemp(prefix="view-bench-"))
    factors: dict[str, list[float]] = {name: [] for name, _, _, _ in variants}
    domain, lock = pick_domain_id()
    try:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        ref_before = reference()["python_us"]
        for i in range(a.pairs):
            for k, (name, port, view_args, topics) in enumerate(variants):
                r = one_run(a.scenario, base / f"{k}-{i}", port, view_args, topics)
                got = "" if r["received"] is None else f"; the client received {r['received'][0]} messages, " \
                                                       f"{r['received'][1] / 1e6:.1f} MB"
                print(f"{name} {i + 1}: exit {r['exit']}, {r['factor']:.3f}x real time{got}", flush=True)
                if r["factor"]:
                    factors[name].append(r["factor"])
        ref_after = reference()["python_us"]
    finally:
        release_domain(lock)
    medians = {k: statistics.median(v) for k, v in factors.items() if v}
    alone = medians.get("alone", 0.0)
    print(f"{a.scenario} in lockstep, ROS domain {domain}, median real-time factor: " + "; ".join(
        f"{k} {m:.3f}x" + ("" if k == "alone" or not alone else f" (ratio {m / alone:.3f})") for k, m in medians.items()))
    print(f"reference: Python workload {ref_before:.0f} us before, {ref_after:.0f} us after")
    return 0


if __name__ == "__main__":
    sys.exit(main())

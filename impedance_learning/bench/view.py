"""Does a Foxglove viewer slow a lockstep cell? (``python -m impedance_learning.bench.view``)

Lockstep runs of one scenario (default ``smoke``, ``run --no-record``) in pairs, alternated: alone, and with
``impedance_cell view`` serving the cell to a client subscribed to every channel it advertises (a WebSocket
client of Foxglove's protocol that takes every message, as Foxglove's app does with every panel open).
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

    def __init__(self, port: int):
        self.port, self.messages, self.bytes = port, 0, 0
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
                    subs = [{"id": next_id + i, "channelId": c["id"]} for i, c in enumerate(op["channels"])]
                    next_id += len(subs)
                    await conn.write_message(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                self.messages += 1
                self.bytes += len(frame)
        conn.close()


def one_run(scenario: str, out: Path, port: int | None) -> dict:
    """A lockstep run (the CLI) in this process's ROS domain, with the view and a subscriber if ``port``."""
    cli = [sys.executable, "-m", "impedance_learning.cell.cli"]
    view = sub = None
    if port is not None:
        view = subprocess.Popen(cli + ["view", "--port", str(port), "--wait", "120"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        sub = Subscriber(port)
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
    a = ap.parse_args(argv)
    from impedance_learning.bench.workloads import measure as reference
    from impedance_learning.ros.domains import pick_domain_id, release_domain

    base = Path(tempfile.mkdtemp(prefix="view-bench-"))
    factors: dict[str, list[float]] = {"alone": [], "viewed": []}
    domain, lock = pick_domain_id()
    try:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        ref_before = reference()["python_us"]
        for i in range(a.pairs):
            for name, port in (("alone", None), ("viewed", a.port)):
                r = one_run(a.scenario, base / f"{name}-{i}", port)
                got = "" if r["received"] is None else f"; the client received {r['received'][0]} messages, " \
                                                       f"{r['received'][1] / 1e6:.1f} MB"
                print(f"{name} {i + 1}: exit {r['exit']}, {r['factor']:.3f}x real time{got}", flush=True)
                if r["factor"]:
                    factors[name].append(r["factor"])
        ref_after = reference()["python_us"]
    finally:
        release_domain(lock)
    medians = {k: statistics.median(v) for k, v in factors.items() if v}
    print(f"{a.scenario} in lockstep, ROS domain {domain}: median {medians.get('alone', 0):.3f}x alone, "
          f"{medians.get('viewed', 0):.3f}x viewed (ratio {medians.get('viewed', 0) / max(medians.get('alone', 1), 1e-9):.3f})")
    print(f"reference: Python workload {ref_before:.0f} us before, {ref_after:.0f} us after")
    return 0


if __name__ == "__main__":
    sys.exit(main())

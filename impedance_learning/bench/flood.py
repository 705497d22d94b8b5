"""A flood of well-sized junk on the weights topics beside a real-time run (``python -m impedance_learning.bench.flood``).

Two real-time runs of one scenario (default ``smoke``, ``run --realtime --no-record``) one after the other in
a ROS domain of their own: the first alone, the second with this process publishing junk on
``/learner/weights`` and ``/env_id/weights`` as fast as it can (or at ``--rate`` per second each) from
the first state to the end. Each junk message is as long as the source's full bundle and is decoded whole
before it is refused (one network the source does not train, so it changes nothing): the costliest message
a learner can send that is not a bundle. Printed for both runs: the simulator's command latency (p50, p90,
p99: a state's publication to its answer's arrival), held commands and deadline misses, the controller's
``rejected_weights``, and where the two runs are (``impedance_cell compare`` sets their trials side by side); beside them, the
same-run reference (the fixed Python workload before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import impedance_learning  # noqa: F401  (first: the package's numeric kernels, portable.py)

SOURCES = ("learner", "env_id")


def junk(scenario: str) -> dict[str, bytes]:
    """Per source, a message as long as its full bundle (bench/weights.py ``bundles``) naming one network
    the source does not train: decoded whole, then refused (StreamedWeights.problem)."""
    from impedance_learning.bench.weights import bundles
    from impedance_learning.ros.streams import weights_bundle_wire

    _, by_source = bundles(scenario)
    return {s: weights_bundle_wire(1, {"junk": np.concatenate(list(nets.values()))})
            for s, nets in by_source.items()}


class Flooder:
    """Publishes the junk on both weights topics from a thread until :meth:`stop`."""

    def __init__(self, messages: dict[str, bytes], rate: float):
        import rclpy

        from impedance_learning.ros import interfaces

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("weights_flood", context=self.context)
        self.pubs = {s: interfaces.publisher(self.node, f"/{s}/weights") for s in SOURCES}
        self.messages, self.rate = messages, rate
        self.sent = 0
        self.seconds = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        period = 1.0 / self.rate if self.rate > 0 else 0.0
        next_t = t0
        while not self._stop.is_set():
            for s in SOURCES:
                self.pubs[s].publish(self.messages[s])  # (rclpy publishes bytes as serialized CDR)
                self.sent += 1
            if period:
                next_t += period
                self._stop.wait(max(0.0, next_t - time.monotonic()))
        self.seconds = time.monotonic() - t0

    def stop(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def one_run(scenario: str, out: Path, flood: dict[str, bytes] | None, rate: float) -> dict:
    """A real-time run of ``scenario`` into ``out`` (the CLI), with the flood beside it if given."""
    cmd = [sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", scenario, "--realtime",
           "--no-record", "--quiet", "--out", str(out)]
    flooder = Flooder(flood, rate) if flood else None
    if flooder is not None:
        flooder.start()  # (transient local: the controller gets the newest queued junk when it joins)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    finally:
        if flooder is not None:
            flooder.stop()
    run = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    run["_exit"] = proc.returncode
    run["_stderr"] = proc.stderr.strip().splitlines()[-1:] if proc.returncode else []
    if flooder is not None:
        run["_sent"], run["_seconds"] = flooder.sent, flooder.seconds
    return run


def summary(run: dict) -> dict:
    diag = run.get("diagnostics", {})
    sim = next((d["values"] for k, d in diag.items() if k.startswith("sim")), {})
    ctl = next((d["values"] for k, d in diag.items() if k.startswith("controller")), {})
    steps = int(sim.get("steps", 0)) or 1
    return {"exit": run.get("_exit"), "status": run.get("status"),
            "latency_us": tuple(int(sim.get(f"command_latency_{p}_us", -1)) for p in ("p50", "p90", "p99")),
            "held": int(sim.get("held_commands", 0)) / steps, "missed": int(sim.get("deadline_misses", 0)) / steps,
            "safe_stop_steps": int(sim.get("safe_stop_steps", 0)), "rejected_weights": int(ctl.get("rejected_weights", 0)),
            "steps": steps}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m impedance_learning.bench.flood", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="smoke")
    ap.add_argument("--rate", type=float, default=0.0, help="junk messages per second per topic (0: as fast as possible)")
    ap.add_argument("--out", default=None, help="where the two runs go (default: a temporary directory)")
    a = ap.parse_args(argv)
    from impedance_learning.bench.workloads import measure as reference
    from impedance_learning.ros.domains import pick_domain_id, release_domain

    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="flood-"))
    messages = junk(a.scenario)
    domain, lock = pick_domain_id()
    try:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        ref_before = reference()["python_us"]
        quiet = one_run(a.scenario, base / "quiet", None, a.rate)
        flooded = one_run(a.scenario, base / "flood", messages, a.rate)
        ref_after = reference()["python_us"]
    finally:
        release_domain(lock)
    print(f"{a.scenario} in real time, ROS domain {domain}; junk: {len(messages['learner'])} and "
          f"{len(messages['env_id'])} bytes (learner, env_id)")
    for name, run in (("alone", quiet), ("flooded", flooded)):
        s = summary(run)
        sent = (f"; {run['_sent']} junk messages sent in {run['_seconds']:.1f} s "
                f"({run['_sent'] / max(run['_seconds'], 1e-9):.0f}/s)") if "_sent" in run else ""
        print(f"{name}: exit {s['exit']} ({s['status']}), command latency p50/p90/p99 "
              f"{s['latency_us'][0]}/{s['latency_us'][1]}/{s['latency_us'][2]} us, held {s['held']:.2%}, "
              f"missed {s['missed']:.3%}, safe-stop steps {s['safe_stop_steps']}, rejected weights "
              f"{s['rejected_weights']}{sent}" + (f" [{run['_stderr'][0]}]" if run["_stderr"] else ""))
    print(f"reference: Python workload {ref_before:.0f} us before, {ref_after:.0f} us after")
    print(f"the trials side by side: impedance_cell compare {base / 'quiet'} {base / 'flood'}")
    return 0 if quiet.get("_exit") == 0 and flooded.get("_exit") == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

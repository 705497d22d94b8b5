"""A sampling profiler of every thread of a node process, on with IMPEDANCE_PROFILE=DIR (docs/performance.md).

cProfile sees one thread only and inflates rclpy's many small calls; this samples the stacks of all
threads every ``period`` seconds and writes, per thread, how often each function was on top of the stack
(self) and anywhere on it (total), to ``DIR/<name>.txt`` when the node stops.
"""

from __future__ import annotations

import collections
import os
import sys
import threading

PROFILE_VAR = "IMPEDANCE_PROFILE"  # a directory: each node process writes its profiles there


class SamplingProfiler:
    def __init__(self, period: float = 0.0005):
        self.period = period
        self.self_counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        self.total_counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        self.samples = collections.Counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sampling-profiler", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        me = threading.get_ident()
        while not self._stop.wait(self.period):
            names = {t.ident: t.name for t in threading.enumerate()}
            for ident, frame in sys._current_frames().items():
                if ident == me:
                    continue
                name = names.get(ident, str(ident))
                self.samples[name] += 1
                first = True
                seen = set()
                while frame is not None:
                    code = frame.f_code
                    key = f"{os.path.basename(code.co_filename)}:{code.co_name}"
                    if first:
                        self.self_counts[name][key] += 1
                        first = False
                    if key not in seen:
                        self.total_counts[name][key] += 1
                        seen.add(key)
                    frame = frame.f_back

    def dump(self, path: str, top: int = 25) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        with open(path, "w") as f:
            for name, n in self.samples.most_common():
                f.write(f"== thread {name}: {n} samples\n-- self\n")
                for key, c in self.self_counts[name].most_common(top):
                    f.write(f"{100.0 * c / n:6.1f}%  {key}\n")
                f.write("-- total\n")
                for key, c in self.total_counts[name].most_common(top):
                    f.write(f"{100.0 * c / n:6.1f}%  {key}\n")

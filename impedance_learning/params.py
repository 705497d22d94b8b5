"""Parameter declaration with descriptors (description, ranges, read_only), validated into plain values.

A node lists :class:`Param` specs; :func:`declare_all` declares them (so ``ros2 param describe`` shows the
description and range), and turns any bad value, whether rejected by rclpy's range check at declaration
or by a ``choices`` check here, into a :class:`ConfigError` that names the parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from impedance_learning.core.errors import ConfigError


@dataclass(frozen=True)
class Param:
    """One parameter: name, default (its type is the parameter's type), description [unit], constraints."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" (one of: {', '.join(self.choices)})" if self.choices else "")
        d = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.range is not None:
            lo, hi = self.range
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        return d


def declare_all(node, params: list[Param]) -> dict[str, Any]:
    """Declare every parameter on ``node``; returns {name: value}. Raises ConfigError naming a bad one."""
    values = {}
    for p in params:
        try:
            value = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ConfigError(p.name, str(exc).splitlines()[0]) from exc
        if p.choices is not None and value not in p.choices:
            raise ConfigError(p.name, f"must be one of {list(p.choices)}, got {value!r}")
        if p.range is not None and not isinstance(value, bool) and not p.range[0] <= value <= p.range[1]:
            raise ConfigError(p.name, f"must be in [{p.range[0]}, {p.range[1]}], got {value!r}")
        values[p.name] = value
    return values


def spin(node, stop) -> None:
    """Spin ``node`` until a stop signal (``stop``, a :class:`impedance_learning.stopping.StopSignals`) or
    an external shutdown, with :class:`impedance_learning.executor.StepExecutor`, a single-threaded
    executor that keeps its wait set between wake-ups (rclpy's SingleThreadedExecutor costs several times
    more CPU per message; executor.py has the figures). IMPEDANCE_EXECUTOR=rclpy selects rclpy's
    SingleThreadedExecutor instead, for comparison. The context stays valid after a stop signal: the
    caller finishes the node (stopping.py)."""
    import gc
    import os

    from rclpy.executors import SingleThreadedExecutor

    from impedance_learning.executor import StepExecutor

    choice = os.environ.get("IMPEDANCE_EXECUTOR", "step")
    executor = SingleThreadedExecutor(context=node.context) if choice == "rclpy" else StepExecutor(context=node.context)
    executor.add_node(node)
    # what start-up built (modules, the node, its networks: about 37 000 objects) is never traversed again by
    # the cyclic garbage collector: a full collection of it took 7 ms here, seven 1 ms steps. (No
    # gc.collect() first: with a stop pending, collecting here made 3 of 30 such starts end in a segfault.)
    gc.freeze()
    stop.wake = executor.wake
    # entry.py held SIGINT and SIGTERM back while the modules imported, and they stayed held while the node
    # was built: taken from here on, a stop that came meanwhile ends the spin at once
    stop.start()
    try:
        while not stop.requested:
            executor.spin_once()
    finally:
        executor.shutdown(timeout_sec=0.0)
        gc.unfreeze()  # the node's end and the interpreter's exit may collect them again, as without the freeze


def run_node(factory, name: str, args=None) -> int:
    """The life of a node process, as ros2/demos do it on Jazzy: init, build, spin until Ctrl-C or an
    external shutdown, destroy, try_shutdown. A ConfigError at start-up (a bad parameter or scenario), or
    arguments rcl refuses (a missing or malformed parameter file), print one line and return 2; a clean
    stop returns 0, also one that came while the node started (entry.py holds the signals back until the
    spin takes them). After a stop signal the node's publishers are acknowledged before it is destroyed
    (stopping.py)."""
    import os
    import signal
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerOptions

    from impedance_learning.dds import prefer_cell_dds_settings
    from impedance_learning.entry import HELD_SIGNALS
    from impedance_learning.stopping import StopSignals, finish

    prefer_cell_dds_settings()  # before rclpy.init, which reads them (dds.py)
    # the stop signals are taken by a thread of stopping.py, not by rclpy's handlers, which would shut the
    # context down before the node's publishers are acknowledged; held back until the spin takes them
    # (entry.py did it already, ``python -m`` did not), so every thread started from here on inherits that
    signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError: a bad --ros-args (a missing or malformed --params-file, a bad -p)
        print(f"{name}: cannot start: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
              file=sys.stderr)
        return 2
    node = None
    code = 0
    profile_dir = os.environ.get("IMPEDANCE_PROFILE")
    profiler = None
    if profile_dir:  # a development aid: where every thread of the node spends its time
        from impedance_learning.sampling_profiler import SamplingProfiler

        profiler = SamplingProfiler()
        profiler.start()
    stop = StopSignals()
    try:
        node = factory()
        spin(node, stop)
    except ConfigError as exc:
        print(f"{name}: bad parameter or scenario: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # an external shutdown (rclpy.shutdown from another thread) came under a call in progress: a stop
    finally:
        if node is not None:
            finish(node, stop)  # the loops stop publishing; what they sent is acknowledged (stopping.py)
            node.destroy_node()
            rclpy.logging.get_logger(name).info("shut down cleanly")  # not via the node: its context may be gone
        rclpy.try_shutdown()
        if profiler is not None:
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump(os.path.join(profile_dir, f"{name}.txt"))
    return code


# the step loop's processes (simulator, controller): how their Fast DDS threads are scheduled (fastpath.py)
DDS_SCHED_PARAM = Param("dds_sched_batch", True, "run this process's Fast DDS threads (dds.*) under SCHED_BATCH: "
                        "an arriving sample does not preempt the step loop, which takes what arrived at its next "
                        "wake-up; false: the policy the process started with", read_only=True)

LOOP_PRIORITY_PARAM = Param("loop_priority", 0, "SCHED_FIFO priority (1-99) of the step loop's thread and of this "
                            "process's Fast DDS threads, as ros2_control's thread_priority; 0: the default policy "
                            "(then dds_sched_batch applies). Needs root, CAP_SYS_NICE or ulimit -r; without it a "
                            "WARN and the default policy", read_only=True, range=(0, 99))

SCHEDULE_PARAMS = [
    Param("schedule_batch", -1, "learner (PCN, VCN, FCN): steps per batch of samples (N); -1: the scenario's",
          read_only=True, range=(-1, 10000)),
    Param("schedule_delay", -1, "learner: steps from a batch's last sample to the use of its weights (D); -1: the "
          "scenario's", read_only=True, range=(-1, 10000)),
    Param("env_batch", -1, "env_id (EINs, grasp): steps per batch (N_e); -1: the scenario's", read_only=True,
          range=(-1, 10000)),
    Param("env_delay", -1, "env_id: steps from a batch's last sample to the use of its weights (D_e); -1: the "
          "scenario's", read_only=True, range=(-1, 10000)),
]


def apply_schedule(values: dict, p: dict) -> None:
    """Override the scenario's ``schedule`` block with the schedule parameters that are set (not -1)."""
    sched = dict(values["schedule"])
    for param, key in (("schedule_batch", "batch"), ("schedule_delay", "delay"), ("env_batch", "env_batch"),
                       ("env_delay", "env_delay")):
        if p[param] == 0 or p[param] < -1:
            raise ConfigError(param, "must be >= 1, or -1 for the scenario's")
        if p[param] > 0:
            sched[key] = p[param]
    values["schedule"] = sched


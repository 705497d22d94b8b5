"""When learned weights reach the controller: batches of N steps, a delay of D steps.

The samples of steps bN .. bN + N - 1 form batch b. Once the sample of step k = bN + N - 1 is learned,
the weights are handed to the controller, which uses them from step k + D on. So at step k the
controller uses the weights learned from the samples of steps 0 .. N * floor((k - D + 1) / N) - 1.
With N = D = 1 (the in-process default) that is every sample before k: the paper's every-step update.
The graph uses the same rule, so the in-process runner and the node graph compute the same thing.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

from .errors import ConfigError
from .settings import setting


@dataclass(frozen=True)
class LearningSchedule:
    """batch: N, steps per batch of samples [-]; delay: D, steps from a batch's last sample to its use [-]."""

    batch: int = 1
    delay: int = 1

    def __post_init__(self):
        if self.batch < 1:
            raise ConfigError("schedule.batch", "must be >= 1")
        if self.delay < 1:
            raise ConfigError("schedule.delay", "must be >= 1 (weights cannot be used before they are learned)")

    @property
    def immediate(self) -> bool:
        """N = D = 1: the controller may share the learners' network objects."""
        return self.batch == 1 and self.delay == 1

    def batches_used_at(self, k: int) -> int:
        """Number of batches whose learning the weights used at step k include."""
        return max(0, (k - self.delay + 1) // self.batch)

    def ends_batch(self, k: int) -> bool:
        return (k + 1) % self.batch == 0


class WeightSync:
    """Hands the learners' parameters to the controller's copies on a :class:`LearningSchedule`.

    Each pair is (trained, used): objects with a flat ``params`` array and ``set_params``. With an
    immediate schedule the pairs may be the same objects (shared), and then nothing is copied; copies on an
    immediate schedule compute exactly the same (``test_schedule.py``).
    """

    def __init__(self, schedule: LearningSchedule):
        self.schedule = schedule
        self.pairs: list[tuple[object, object]] = []
        self._pending: list[tuple[int, list]] = []
        self.version = 0

    def add_pair(self, trained, used) -> None:
        if trained is used and not self.schedule.immediate:
            raise ValueError("a delayed schedule needs separate copies for the controller")
        self.pairs.append((trained, used))

    def learned(self, k: int) -> None:
        """Call after the sample of step k has been learned."""
        if all(t is u for t, u in self.pairs) or not self.schedule.ends_batch(k):
            return
        self.version += 1
        self._pending.append((k + self.schedule.delay, [t.params.copy() for t, _ in self.pairs]))

    def before_step(self, k: int) -> None:
        """Call before the controller computes step k: applies every update due by then."""
        while self._pending and self._pending[0][0] <= k:
            _, snapshot = self._pending.pop(0)
            for (_, used), params in zip(self.pairs, snapshot):
                used.set_params(params)


class StreamedWeights:
    """The controller's side of the weight streams of the node graph (ROS-free; the in-process runner hands
    weights over with :class:`WeightSync`): each source (the learner, env_id) sends bundles {network:
    parameters} numbered by version, version v holding what it learned from its first v batches; the
    controller checks each bundle, keeps it, and applies at step k the newest version its schedule says is
    used then (:meth:`LearningSchedule.batches_used_at`), so that a lockstep run computes what the in-process
    one does.

    A ``sparse`` source sends the version of a batch only if that batch had a sample it trains on (env_id:
    :meth:`EnvironmentLearner.trains_on`); the controller notes those batches as it makes them
    (:meth:`expect`) and waits for exactly them. ``targets`` maps a network's name to the object whose
    ``set_params`` takes its parameters (one may be added later: the grasp model, once created)."""

    def __init__(self, schedules: dict[str, LearningSchedule], networks: dict[str, tuple[str, ...]],
                 targets: dict[str, object], sparse: tuple[str, ...] = ()):
        self.schedules = schedules
        self.source_of = {name: source for source, names in networks.items() for name in names}
        self.targets = targets
        self.received: dict[str, dict[int, object]] = {name: {} for name in self.source_of}
        self.versions = {source: 0 for source in schedules}  # the newest version received from each
        self._expected = {source: collections.deque() for source in sparse}  # batches it will send
        self._arrived = {source: set() for source in sparse}  # versions received and not used yet

    def problem(self, source: str, version: int, nets: dict) -> str:
        """Why a bundle must be dropped (empty if it is fine): an old version (at most the newest received
        from that source: it would overwrite newer weights), a network this source does not train, or a
        parameter vector of the wrong size."""
        if version <= self.versions[source]:
            return f"old version {version} (have {self.versions[source]})"
        for name, params in nets.items():
            if self.source_of.get(name) != source:
                return f"unknown network {name!r}"
            target = self.targets.get(name)
            if params is not None and target is not None and params.size != target.params.size:
                return f"{name}: {params.size} parameters, expected {target.params.size}"
        return ""

    def receive(self, source: str, version: int, nets: dict) -> str:
        """Keep a bundle; returns why it was dropped instead (:meth:`problem`), or empty."""
        problem = self.problem(source, version, nets)
        if problem:
            return problem
        for name, params in nets.items():
            self.received[name][version] = params
        self.versions[source] = max(self.versions[source], version)
        if source in self._arrived:
            self._arrived[source].add(version)
        return ""

    def expect(self, source: str, batch: int) -> None:
        """A sparse source will send the version of ``batch`` (a sample of it is one it trains on)."""
        expected = self._expected[source]
        if not expected or expected[-1] != batch:
            expected.append(batch)

    def expects(self, source: str, batch: int) -> bool:
        """Whether ``batch`` is the last one noted for the sparse source."""
        expected = self._expected[source]
        return bool(expected) and expected[-1] == batch

    def apply(self, k: int, wait: bool) -> bool | None:
        """Use the weights of the versions due at step k. Returns None, applying nothing, if some have not
        arrived and ``wait`` (lockstep); else whether the step is late: without ``wait`` (real time) the
        newest arrived version up to the due one is used."""
        need = {source: sched.batches_used_at(k) for source, sched in self.schedules.items()}
        late = False
        for source in self.schedules:
            if source not in self._expected:
                late = late or self.versions[source] < need[source]
                continue
            expected, arrived = self._expected[source], self._arrived[source]
            while expected and expected[0] < need[source]:
                if expected[0] + 1 not in arrived:
                    late = True
                    break
                arrived.discard(expected.popleft() + 1)
        if late and wait:
            return None
        for name, versions in self.received.items():
            if not versions:  # (most steps: nothing arrived for this network)
                continue
            latest = None
            limit = need[self.source_of[name]]
            for v in sorted(versions):
                if v > limit:
                    break
                if versions[v] is not None:
                    latest = versions[v]
                del versions[v]
            if latest is not None:
                target = self.targets.get(name)
                if target is not None:
                    target.set_params(latest)
        return late


@dataclass(frozen=True)
class ScheduleConfig:
    """When the learners' weights reach the controller (scenario section ``schedule``): the learner's (PCN,
    VCN, FCN) batches of ``batch`` steps used ``delay`` steps after their last sample, env_id's (EINs, grasp)
    ``env_batch`` and ``env_delay``. The defaults, 1 and 1, are the paper's every-step update; the node
    graph runs its own batched schedule unless told otherwise (:data:`GRAPH_SCHEDULE`; docs/method.md, "The
    learning schedule")."""

    batch: int = setting(1, "learner: steps per batch of samples, N", low=1)
    delay: int = setting(1, "learner: steps from a batch's last sample to the use of its weights, D", low=1)
    env_batch: int = setting(1, "env_id: steps per batch, N_e", low=1)
    env_delay: int = setting(1, "env_id: delay of its weights, D_e", low=1)

    @property
    def learner(self) -> LearningSchedule:
        return LearningSchedule(self.batch, self.delay)

    @property
    def env(self) -> LearningSchedule:
        return LearningSchedule(self.env_batch, self.env_delay)


# The node graph's own schedule (impedance_cell run without --in-process, unless --batch, --delay, --env-batch or
# --env-delay say otherwise): the learner's weights every 10 steps, 20 steps after the batch, env_id's every
# step, 2 steps after. Samples and weights of every step would cost the graph more than its step budget.
GRAPH_SCHEDULE = ScheduleConfig(batch=10, delay=20, env_batch=1, env_delay=2)
# The real-time mode's schedule (``run --realtime``, unless told otherwise): env_id's weights in batches too, 10
# steps, 20 steps after (the learner's as on the graph). With env_id's weights every step the crank phase's
# controller decoded and applied a bundle per step and env_id's weights came late (docs/performance.md,
# "Real time that holds the paper"); the lockstep reproduction keeps GRAPH_SCHEDULE.
REALTIME_SCHEDULE = ScheduleConfig(batch=10, delay=20, env_batch=10, env_delay=20)

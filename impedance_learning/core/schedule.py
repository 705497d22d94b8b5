"""When learned weights reach the controller: batches of N steps, a delay of D steps.

The samples of steps bN .. bN + N - 1 form batch b. Once the sample of step k = bN + N - 1 is learned,
the weights are handed to the controller, which uses them from step k + D on. So at step k the
controller uses the weights learned from the samples of steps 0 .. N * floor((k - D + 1) / N) - 1.
With N = D = 1 (the in-process default) that is every sample before k: the paper's every-step update.
The graph uses the same rule, so the in-process runner and the node graph compute the same thing.
"""

from __future__ import annotations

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

"""Detecting a robot that changes behaviour mid-run: CUSUM on per-step log-likelihood ratios.

Input: each step's log P_j(y_t | h_t) under every behaviour model j (e.g.
``ContextStream.last_log_proba``). The rule (Page's CUSUM, one statistic per alternative):

1. **Follow.** Until the first alarm, the current behaviour L is the whole-run winner (the
   argmax of the summed log-likelihoods); every S restarts at 0 when that winner changes, so
   the early back-and-forth of the decision is never an alarm.
2. **Watch.** For every other model j keep S_j = max(0, S_j + log P_j(y_t) − log P_L(y_t) −
   ``drift``): the log-likelihood ratio of "the robot switched to j at some step" against "it is
   still L", maximised over the switch step (Page 1954). S_j resets to 0 whenever L explains the
   steps better.
3. **Alarm.** When max_j S_j exceeds ``threshold``, report the switch L -> j at this step, make
   j the current behaviour and restart every S at 0.

``threshold`` (nats) trades delay for false alarms: under L, a false alarm needs the other model
to out-predict L by ``threshold`` nats over some stretch; after a real switch, S_j grows by the
per-step information gain, so the delay is about ``threshold`` / KL. ``bench/bench_switch.py``
measures both on simulated runs (the threshold is chosen there on validation seeds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.errors import LfoError

#: the threshold bench/bench_switch.py chose on its validation runs (<= 2 % false alarms)
DEFAULT_THRESHOLD = 16.0


@dataclass(frozen=True)
class Switch:
    """A detected change of behaviour."""

    previous: str
    current: str
    step: int          # the observation (1-based) at which it was detected

    def message(self, stamp) -> str:
        """The ``~/switch`` text, "FROM->TO at STAMP"."""
        return f"{self.previous}->{self.current} at {stamp}"


class SwitchDetector:
    """CUSUM change-point detection over the models' per-step log-likelihoods (module doc)."""

    def __init__(self, labels: Sequence[str], threshold: float = DEFAULT_THRESHOLD,
                 drift: float = 0.0):
        if not threshold > 0 or drift < 0:
            raise LfoError(f"switch threshold must be > 0 and drift >= 0 (got {threshold}, "
                           f"{drift})")
        self.labels = list(labels)
        self.threshold = float(threshold)
        self.drift = float(drift)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new trace)."""
        self.steps = 0
        self.current: int | None = None
        self._total = np.zeros(len(self.labels))
        self._cusum = np.zeros(len(self.labels))
        self._alarmed = False

    @property
    def current_label(self) -> str | None:
        return None if self.current is None else self.labels[self.current]

    def update(self, log_proba: np.ndarray) -> Switch | None:
        """Add one step's log-likelihoods (one per model); a :class:`Switch` when one is
        detected at this step, else None."""
        self.steps += 1
        if not self._alarmed:
            self._total += log_proba
            winner = int(np.argmax(self._total))
            if winner != self.current:
                self.current = winner
                self._cusum[:] = 0.0
                return None
        gain = log_proba - log_proba[self.current] - self.drift
        self._cusum = np.maximum(0.0, self._cusum + gain)
        self._cusum[self.current] = 0.0
        best = int(np.argmax(self._cusum))
        if self._cusum[best] <= self.threshold:
            return None
        switch = Switch(self.labels[self.current], self.labels[best], self.steps)
        self.current = best
        self._alarmed = True
        self._cusum[:] = 0.0
        return switch

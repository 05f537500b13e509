"""Detecting a robot that changes behaviour mid-run: CUSUM on per-step log-likelihood ratios.

**Evidence.** Each step's log P_j(y_t | h_t) under every behaviour model j, from the models'
*fixed* part: training counts and population prior, without the adaptive counts of the
stream's own past (``ContextStream.last_fixed_log_proba``, in batch
``context_log_proba(models, traces, adaptive=False)``). The adaptive counts are the posterior
predictive given the stream so far, right for recognising one behaviour, wrong for detecting
a change: every model absorbs the same stream, so after a switch from A to B the old model A
has learnt B's steps and model B carries A's, and the log-likelihood ratio of B against A
shrinks towards 0 (on the bench's validation runs the mean per-step gain of B over A after
the switch is ~1 nat with fixed models, ~0.1-0.3 with adaptive ones). Page's CUSUM assumes
pre- and post-change densities that do not learn from the data being tested; the fixed models
are exactly that. The recognition risks (``risk``, ``window_risk``) stay adaptive.

**Rule** (Page's CUSUM, one statistic per alternative, on segments):

1. **Segment label.** The run is cut into segments at the alarms; the current behaviour L is
   the segment's maximum-likelihood model (the argmax of its summed log-likelihoods), i.e.
   the recognizer's own rule applied since the last change. In the first segment (no alarm
   yet) a change of that winner is silent: the early back-and-forth of the decision is no
   alarm. In a later segment it is reported as a correction (the alarm named a look-alike
   of the new behaviour, e.g. ZIGZAG for RND_ZIGZAG: one step's evidence cannot tell them
   apart at alarm time, the segment's sum can), once its lead exceeds ``margin`` nats.
   Every S restarts at 0 when L changes.
2. **Watch.** For every other model j keep S_j = max(0, S_j + log P_j(y_t) − log P_L(y_t) −
   ``drift``): the log-likelihood ratio of "the robot switched to j at some step" against "it is
   still L", maximised over the switch step (Page 1954). S_j resets to 0 whenever L explains
   the steps better; the step after its last reset is the change-point estimate τ_j.
3. **Alarm.** When max_j S_j exceeds ``threshold``, report the switch L -> j, start a new
   segment at τ_j (its sums are those of the steps since τ_j, so j is its maximum-likelihood
   model: any k ahead of j there would have S_k > S_j), make j current and restart every S.

``threshold`` (nats) trades delay for false alarms: under L, a false alarm needs another
model to out-predict L by ``threshold`` nats over some stretch; after a real switch, S_j grows
by the per-step information gain, so the delay is about ``threshold`` / KL.
``bench/bench_switch.py`` measures detection, delay and false alarms on simulated runs; the
threshold is chosen there on validation seeds disjoint from the reported test seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from roomba_sim.errors import LfoError

#: the threshold bench/bench_switch.py chose on its validation runs (<= 2 % false alarms)
DEFAULT_THRESHOLD = 16.0
#: nats by which a look-alike must lead the segment's label before a correction is reported
DEFAULT_MARGIN = 2.0


@dataclass(frozen=True)
class Switch:
    """A detected change of behaviour (``correction``: a relabelling of the segment that the
    last alarm opened, not a new change point)."""

    previous: str
    current: str
    step: int          # the observation (1-based) at which it was detected
    correction: bool = False

    def message(self, stamp) -> str:
        """The ``~/switch`` text, "FROM->TO at STAMP"."""
        return f"{self.previous}->{self.current} at {stamp}"


class SwitchDetector:
    """CUSUM change-point detection over the models' per-step log-likelihoods (module doc).

    Feed it the fixed models' evidence, ``ContextStream.last_fixed_log_proba``."""

    def __init__(self, labels: Sequence[str], threshold: float = DEFAULT_THRESHOLD,
                 drift: float = 0.0, margin: float = DEFAULT_MARGIN):
        if not threshold > 0 or drift < 0 or margin < 0:
            raise LfoError(f"switch threshold must be > 0, drift >= 0 and margin >= 0 (got "
                           f"{threshold}, {drift}, {margin})")
        self.labels = list(labels)
        self.threshold = float(threshold)
        self.drift = float(drift)
        self.margin = float(margin)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new trace)."""
        k = len(self.labels)
        self.steps = 0
        self.current: int | None = None
        self.segment_start = 0                  # steps before the current segment
        self._segment = np.zeros(k)             # summed log-likelihoods of the segment
        self._cusum = np.zeros(k)
        self._excursion = np.zeros((k, k))      # per j: summed log P since τ_j
        self._length = np.zeros(k, np.int64)    # per j: steps since τ_j
        self._alarmed = False

    @property
    def current_label(self) -> str | None:
        return None if self.current is None else self.labels[self.current]

    def _restart(self) -> None:
        self._cusum[:] = 0.0
        self._excursion[:] = 0.0
        self._length[:] = 0

    def update(self, log_proba: np.ndarray) -> Switch | None:
        """Add one step's log-likelihoods (one per model); a :class:`Switch` when one is
        detected at this step, else None."""
        log_proba = np.asarray(log_proba, dtype=np.float64)
        self.steps += 1
        self._segment += log_proba
        winner = int(np.argmax(self._segment))
        if self.current is None or (winner != self.current and not self._alarmed):
            self.current = winner
            self._restart()
            return None
        if winner != self.current and (self._segment[winner] - self._segment[self.current]
                                       > self.margin):
            switch = Switch(self.labels[self.current], self.labels[winner], self.steps, True)
            self.current = winner
            self._restart()
            return switch
        gain = log_proba - log_proba[self.current] - self.drift
        self._cusum = np.maximum(0.0, self._cusum + gain)
        self._cusum[self.current] = 0.0
        self._excursion += log_proba
        self._length += 1
        reset = self._cusum == 0.0
        self._excursion[reset] = 0.0
        self._length[reset] = 0
        best = int(np.argmax(self._cusum))
        if self._cusum[best] <= self.threshold:
            return None
        switch = Switch(self.labels[self.current], self.labels[best], self.steps)
        self.current = best
        self.segment_start = self.steps - int(self._length[best])
        self._segment = self._excursion[best].copy()
        self._alarmed = True
        self._restart()
        return switch

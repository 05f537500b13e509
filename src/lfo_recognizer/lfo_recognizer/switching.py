"""Detecting a robot that changes behaviour mid-run: CUSUM on per-step log-likelihood ratios,
segments named by adaptive models restarted at the change point.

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
are exactly that.

**Naming** (``namer``, :class:`StreamNamer` live, :class:`TraceNamer` for recorded traces).
The fixed models detect a change but name look-alikes badly (ZIGZAG vs RND_ZIGZAG, WALK vs
RND_WALK: what separates them is the adaptive counts). So each segment is named by the
*adaptive* models with their stream counts (and context history) restarted at the segment's
start: the recognizer's own whole-run rule applied from the change point, not pulled towards
the old behaviour by the counts of the steps before it. Without a namer, a segment is named
by its summed fixed log-likelihoods (the rule before; ``bench_switch.py --naming fixed``).

**Rule** (Page's CUSUM, one statistic per alternative, on segments):

1. **Segment label.** The run is cut into segments at the alarms; the current behaviour L is
   the segment's maximum-likelihood model: the argmax of its summed log-likelihoods under the
   namer, but in the first segment under the fixed models (``name_first``: the namer's too,
   measured worse on the bench's test runs, docs/recognition.md). In the first
   segment (no alarm yet) a change of that winner is silent for the first ``settle``
   observations: the early back-and-forth of the decision is no alarm. After that the label
   has settled and only an alarm changes it (``flip_margin``: or a lead of the new winner by
   that many nats, reported as a switch; default inf), so that a switch to a look-alike,
   whose fixed sums overtake the old label before the CUSUM crosses, is not followed
   silently. In a later segment a change of the winner is reported as a correction, once
   its lead exceeds ``margin`` nats. Every S restarts at 0 when L changes.
2. **Watch.** For every other model j keep S_j = max(0, S_j + log P_j(y_t) − log P_L(y_t) −
   ``drift`` − b_j): the log-likelihood ratio of "the robot switched to j at some step" against
   "it is still L", maximised over the switch step (Page 1954). ``debias`` (with a namer, in
   its segments): b_j is the mean per-step lead of j over L in the segment's fixed evidence,
   if positive (the fixed models may prefer a look-alike j on this map even while the namer
   rightly says L: a steady lead is no change); else b_j = 0. S_j resets to 0 whenever
   L explains the steps better; the step after its last reset is the change-point estimate
   τ_j.
3. **Alarm.** When max_j S_j exceeds ``threshold``, the namer names the steps since τ_j. If
   it still names L (``veto``), S_j restarts and there is no alarm; otherwise report the switch
   L -> the named model, start a new segment at τ_j and restart every S. With ``confirm``
   (steps, default 20; needs a namer) the naming waits until ``confirm`` observations after
   the crossing, and only then decides, over the steps since τ_j: a stretch of a few steps
   that looks like another behaviour (a random walker going straight) is named L again by
   then, and is no alarm. It costs ``confirm`` steps of delay and lets the threshold be
   lower for the same false alarms (docs/recognition.md).
4. **GLR test** (optional, ``glr``: :class:`StreamGLR` live, :class:`TraceGLR` for recorded
   traces; off by default, measured no better, docs/recognition.md). Every ``every``
   observations a fresh adaptive model set starts (history and adaptive counts empty) and
   follows the stream for ``window`` observations; at each step, for every candidate τ,
   the gain of the fresh models' winner j != L since τ over a reference: the best adaptive
   model that ran on through τ (``glr_reference="best"``), L's (``"label"``), or L's fresh
   model (``"fresh"``). A gain above ``glr_threshold`` nats is an alarm L -> j with the
   new segment at τ. Cost: window / every extra :class:`ContextStream` updates a step.

``threshold`` (nats) trades delay for false alarms: under L, a false alarm needs another
model to out-predict L by ``threshold`` nats over some stretch; after a real switch, S_j grows
by the per-step information gain, so the delay is about ``threshold`` / KL.
``bench/bench_switch.py`` measures detection, delay and false alarms on simulated runs; the
threshold is chosen there on validation seeds disjoint from the reported test seeds.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfo_recognizer.context import ContextModel, ContextStream, context_log_proba, open_stream
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError

#: the threshold chosen on bench/bench_switch.py's validation runs (300 of them) with the
#: ``confirm`` rule, for chain mixtures fitted on the six training maps and on 100 more
#: (docs/recognition.md; 12 before the confirm rule, 16 for the single chain before that)
DEFAULT_THRESHOLD = 9.0
#: nats by which a look-alike must lead the segment's label before a correction is reported
DEFAULT_MARGIN = 2.0
#: steps after which the first segment's label stops following its winner silently (chosen
#: on bench/bench_switch.py's validation runs among 150, 300, 450, 600, 900 and off)
DEFAULT_SETTLE = 600
#: steps an alarm waits for the namer's confirmation (0: none; chosen with DEFAULT_THRESHOLD)
DEFAULT_CONFIRM = 20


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


class StreamNamer:
    """Names a segment by the adaptive models with their stream counts restarted at its start.

    ``push(x, y)`` records every observation (only the last ``keep(n)``: the detector asks for
    as many as its change-point estimates may reach back); ``probe(start)`` replays the kept
    observations after ``start`` into a fresh :class:`ContextStream` (history and adaptive
    counts reset) and returns its totals, ``commit()`` adopts it (it then follows the stream);
    ``totals`` is the current segment's summed log P_j(y_t | h_t) per model.

    ``shared``: the recognizer's own stream over the same observations, which its owner updates
    (and resets): the first segment (start 0) reads it instead of a second copy."""

    def __init__(self, models: Sequence[ContextModel], shared: ContextStream | None = None):
        self.models = list(models)
        self.shared = shared
        self._own = open_stream(self.models)
        self._probe = open_stream(self.models)
        self._base = open_stream(self.models) if shared is None else None
        self._probe_start = 0
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new trace); not the shared stream, which its owner resets."""
        self.steps = 0
        self.start = 0
        self.active = False
        self._buffer: deque[tuple[int, int]] = deque()
        self.stream: ContextStream | None = None
        if self._base is not None:
            self._base.reset()

    def push(self, percept: int, action: int) -> None:
        self.steps += 1
        self._buffer.append((int(percept), int(action)))
        if self.stream is self._own:
            self._own.update(percept, action)
        elif self.stream is None and self._base is not None:
            self._base.update(percept, action)

    def keep(self, n: int) -> None:
        while len(self._buffer) > n:
            self._buffer.popleft()

    def _uses_shared(self, start: int) -> bool:
        return start == 0 and self.shared is not None

    def probe(self, start: int) -> np.ndarray:
        """The totals of a segment that starts after observation ``start``, not adopted."""
        self._probe_start = start
        if self._uses_shared(start):
            return _totals(self.shared)
        back = self.steps - start
        if back > len(self._buffer):
            raise LfoError(f"segment start {start} is before the kept observations")
        self._probe.reset()
        for x, y in list(self._buffer)[len(self._buffer) - back:]:
            self._probe.update(x, y)
        return _totals(self._probe)

    def commit(self) -> None:
        """Adopt the last probed segment."""
        if self._uses_shared(self._probe_start):
            self.stream = self.shared
        else:
            self._own, self._probe = self._probe, self._own
            self.stream = self._own
        self.start, self.active = self._probe_start, True

    def restart(self, start: int) -> None:
        """Name from ``start`` on (probe and commit)."""
        self.probe(start)
        self.commit()

    @property
    def totals(self) -> np.ndarray:
        return _totals(self.stream) if self.stream is not None else np.zeros(len(self.models))

    @property
    def reference_totals(self) -> np.ndarray:
        """The totals of the adaptive models since the current segment's start, also in the
        first segment (the stream from the first step): the GLR's "no change" hypothesis."""
        if self.stream is not None:
            return _totals(self.stream)
        return _totals(self.shared if self._base is None else self._base)


def _totals(stream: ContextStream) -> np.ndarray:
    """Σ_t log P_j(y_t | h_t) of the stream so far, per model."""
    return -stream.risk * stream.steps if stream.steps else np.zeros(len(stream.labels))


class TraceNamer:
    """:class:`StreamNamer` for a recorded trace, vectorised (``context_log_proba`` of the
    trace from the segment's start): the same totals, for benches over many runs."""

    def __init__(self, models: Sequence[ContextModel], trace: Trace):
        self.models, self.trace = list(models), trace
        self.reset()

    def reset(self) -> None:
        self.steps = 0
        self.start = 0
        self.active = False
        self._cumulative = np.zeros((len(self.models), 0))
        self._probed = (0, self._cumulative)
        self._whole: np.ndarray | None = None

    def push(self, percept=None, action=None) -> None:
        self.steps += 1

    def probe(self, start: int) -> np.ndarray:
        t = self.trace
        segment = Trace(t.percepts[start:], t.actions[start:], t.n_percepts, t.n_actions)
        self._probed = (start, np.cumsum(context_log_proba(self.models, [segment])[0], axis=1))
        return self._at(*self._probed)

    def commit(self) -> None:
        self.start, self._cumulative = self._probed
        self.active = True

    def restart(self, start: int) -> None:
        self.probe(start)
        self.commit()

    def _at(self, start: int, cumulative: np.ndarray) -> np.ndarray:
        n = self.steps - start
        return cumulative[:, n - 1] if n else np.zeros(len(self.models))

    @property
    def totals(self) -> np.ndarray:
        return self._at(self.start, self._cumulative)

    @property
    def reference_totals(self) -> np.ndarray:
        """As :attr:`StreamNamer.reference_totals`."""
        if self.active:
            return self.totals
        if self._whole is None:
            self._whole = np.cumsum(context_log_proba(self.models, [self.trace])[0], axis=1)
        return self._at(0, self._whole)


def _check_grid(every: int, window: int) -> None:
    """The GLR grid's candidates start every ``every`` steps and live ``window`` steps."""
    if every < 1 or window < every:
        raise LfoError(f"GLR grid needs every >= 1 and window >= every (got {every}, "
                       f"{window})")


class StreamGLR:
    """Fresh adaptive models started at a grid of candidate change points (the GLR test of
    :class:`SwitchDetector`): every ``every`` observations a new :class:`ContextStream`
    (history and adaptive counts empty) starts, each follows the stream for ``window``
    observations. ``push(x, y)`` returns True when a candidate starts after this observation;
    ``candidates()`` gives (tau, totals since tau per model); ``clear()`` drops them all."""

    def __init__(self, models: Sequence[ContextModel], every: int, window: int):
        _check_grid(every, window)
        self.models, self.every, self.window = list(models), int(every), int(window)
        self._spare: list[ContextStream] = []
        self.reset()

    def reset(self) -> None:
        self.steps = 0
        self.clear()

    def clear(self) -> None:
        for _, stream in getattr(self, "_live", []):
            self._spare.append(stream)
        self._live: list[tuple[int, ContextStream]] = []

    def push(self, percept: int, action: int) -> bool:
        self.steps += 1
        live = self._live
        while live and self.steps - live[0][0] > self.window:
            self._spare.append(live.pop(0)[1])
        for _, stream in live:
            stream.update(percept, action)
        if self.steps % self.every:
            return False
        stream = self._spare.pop() if self._spare else open_stream(self.models)
        stream.reset()
        live.append((self.steps, stream))
        return True

    def candidates(self) -> list[tuple[int, np.ndarray]]:
        return [(tau, _totals(stream)) for tau, stream in self._live]

    @property
    def oldest(self) -> int | None:
        return self._live[0][0] if self._live else None


class TraceGLR:
    """:class:`StreamGLR` for a recorded trace, vectorised: the same candidates and totals."""

    def __init__(self, models: Sequence[ContextModel], trace: Trace, every: int, window: int):
        _check_grid(every, window)
        self.every, self.window = int(every), int(window)
        t = trace
        self._taus = list(range(self.every, len(t), self.every))
        segments = [Trace(t.percepts[a:a + self.window], t.actions[a:a + self.window],
                          t.n_percepts, t.n_actions) for a in self._taus]
        self._cumulative = [np.cumsum(rows, axis=1) for rows in
                            (context_log_proba(models, segments) if segments else [])]
        self._k = len(models)
        self.reset()

    def reset(self) -> None:
        self.steps = 0
        self._after = 0

    def clear(self) -> None:
        self._after = self.steps

    def push(self, percept=None, action=None) -> bool:
        self.steps += 1
        return self.steps % self.every == 0 and self.steps > self._after

    def _alive(self):
        first = max(self._after + 1, self.steps - self.window)
        lo = max(-(-first // self.every), 1) - 1
        hi = self.steps // self.every
        return range(lo, min(hi, len(self._taus)))

    def candidates(self) -> list[tuple[int, np.ndarray]]:
        out = []
        for i in self._alive():
            tau = self._taus[i]
            n = self.steps - tau
            out.append((tau, self._cumulative[i][:, n - 1] if n else np.zeros(self._k)))
        return out

    @property
    def oldest(self) -> int | None:
        alive = self._alive()
        return self._taus[alive[0]] if len(alive) else None


class SwitchDetector:
    """CUSUM change-point detection over the models' per-step log-likelihoods (module doc).

    Feed it the fixed models' evidence, ``ContextStream.last_fixed_log_proba``, and with a
    ``namer`` the observation itself: ``update(log_proba, x, y)``."""

    def __init__(self, labels: Sequence[str], threshold: float = DEFAULT_THRESHOLD,
                 drift: float = 0.0, margin: float = DEFAULT_MARGIN, namer=None,
                 name_first: bool = False, debias: bool = False, veto: bool = True,
                 glr=None, glr_threshold: float = 10.0, glr_reference: str = "best",
                 settle: int | None = DEFAULT_SETTLE, flip_margin: float = math.inf,
                 confirm: int = DEFAULT_CONFIRM):
        if not threshold > 0 or drift < 0 or margin < 0:
            raise LfoError(f"switch threshold must be > 0, drift >= 0 and margin >= 0 (got "
                           f"{threshold}, {drift}, {margin})")
        if glr is not None and (namer is None or not glr_threshold > 0
                                or glr_reference not in ("best", "label", "fresh")):
            raise LfoError("the GLR test needs a namer, glr_threshold > 0 and glr_reference "
                           f"'best', 'label' or 'fresh' (got {glr_threshold}, "
                           f"{glr_reference!r})")
        if settle is not None and (settle < 0 or flip_margin < 0):
            raise LfoError(f"settle and flip_margin must be >= 0 (got {settle}, "
                           f"{flip_margin})")
        if confirm < 0:
            raise LfoError(f"confirm must be >= 0 (got {confirm})")
        self.confirm = int(confirm) if namer is not None else 0   # the namer confirms
        self.settle = None if settle is None else int(settle)
        self.flip_margin = float(flip_margin)
        self.glr = glr
        self.glr_threshold = float(glr_threshold)
        self.glr_reference = glr_reference
        self.labels = list(labels)
        self.threshold = float(threshold)
        self.drift = float(drift)
        self.margin = float(margin)
        self.namer = namer
        self._keep = getattr(namer, "keep", None)      # a namer that buffers observations
        self.name_first = bool(name_first)
        self.debias = bool(debias)
        self.veto = bool(veto)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (a new trace)."""
        k = len(self.labels)
        self.steps = 0
        self.current: int | None = None
        self.segment_start = 0                  # steps before the current segment
        self._segment = np.zeros(k)             # summed fixed log-likelihoods of the segment
        self._cusum = np.zeros(k)
        self._excursion = np.zeros((k, k))      # per j: summed log P since τ_j
        self._since = np.zeros(k, np.int64)     # per j: steps before τ_j
        self._alarmed = False
        self._fixed_total = np.zeros(k)         # summed fixed log-likelihoods of the run
        self._marks: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # GLR: tau -> sums then
        self._pending: tuple[int, int, np.ndarray] | None = None   # confirm: (due, start, sums)
        if self.glr is not None:
            self.glr.reset()
        if self.namer is not None:
            self.namer.reset()
            if self.name_first:
                self.namer.restart(0)

    @property
    def current_label(self) -> str | None:
        return None if self.current is None else self.labels[self.current]

    def _restart(self) -> None:
        self._pending = None
        self._cusum[:] = 0.0
        self._excursion[:] = 0.0
        self._since[:] = self.steps

    def update(self, log_proba: np.ndarray, percept: int | None = None,
               action: int | None = None) -> Switch | None:
        """Add one step's log-likelihoods (one per model; with a namer, also the step's
        observation); a :class:`Switch` when one is detected at this step, else None."""
        switch = self._update(np.asarray(log_proba, dtype=np.float64), percept, action)
        if self._keep is not None:
            back = int(self._since.min())
            if self._pending is not None:
                back = min(back, self._pending[1])
            if self.glr is not None and self.glr.oldest is not None:
                back = min(back, self.glr.oldest)
            self._keep(self.steps - back)
        return switch

    def _update(self, log_proba: np.ndarray, percept, action) -> Switch | None:
        namer = self.namer
        if namer is not None:
            namer.push(percept, action)
        self.steps += 1
        segment = self._segment
        segment += log_proba
        if self.glr is not None:
            self._fixed_total += log_proba
            if self.glr.push(percept, action):
                self._marks[self.steps] = (namer.reference_totals.copy(),
                                           self._fixed_total.copy())
        named = namer.totals if namer is not None and namer.active else segment
        winner = int(named.argmax())
        current = self.current
        if current is None or (winner != current and not self._alarmed):
            if current is None or self.settle is None or self.steps <= self.settle:
                self.current = winner
                self._restart()
                return None
            if named[winner] - named[current] > self.flip_margin:
                return self._flip(winner)
        elif winner != current and named[winner] - named[current] > self.margin:
            switch = Switch(self.labels[current], self.labels[winner], self.steps, True)
            self.current = winner
            self._restart()
            return switch
        cusum = self._cusum
        cusum += log_proba
        cusum -= log_proba[current] + self.drift
        if self.debias and namer is not None and namer.active:
            lead = segment - segment[current]
            cusum -= np.maximum(0.0, lead) / (self.steps - self.segment_start)
        np.maximum(cusum, 0.0, out=cusum)
        cusum[current] = 0.0
        excursion = self._excursion
        excursion += log_proba
        reset = cusum == 0.0
        np.copyto(excursion, 0.0, where=reset[:, None])
        np.copyto(self._since, self.steps, where=reset)
        if self._pending is not None:
            self._pending[2][:] += log_proba
            return self._confirm() if self.steps >= self._pending[0] else None
        best = int(cusum.argmax())
        if cusum[best] <= self.threshold:
            return None if self.glr is None else self._glr_test()
        start = int(self._since[best])
        if self.confirm:
            self._pending = (self.steps + self.confirm, start, excursion[best].copy())
            return None
        new = best
        if namer is not None:
            named = int(namer.probe(start).argmax())
            if named == current and self.veto:
                cusum[best] = 0.0                   # the namer still says L: no change
                excursion[best] = 0.0
                self._since[best] = self.steps
                return None
            namer.commit()
            if named != current:
                new = named
        return self._alarm(new, start, excursion[best].copy())

    def _confirm(self) -> Switch | None:
        """``confirm`` steps after the CUSUM crossed: the namer names the steps since the
        change point; an alarm if it names another behaviour than L, else no change."""
        _, start, segment = self._pending
        self._pending = None
        named = int(self.namer.probe(start).argmax())
        if named == self.current:
            self._restart()
            return None
        self.namer.commit()
        return self._alarm(named, start, segment)

    def _flip(self, winner: int) -> Switch:
        """A change of the settled first segment's winner by ``flip_margin``, reported as a
        switch: the new segment starts at the winner's CUSUM change-point estimate."""
        start = int(self._since[winner])
        segment = self._excursion[winner].copy()
        if self.namer is not None:
            self.namer.restart(start)
        return self._alarm(winner, start, segment)

    def _alarm(self, new: int, start: int, segment: np.ndarray) -> Switch:
        """Report L -> ``new`` and open a segment after observation ``start``."""
        switch = Switch(self.labels[self.current], self.labels[new], self.steps)
        self._segment = segment                      # the new segment's fixed sums
        self.current = new
        self.segment_start = start
        self._alarmed = True
        self._restart()
        if self.glr is not None:
            self.glr.clear()
            self._marks.clear()
        return switch

    def _glr_test(self) -> Switch | None:
        """The second test (module doc): fresh adaptive models since a candidate tau against
        the adaptive models that ran on through it."""
        current = self.current
        reference_now = self.namer.reference_totals
        top, pick = self.glr_threshold, None
        for tau, fresh in self.glr.candidates():
            winner = int(fresh.argmax())
            if winner == current:
                continue
            if self.glr_reference == "fresh":
                reference = fresh[current]
            else:
                since = reference_now - self._marks[tau][0]
                reference = since.max() if self.glr_reference == "best" else since[current]
            gain = fresh[winner] - reference
            if gain > top:
                top, pick = gain, (tau, winner)
        for tau in [t for t in self._marks if t < self.steps - self.glr.window]:
            del self._marks[tau]
        if pick is None:
            return None
        tau, winner = pick
        self.namer.restart(tau)
        new = int(self.namer.totals.argmax())
        return self._alarm(new, tau, self._fixed_total - self._marks[tau][1])

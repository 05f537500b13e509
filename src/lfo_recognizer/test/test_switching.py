"""The switch detector's rule on synthetic streams, and its evidence (the context models'
fixed part) from a stream against the batch computation."""

import math

import numpy as np
import pytest

from lfo_recognizer import recognition
from lfo_recognizer.context import ContextStream, context_log_proba
from lfo_recognizer.context_select import fit_models
from lfo_recognizer.switching import (
    StreamGLR,
    StreamNamer,
    SwitchDetector,
    TraceGLR,
    TraceNamer,
)
from lfo_recognizer.traces import Trace
from roomba_sim.errors import LfoError


def run(detector, rows):
    return [s for s in (detector.update(r) for r in rows) if s is not None]


def test_planted_change_is_detected_within_the_cusum_bound():
    rng = np.random.default_rng(1)
    a_better, b_better = np.log([0.9, 0.5, 0.4]), np.log([0.5, 0.9, 0.4])
    noise = rng.normal(0, 0.05, (600, 3))
    rows = [(a_better if t < 350 else b_better) + noise[t] for t in range(600)]
    switches = run(SwitchDetector(["A", "B", "C"], threshold=12.0), rows)
    assert len(switches) == 1 and (switches[0].previous, switches[0].current) == ("A", "B")
    # S_B gains ~log(0.9 / 0.5) = 0.59 nats a step: 12 nats in ~21 steps (noise: a few more)
    assert 350 < switches[0].step <= 350 + math.ceil(12 / math.log(0.9 / 0.5)) + 5
    assert not switches[0].correction


def test_no_alarm_on_a_steady_stream():
    rng = np.random.default_rng(0)
    detector = SwitchDetector(["A", "B", "C"], threshold=12.0)
    rows = np.log([0.8, 0.6, 0.3]) + rng.normal(0, 0.3, (3000, 3))
    assert run(detector, rows) == [] and detector.current_label == "A"


def test_the_first_segment_follows_the_winner_silently():
    # B leads only after a slow start: the early back-and-forth is no alarm
    rows = [np.log([0.6, 0.5])] * 20 + [np.log([0.5, 0.6])] * 200
    detector = SwitchDetector(["A", "B"], threshold=12.0)
    assert run(detector, rows) == [] and detector.current_label == "B"


def test_a_look_alike_named_at_the_alarm_is_corrected():
    # after A, C and B both beat A; C a little more at first, B over the whole segment
    a, c_first, b_later = np.log([0.9, 0.3, 0.32]), np.log([0.3, 0.8, 0.85]), \
        np.log([0.3, 0.8, 0.75])
    rows = [a] * 300 + [c_first] * 30 + [b_later] * 300
    switches = run(SwitchDetector(["A", "B", "C"], threshold=10.0, margin=2.0), rows)
    assert [(s.previous, s.current, s.correction) for s in switches] == [
        ("A", "C", False), ("C", "B", True)]
    # C leads B by 30 · log(0.85/0.8) = 1.8 nats at most; B then gains log(0.8/0.75) a step
    lead = 30 * math.log(0.85 / 0.8)
    assert switches[1].step == pytest.approx(
        330 + (lead + 2.0) / math.log(0.8 / 0.75), abs=2)


def test_the_new_segment_starts_at_the_change_point_estimate():
    rows = [np.log([0.9, 0.3])] * 100 + [np.log([0.2, 0.6])] * 100
    detector = SwitchDetector(["A", "B"], threshold=5.0)
    switches = run(detector, rows)
    # S_B gains log 3 = 1.1 nats a step from step 101: above 5 at step 105
    assert [(s.current, s.step) for s in switches] == [("B", 105)]
    assert detector.segment_start == 100


def test_a_late_change_of_the_first_winner_is_no_longer_silent():
    # A leads by log(0.6/0.5) = 0.18 nats a step for 30 steps, then B by as much: B takes the
    # first segment's lead at step 61, before S_B reaches 12 nats: silently without settle
    # (and by default, whose settle is later)
    rows = [np.log([0.6, 0.5])] * 30 + [np.log([0.5, 0.6])] * 400
    assert run(SwitchDetector(["A", "B"], threshold=12.0), rows) == []
    detector = SwitchDetector(["A", "B"], threshold=12.0, settle=None)
    assert run(detector, rows) == [] and detector.current_label == "B"
    # frozen after step 20 (flip margin inf): the label stays A and the CUSUM watches it,
    # S_B crossing 12 nats after ceil(12 / 0.18) = 66 steps of B
    detector = SwitchDetector(["A", "B"], threshold=12.0, settle=20, flip_margin=math.inf)
    per_step = math.log(0.6 / 0.5)
    assert [(s.current, s.step) for s in run(detector, rows)] == [
        ("B", 30 + math.ceil(12 / per_step))]
    assert detector.segment_start == 30
    # a finite flip margin: the change of winner itself is reported, at the CUSUM's tau
    detector = SwitchDetector(["A", "B"], threshold=1e6, settle=20, flip_margin=0.0)
    assert [(s.current, s.step) for s in run(detector, rows)] == [("B", 61)]
    assert detector.segment_start == 30
    # before the burn-in ends the change stays silent
    detector = SwitchDetector(["A", "B"], threshold=12.0, settle=61, flip_margin=math.inf)
    assert run(detector, rows) == [] and detector.current_label == "B"


class ScriptedNamer:
    """A namer whose every segment (probed or current) scores ``per_step`` a step."""

    def __init__(self, per_step):
        self.per_step = np.asarray(per_step, float)
        self.reset()

    def reset(self):
        self.steps, self.start, self.active, self.probes = 0, 0, False, []

    def push(self, percept, action):
        self.steps += 1

    def keep(self, n):
        pass

    def probe(self, start):
        self.probes.append(start)
        self._start = start
        return self.per_step * (self.steps - start)

    def commit(self):
        self.start, self.active = self._start, True

    def restart(self, start):
        self.probe(start)
        self.commit()

    @property
    def totals(self):
        return self.per_step * (self.steps - self.start)


def test_the_namer_names_the_alarm_and_vetoes_it():
    # the fixed evidence says B took over at step 101; the namer's restarted models say C
    # (80 steps: B then still trails A in the first segment's fixed sums, by 22 nats)
    rows = [np.log([0.9, 0.3, 0.3])] * 100 + [np.log([0.2, 0.6, 0.3])] * 80
    namer = ScriptedNamer(np.log([0.3, 0.4, 0.5]))
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=namer, confirm=0)
    switches = [s for s in (detector.update(r, 0, 0) for r in rows) if s is not None]
    # S_B crosses 5 nats at step 105 (as without a namer); the namer names C from τ = 100
    assert [(s.previous, s.current, s.step) for s in switches] == [("A", "C", 105)]
    assert namer.probes[0] == 100 and detector.segment_start == 100
    # after it B still beats C in the fixed evidence: its later alarms are vetoed (the namer
    # says C), unless the CUSUM is debiased by B's steady lead in the segment
    assert len(namer.probes) > 1
    namer = ScriptedNamer(np.log([0.3, 0.4, 0.5]))
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=namer, debias=True,
                                confirm=0)
    assert [s.current for s in (detector.update(r, 0, 0) for r in rows) if s] == ["C"]
    assert namer.probes == [100]
    # a namer that still names A vetoes every alarm: S_B restarts, the label stays A
    namer = ScriptedNamer(np.log([0.6, 0.4, 0.3]))
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=namer, confirm=0)
    assert [s for s in (detector.update(r, 0, 0) for r in rows) if s] == []
    assert detector.current_label == "A" and len(namer.probes) > 10
    # without the veto the alarm names the CUSUM's B, which the namer then corrects to A
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, veto=False, confirm=0,
                              namer=ScriptedNamer(np.log([0.6, 0.4, 0.3])))
    switches = [s for s in (detector.update(r, 0, 0) for r in rows) if s is not None]
    assert [(s.current, s.correction) for s in switches[:2]] == [("B", False), ("A", True)]


class RowsNamer(ScriptedNamer):
    """A namer that scores a segment by the sums of given rows over its steps."""

    def __init__(self, rows):
        self.rows = np.asarray(rows, float)
        self.reset()

    def probe(self, start):
        self.probes.append(start)
        self._start = start
        return self.rows[start:self.steps].sum(axis=0)

    @property
    def totals(self):
        return self.rows[self.start:self.steps].sum(axis=0)


def test_an_alarm_waits_for_confirmation():
    a_steps, b_steps = np.log([0.6, 0.2, 0.2]), np.log([0.2, 0.6, 0.2])
    per_step = math.log(3)                       # B's lead a step in b_steps, A's in a_steps
    crossing = 100 + math.ceil(5.0 / per_step)   # S_B first exceeds 5 nats at step 105
    # a real switch at step 101: the alarm comes `confirm` steps after the CUSUM crossed,
    # still with the change point at step 100
    rows = [a_steps] * 100 + [b_steps] * 80
    for confirm in (0, 20):
        namer = RowsNamer(rows)
        detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=namer, confirm=confirm,
                                  settle=50)
        switches = [s for s in (detector.update(r, 0, 0) for r in rows) if s]
        assert [(s.current, s.step) for s in switches] == [("B", crossing + confirm)]
        assert detector.segment_start == 100 and namer.probes == [100]
        assert not switches[0].correction
    # 8 steps of B in a run of A: the CUSUM crosses, and without confirmation that is an
    # alarm; 20 steps later the namer gives the steps since the change point to A again
    rows = [a_steps] * 100 + [b_steps] * 8 + [a_steps] * 100
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=RowsNamer(rows),
                              confirm=0, settle=50)
    assert [s.current for s in (detector.update(r, 0, 0) for r in rows) if s][:1] == ["B"]
    namer = RowsNamer(rows)
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, namer=namer, confirm=20,
                              settle=50)
    assert [s for s in (detector.update(r, 0, 0) for r in rows) if s] == []
    assert detector.current_label == "A" and namer.probes == [100]
    # without a namer there is nothing to confirm with: alarms come at once
    detector = SwitchDetector(["A", "B", "C"], threshold=5.0, confirm=20, settle=50)
    assert detector.confirm == 0


def test_bad_parameters():
    with pytest.raises(LfoError):
        SwitchDetector(["A", "B"], confirm=-1)
    with pytest.raises(LfoError):
        SwitchDetector(["A", "B"], threshold=0)
    with pytest.raises(LfoError):
        SwitchDetector(["A", "B"], margin=-1)


@pytest.fixture(scope="module")
def models():
    train = recognition.training_traces(steps=300)
    return fit_models(train, ("recency", "x", "parity"), strength=0.5, adapt=0.3,
                      population=0.3)


def test_stream_fixed_log_proba_equals_batch(models):
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=200)
    traces = [Trace(x, y) for x, y in zip(result.percepts, result.actions)][::2]
    batch = context_log_proba(models, traces, adaptive=False)
    adaptive = context_log_proba(models, traces)
    stream = ContextStream(models)
    for trace, fixed, adapted in zip(traces, batch, adaptive):
        stream.reset()
        rows, adapted_rows = [], []
        for x, y in zip(trace.percepts.tolist(), trace.actions.tolist()):
            stream.update(x, y)
            rows.append(stream.last_fixed_log_proba)
            adapted_rows.append(stream.last_log_proba)
        np.testing.assert_allclose(np.array(rows).T, fixed, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(adapted_rows).T, adapted, rtol=0, atol=1e-9)
    # the fixed part is what adapt=0 predicts, and differs from the adaptive predictions
    no_adapt = fit_models(recognition.training_traces(steps=300), ("recency", "x", "parity"),
                          strength=0.5, adapt=0.0, population=0.3)
    np.testing.assert_allclose(context_log_proba(no_adapt, traces[:1])[0], batch[0],
                               rtol=0, atol=1e-12)
    assert np.abs(batch[0] - adaptive[0]).max() > 1e-3


def live_switches(stream, live, x, y, check=None) -> list:
    """Reset the stream and detector, feed them (x, y) as recognize does, return the switches
    (``check(switch or None)`` after every observation)."""
    stream.reset()
    live.reset()
    got = []
    for xt, yt in zip(x.tolist(), y.tolist()):
        stream.update(xt, yt)
        switch = live.update(stream.last_fixed_log_proba, xt, yt)
        if switch:
            got.append(switch)
        if check is not None:
            check(switch)
    return got


def synthetic_switch(steps: int = 300) -> Trace:
    """A synthetic switch: strategy 0's run on one test map, then strategy 4's, ``steps``
    each (the context features run on across the join)."""
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=steps)
    return Trace(np.concatenate([result.percepts[0], result.percepts[4]]),
                 np.concatenate([result.actions[0], result.actions[4]]))


@pytest.mark.parametrize("name_first", [False, True])
def test_stream_namer_equals_trace_namer(models, name_first):
    trace = synthetic_switch()
    x, y = trace.percepts, trace.actions
    labels = [m.label for m in models]
    fixed = context_log_proba(models, [trace], adaptive=False)[0]
    batch = SwitchDetector(labels, 5.0, namer=TraceNamer(models, trace), name_first=name_first)
    expected = [s for s in (batch.update(fixed[:, t]) for t in range(len(trace))) if s]
    stream = ContextStream(models)
    namer = StreamNamer(models, shared=stream)
    live = SwitchDetector(labels, 5.0, namer=namer, name_first=name_first)
    def check(switch):
        if switch:
            np.testing.assert_allclose(namer.totals, batch_totals(models, trace, namer),
                                       rtol=0, atol=1e-8)

    for _ in range(2):                      # reset: the same again
        got = live_switches(stream, live, x, y, check)
        assert got == expected and expected
        assert len(namer._buffer) <= live.steps - int(live._since.min())


@pytest.mark.parametrize("threshold", [5.0, 1e6])
def test_stream_glr_equals_trace_glr(models, threshold):
    result = recognition.test_traces(recognition.test_maps(n_maps=1), steps=300)
    x = np.concatenate([result.percepts[0], result.percepts[4], result.percepts[1]])
    y = np.concatenate([result.actions[0], result.actions[4], result.actions[1]])
    trace = Trace(x, y)
    labels = [m.label for m in models]
    fixed = context_log_proba(models, [trace], adaptive=False)[0]
    rule = dict(glr_threshold=3.0, settle=200, flip_margin=math.inf)
    batch = SwitchDetector(labels, threshold, namer=TraceNamer(models, trace),
                           glr=TraceGLR(models, trace, 25, 100), **rule)
    expected = [s for s in (batch.update(fixed[:, t]) for t in range(len(trace))) if s]
    stream = ContextStream(models)
    glr = StreamGLR(models, 25, 100)
    live = SwitchDetector(labels, threshold, namer=StreamNamer(models, shared=stream), glr=glr,
                          **rule)
    def bounded(_):
        assert len(glr.candidates()) <= 100 // 25 + 1

    for _ in range(2):
        got = live_switches(stream, live, x, y, bounded)
        assert got == expected and expected
    # the GLR's candidates are fresh models since tau: their totals are the batch segment's
    stream.reset()
    live.reset()
    for xt, yt in zip(x[:130].tolist(), y[:130].tolist()):
        stream.update(xt, yt)
        live.update(stream.last_fixed_log_proba, xt, yt)
    for tau, totals in glr.candidates():
        segment = Trace(x[tau:130], y[tau:130])
        np.testing.assert_allclose(totals, context_log_proba(models, [segment])[0].sum(axis=1),
                                   rtol=0, atol=1e-8)


def batch_totals(models, trace, namer):
    span = slice(namer.start, namer.steps)
    segment = Trace(trace.percepts[span], trace.actions[span])
    return context_log_proba(models, [segment])[0].sum(axis=1)

"""Fuzzing with hypothesis: the map parser, the model loader and the observation pipeline
raise nothing but the project's documented error type (roomba_sim.errors.LfoError)."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfo_recognizer.observations import ObservationPairer, discretize_ranges, velocity_to_action
from lfo_recognizer.pfa import PFA, ModelFileError
from roomba_sim.errors import LfoError, MapError
from roomba_sim.world import HEIGHT, WIDTH, parse_map

SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def valid_map_text() -> str:
    rows = ["#" * WIDTH] + ["#" + "." * (WIDTH - 2) + "#"] * (HEIGHT - 2) + ["#" * WIDTH]
    return "\n".join(rows) + "\n"


@SETTINGS
@given(st.text(max_size=3000))
def test_map_parser_random_text(text):
    try:
        grid = parse_map(text)
    except MapError as exc:
        assert "\n" not in str(exc)
    else:
        assert grid.occupied.shape == (HEIGHT, WIDTH)


@SETTINGS
@given(st.integers(0, len(valid_map_text()) - 1), st.characters())
def test_map_parser_single_mutation(position, char):
    text = valid_map_text()
    mutated = text[:position] + char + text[position + 1:]
    try:
        parse_map(mutated)
    except MapError:
        pass


def fitted_model_text(model: int) -> str:
    rng = np.random.default_rng(model)
    pfa = PFA(model=model, label="fuzz").fit((rng.integers(0, 16, 60), rng.integers(0, 4, 60)))
    return json.dumps(pfa.to_dict())


MODEL_TEXTS = [fitted_model_text(m) for m in (1, 2, 3)]


@SETTINGS
@given(st.sampled_from(MODEL_TEXTS), st.integers(0, 10_000), st.integers(0, 40),
       st.text(max_size=5))
def test_model_loader_mutations(text, position, cut, insert):
    position %= len(text)
    mutated = text[:position] + insert + text[position + cut:]
    try:
        pfa = PFA.from_dict(json.loads(mutated))
    except (json.JSONDecodeError, RecursionError):
        return  # PFA.load turns these into ModelFileError; checked below on files
    except ModelFileError as exc:
        assert "\n" not in str(exc)
        return
    assert pfa.n_states_ in (16, 256, 1024)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8),
                                                                      children, max_size=4),
    max_leaves=20)


@SETTINGS
@given(st.dictionaries(st.sampled_from(["format", "version", "memory_model", "label",
                                        "concatenate", "n_percepts", "n_actions", "n_traces",
                                        "state_counts", "state_action_counts",
                                        "transition_counts", "sha256"]), json_values))
def test_model_loader_random_documents(document):
    try:
        PFA.from_dict(document)
    except ModelFileError:
        pass


@SETTINGS
@given(st.binary(max_size=2000))
def test_model_file_random_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("m") / "model.json"
    path.write_bytes(data)
    try:
        PFA.load(path)
    except ModelFileError:
        pass


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@SETTINGS
@given(st.lists(floats, max_size=400), floats, floats, floats, floats, floats)
def test_discretiser_any_scan(ranges, angle_min, increment, range_min, range_max, threshold):
    try:
        bits = discretize_ranges(ranges, angle_min, increment, range_min, range_max, threshold)
    except LfoError:
        return
    assert 0 <= bits < 16


@SETTINGS
@given(floats, floats)
def test_velocity_any_value(vx, vy):
    try:
        action = velocity_to_action(vx, vy)
    except LfoError:
        assert not (math.isfinite(vx) and math.isfinite(vy)) or max(abs(vx), abs(vy)) < 1e-3
        return
    assert action in (0, 1, 2, 3)


@SETTINGS
@given(st.booleans(), st.lists(st.tuples(st.booleans(), st.integers(0, 15),
                                         st.integers(0, 50)), max_size=200))
def test_pairer_any_message_sequence(stamped, events):
    pairer = ObservationPairer(stamped=stamped)
    out = []
    for is_scan, value, stamp in events:
        out += (pairer.add_scan(value, stamp) if is_scan
                else pairer.add_command(value % 4, stamp))
    out += pairer.flush()
    assert pairer.stats.paired == len(out)
    if stamped:
        stamps = [o.stamp_ns for o in out]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    scans = sum(1 for e in events if e[0])
    assert len(out) <= scans


@SETTINGS
@given(st.floats(0.01, 5.0), st.integers(1, 20), st.booleans(),
       st.lists(st.tuples(st.booleans(), st.integers(0, 15), st.integers(0, 50),
                          st.floats(0.0, 1.0)), max_size=200))
def test_pairer_with_timeout_and_bound(timeout, max_pending, in_order, events):
    """Whatever arrives, whenever (in order or not): output in stamp order, each stamp once,
    never more than ``max_pending`` entries held, and every message accounted for."""
    clock = [0.0]
    pairer = ObservationPairer(stamped=True, pair_timeout=timeout, max_pending=max_pending,
                               clock=lambda: clock[0], in_order=in_order)
    out = []
    for is_scan, value, stamp, delay in events:
        clock[0] += delay
        out += (pairer.add_scan(value, stamp) if is_scan
                else pairer.add_command(value % 4, stamp))
        assert pairer.pending <= max_pending
        if delay > 0.5:
            out += pairer.expire()
    out += pairer.flush()
    stamps = [o.stamp_ns for o in out]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    s = pairer.stats
    assert s.paired == len(out)
    assert (2 * s.paired + s.unpaired_scans + s.unpaired_commands + s.duplicate_scans
            + s.duplicate_commands + s.late) == len(events)

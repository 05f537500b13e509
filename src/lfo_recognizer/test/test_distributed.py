"""Training as a map over bags and an exact reduce (lfo_recognizer.distributed).

The core (per-trace counts, from_counts, the junctions of --concatenate) is tested on synthetic
traces; the map over the shipped bags in this process and on a two-process LocalCluster.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from lfo_recognizer.distributed import (
    BagFailedError,
    BagSettings,
    ContextFamily,
    CountTables,
    PFAFamily,
    chunk_plan,
    chunk_size,
    count_bags,
    trace_edges,
    train_counts,
)
from lfo_recognizer.pfa import PFA, trace_counts
from lfo_recognizer.traces import Trace

BAGS = Path(__file__).resolve().parents[3] / "bags"


def random_traces(seed: int, lengths) -> list[Trace]:
    rng = np.random.default_rng(seed)
    return [Trace(rng.integers(0, 16, n), rng.integers(0, 4, n)) for n in lengths]


def summed(family: PFAFamily, traces: list[Trace]) -> CountTables:
    counts = [family.count(t) for t in traces]
    return sum(counts[1:], counts[0])


@pytest.mark.parametrize("model", [1, 2, 3])
def test_summed_trace_counts_give_the_fitted_pfa(model):
    traces = random_traces(model, [0, 1, 2, 3, 50, 400, 7])
    family = PFAFamily(model, label="X")
    built = family.build(summed(family, traces), len(traces))
    assert built.to_dict() == PFA(model, label="X").fit(traces).to_dict()


@pytest.mark.parametrize("model", [1, 2, 3])
@pytest.mark.parametrize("lengths", [[5, 9, 30], [0, 1, 2, 3, 1, 0, 40, 1, 2, 6, 3],
                                     [1] * 9, [2, 0, 2, 0, 2], [300]])
def test_concatenate_joins_the_bags_exactly(model, lengths):
    """--concatenate: per-bag counts + the junctions computed from the edges only."""
    traces = random_traces(sum(lengths) + model, lengths)
    family = PFAFamily(model, label="X", concatenate=True)
    counts = family.join(summed(family, traces),
                         [trace_edges(t, family.edge_steps) for t in traces])
    built = family.build(counts, len(traces))
    assert built.to_dict() == PFA(model, concatenate=True, label="X").fit(traces).to_dict()


def test_summed_context_counts_give_the_fitted_context_model():
    """The second family: the context model's counts add up over traces (and bags) exactly."""
    from lfo_recognizer.alphabets import load_alphabet
    from lfo_recognizer.context import ContextModel

    traces = random_traces(5, [0, 1, 2, 30, 400, 3])
    family = ContextFamily(label="X", alphabet="grid")
    parts = [family.count(t) for t in traces]
    built = family.build(sum(parts[1:], parts[0]), len(traces))
    fitted = ContextModel(label="X").fit(traces)
    fitted.alphabet_ = load_alphabet("grid").to_dict()
    assert built.to_dict() == fitted.to_dict()
    assert pickle.loads(pickle.dumps(parts[4])).n_steps == parts[4].n_steps


def test_count_tables_travel_as_their_non_zero_cells():
    tables = CountTables(trace_counts(random_traces(0, [200])[0], 3))
    dense = tables.tables["transition"]
    assert dense.size == 1024 * 4 * 16 and np.count_nonzero(dense) < 200
    wire = pickle.dumps(tables)
    assert len(wire) < 200 * 3 * 12 + 1000 < dense.nbytes
    back = pickle.loads(wire)
    assert all(np.array_equal(back.tables[k], v) and back.tables[k].shape == v.shape
               for k, v in tables.tables.items())
    doubled = (back + tables).tables
    assert np.array_equal(doubled["transition"], 2 * dense)


def test_chunks_balance_the_workers():
    assert chunk_size(36, 1) == 4 and chunk_size(720, 2) == 16 and chunk_size(3, 2) == 1
    for n, threads in [(720, 2), (72, 2), (36, 2), (3, 2), (1, 1), (1440, 4), (17, 1)]:
        plan = chunk_plan(n, threads)
        sizes = [stop - start for start, stop in plan]
        # every bag once, in order, in chunks of 1..16 that never grow
        assert [start for start, _ in plan] == [0, *np.cumsum(sizes)[:-1]] and sum(sizes) == n
        assert all(1 <= a <= 16 for a in sizes) and sizes == sorted(sizes, reverse=True)
        # the last chunks are single bags: no worker waits long for another's last chunk
        assert sizes[-1] == 1 and sum(sizes[-2 * threads:]) <= 2 * threads + 2
    assert [b - a for a, b in chunk_plan(720, 2)[:40]] == [16] * 40


# ------------------------------------------------------------------------------ real bags
pytest.importorskip("rclpy")


def serial_models(paths, models=(1, 2, 3), concatenate=False) -> dict[str, dict]:
    from lfo_recognizer.bags import read_traces
    traces, _ = read_traces(paths)
    return {f"model{m}": PFA(m, concatenate, "ALL").fit(traces).to_dict() for m in models}


def test_serial_map_equals_fit_on_all_traces():
    paths = sorted(BAGS.iterdir())[:7]
    for concatenate in (False, True):
        families = [PFAFamily(m, "ALL", concatenate) for m in (1, 2, 3)]
        result = train_counts(paths, families)
        assert result.bags == 7 and result.steps == 7 * 1500
        assert {k: v.to_dict() for k, v in result.models.items()} == serial_models(
            paths, concatenate=concatenate)


def test_a_bad_bag_is_named_or_skipped(tmp_path):
    bad = tmp_path / "broken_bag"
    bad.mkdir()
    (bad / "broken_bag_0.mcap").write_bytes(b"not an mcap file at all")
    good = sorted(BAGS.iterdir())[:2]
    families = [PFAFamily(1, "ALL")]
    with pytest.raises(BagFailedError, match=r"broken_bag.*not an MCAP file.*--skip-bad"):
        train_counts([good[0], bad, good[1]], families)
    seen = []
    result = train_counts([good[0], bad, good[1]], families, skip_bad=True,
                          on_failure=seen.append)
    assert result.bags == 2 and [f.path for f in seen] == [str(bad)]
    assert result.models["model1"].to_dict() == serial_models(good, (1,))["model1"]
    chunk = count_bags([str(bad)], BagSettings(), families)
    assert chunk.counts == {} and "bad magic" in chunk.bags[0].message


def test_local_cluster_is_bit_identical_with_bounded_chunks(tmp_path):
    """Two worker processes; every bag twice, so there are more chunks than the window."""
    paths = [p for p in sorted(BAGS.iterdir()) if p.name != "diff_drive"] * 2   # grid bags
    families = [PFAFamily(m, "ALL") for m in (1, 2, 3)] + [ContextFamily("ALL")]
    seen = []
    result = train_counts(paths, families, workers=2, on_bag=seen.append)
    assert result.bags == len(paths) == len(seen)
    serial = train_counts(paths, families)
    for name, model in result.models.items():
        a, b = tmp_path / f"w.{name}.json", tmp_path / f"s.{name}.json"
        model.save(a)
        serial.models[name].save(b)
        assert a.read_bytes() == b.read_bytes()


def test_context_family_takes_contexts_and_hyper_parameters():
    """What ``experiment --world diff_drive`` selects reaches the model ContextFamily builds."""
    from lfo_recognizer.context import ContextModel

    traces = random_traces(6, [50, 300, 7])
    params = {"strength": 2.0, "adapt": 1.0, "population": 0.7}
    family = ContextFamily("X", "grid", ("recency", "parity", "prev_run_log2"), **params)
    parts = [family.count(t) for t in traces]
    built = family.build(sum(parts[1:], parts[0]), len(traces))
    fitted = ContextModel(("recency", "parity", "prev_run_log2"), label="X", alphabet="grid",
                          **params).fit(traces)
    assert built.contexts == ("recency", "parity", "prev_run_log2")
    assert (built.strength, built.adapt, built.population) == (2.0, 1.0, 0.7)
    assert built.to_dict() == fitted.to_dict()


def test_train_context_defaults_follow_the_alphabet(tmp_path):
    """--alphabet diff_drive: the diff-drive experiment's selection; grid: the grid's; what is
    given on the command line wins, parameter by parameter."""
    from lfo_recognizer import train
    from lfo_recognizer.context import DEFAULT_CONTEXTS, ContextModel
    from lfo_recognizer.diff_drive import DIFF_DRIVE_CONTEXT_PARAMS, DIFF_DRIVE_CONTEXTS

    assert DIFF_DRIVE_CONTEXTS != DEFAULT_CONTEXTS
    bag = BAGS / "diff_drive" / "CRASH_world101"
    assert train.main([str(bag), "--label", "CRASH", "--out", str(tmp_path / "dd"), "--model",
                       "1", "--alphabet", "diff_drive", "--quiet"]) == 0
    model = ContextModel.load(tmp_path / "dd" / "CRASH.context.json")
    assert model.contexts == DIFF_DRIVE_CONTEXTS
    assert {k: getattr(model, k) for k in DIFF_DRIVE_CONTEXT_PARAMS} == DIFF_DRIVE_CONTEXT_PARAMS
    assert train.main([str(bag), "--label", "CRASH", "--out", str(tmp_path / "mixed"),
                       "--model", "1", "--alphabet", "diff_drive", "--context-params",
                       "adapt=1", "--quiet"]) == 0
    model = ContextModel.load(tmp_path / "mixed" / "CRASH.context.json")
    assert (model.contexts, model.strength, model.adapt) == (
        DIFF_DRIVE_CONTEXTS, DIFF_DRIVE_CONTEXT_PARAMS["strength"], 1.0)
    grid_bag = sorted(p.parent for p in BAGS.glob("CRASH_*/metadata.yaml"))[0]
    assert train.main([str(grid_bag), "--label", "CRASH", "--out", str(tmp_path / "grid"),
                       "--model", "1", "--quiet"]) == 0
    # the grid's default is the chain mixture, its first chain the grid's selection
    from lfo_recognizer.context import load_context_model
    from lfo_recognizer.mixture import DEFAULT_CHAINS, ChainMixture
    mixture = load_context_model(tmp_path / "grid" / "CRASH.context.json")
    assert isinstance(mixture, ChainMixture) and mixture.chains == DEFAULT_CHAINS
    assert mixture.chains[0] == DEFAULT_CONTEXTS
    assert train.main([str(grid_bag), "--label", "CRASH", "--out", str(tmp_path / "one"),
                       "--model", "1", "--contexts", "x,y1", "--quiet"]) == 0
    assert ContextModel.load(tmp_path / "one" / "CRASH.context.json").contexts == ("x", "y1")
    assert train.main([str(grid_bag), "--label", "CRASH", "--out", str(tmp_path / "two"),
                       "--model", "1", "--chains", "x,y1;recency,x", "--quiet"]) == 0
    assert load_context_model(tmp_path / "two" / "CRASH.context.json").chains == (
        ("x", "y1"), ("recency", "x"))


def test_train_cli_contexts_and_params(tmp_path, capsys):
    from lfo_recognizer import train
    from lfo_recognizer.context import ContextModel

    bag = BAGS / "diff_drive" / "CRASH_world101"
    assert train.main([str(bag), "--label", "CRASH", "--out", str(tmp_path), "--model", "1",
                       "--alphabet", "diff_drive", "--contexts", "recency,parity,y1",
                       "--context-params", "strength=2,adapt=1", "--quiet"]) == 0
    model = ContextModel.load(tmp_path / "CRASH.context.json")
    assert model.contexts == ("recency", "parity", "y1")
    assert (model.strength, model.adapt, model.population) == (2.0, 1.0, 0.3)
    assert "recency < parity < y1; strength 2, adapt 1, population 0.3" in capsys.readouterr().out
    for bad, message in ((["--contexts", "recency,speed"], "unknown context feature 'speed'"),
                         (["--contexts", "x,x"], "must be distinct"),
                         (["--context-params", "strenght=1"], "NAME=VALUE with NAME one of"),
                         (["--context-params", "population=2"], "population in [0, 1]")):
        with pytest.raises(SystemExit) as info:
            train.main([str(bag), "--label", "C", "--out", str(tmp_path), *bad])
        assert info.value.code == 2
        assert message in capsys.readouterr().err

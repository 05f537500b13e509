"""Training as a map over bags and an exact reduce, in this process or on a Dask cluster.

Every model family trained from bags here is a sum of per-trace counts, so training is

* **map**: bag -> its trace (:func:`lfo_recognizer.bags.extract_observations`, the shared
  observation pipeline) -> the trace's counts, one per family (:meth:`CountFamily.count`),
  summed over a chunk of bags on the worker and sent back compact (:class:`CountTables`
  pickle as their non-zero cells);
* **reduce**: add the counts (integers: exact, in any order), then build each model from its
  sums (:meth:`CountFamily.build`).

The models are bit-identical to fitting on all traces in one process, because the counts are.
Only counts and per-bag statistics travel; the driver holds one sum per family and at most
``WINDOW_PER_THREAD`` tasks per worker thread in flight, so its memory does not grow with the
number of bags.

A family is any object with ``suffix`` (file-name part), ``count(trace)`` (counts that add
with ``+``) and ``build(counts, n_traces) -> estimator``; :class:`PFAFamily` is the PFA's (and with
``concatenate=True`` also joins consecutive bags exactly, see :meth:`PFAFamily.join`).

Where: ``workers=None, scheduler=None`` runs the map in this process; ``workers=N`` starts a
``dask.distributed.LocalCluster`` of N single-threaded processes; ``scheduler="tcp://host:port"``
uses a running cluster (``dask scheduler`` + ``dask worker``, see docs/fleet.md), whose workers
must see the bag paths (shared storage) and import this package (the ROS environment).

Dask is chosen over :mod:`concurrent.futures` / :mod:`multiprocessing` because the same code
then scales from one machine's cores to a cluster of machines, with its scheduler handling
worker loss and placement.
"""

from __future__ import annotations

import contextlib
import importlib
import itertools
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lfo_recognizer.alphabets import load_alphabet
from lfo_recognizer.context import (
    DEFAULT_ADAPT,
    DEFAULT_CONTEXTS,
    DEFAULT_POPULATION,
    DEFAULT_RUN_CAP,
    DEFAULT_STRENGTH,
    ContextCounts,
    ContextModel,
    context_keys,
    count_arrays,
    feature_sizes,
    trace_features,
)
from lfo_recognizer.context import trace_counts as context_trace_counts
from lfo_recognizer.observations import DEFAULT_OBSTACLE_RANGE, PairingStats
from lfo_recognizer.pfa import PFA, trace_counts
from lfo_recognizer.traces import Trace, concatenate, first_state_index
from roomba_sim.errors import LfoError

#: Tasks (chunks of bags) in flight per worker thread: bounds the driver's memory, keeps the
#: workers busy.
WINDOW_PER_THREAD = 4


class BagFailedError(LfoError):
    """A bag could not be read; the run stops unless bad bags are skipped."""


@dataclass(frozen=True)
class BagSettings:
    """How a bag becomes a trace (the options of ``train`` and ``fit``)."""

    scan_topic: str = "scan"
    cmd_topic: str = "cmd_vel"
    obstacle_range: float = DEFAULT_OBSTACLE_RANGE
    alphabet: Any = None                      # an Alphabet, a preset name or None (grid)


class CountFamily(Protocol):
    """A model family fitted from the sum of per-trace count tables."""

    suffix: str

    def count(self, trace: Trace) -> Any:
        """The counts of one trace: an object that adds with ``+``, exactly, and pickles
        compactly (e.g. :class:`CountTables`)."""

    def build(self, counts: Any, n_traces: int) -> Any:
        """The fitted model from the counts summed over ``n_traces`` traces."""


@dataclass(frozen=True)
class PFAFamily:
    """The PFA of one memory model (:mod:`lfo_recognizer.pfa`) as a count family."""

    model: int
    label: str = ""
    concatenate: bool = False
    alphabet: Any = None                      # an Alphabet, a preset name or None (grid)

    @property
    def suffix(self) -> str:
        return f"model{self.model}"

    @property
    def edge_steps(self) -> int:
        """Steps at each end of a trace a junction with its neighbour can involve."""
        return first_state_index(self.model) + 1 if self.concatenate else 0

    def count(self, trace: Trace) -> CountTables:
        return CountTables(trace_counts(trace, self.model))

    def build(self, counts: CountTables, n_traces: int) -> PFA:
        alphabet = load_alphabet(self.alphabet)
        return PFA.from_counts(counts.tables, 1 if self.concatenate else n_traces, self.model,
                               self.concatenate, self.label, self.alphabet,
                               alphabet.n_percepts, alphabet.n_actions)

    def join(self, counts: CountTables, edges: Sequence[Trace]) -> CountTables:
        """Add what concatenating the traces in order adds to their own counts.

        ``edges`` are the traces' :func:`trace_edges` in bag order. A state or transition that
        straddles the junction of trace i with trace i+1 spans at most ``edge_steps`` steps on
        each side, so it is counted by counts(carry + head) - counts(carry) - counts(head),
        where carry is the last ``edge_steps`` steps of everything before the junction (more
        than one bag when bags are short) and head the first steps of trace i+1.
        """
        k = self.edge_steps
        carry: Trace | None = None
        for head, tail in edges:
            if not len(head):
                continue
            if carry is not None:
                joint = trace_counts(concatenate([carry, head]), self.model)
                alone = (trace_counts(carry, self.model), trace_counts(head, self.model))
                counts = CountTables({name: table + joint[name] - alone[0][name]
                                      - alone[1][name] for name, table in counts.tables.items()})
            if tail is None:                       # a short trace: head is the whole of it
                merged = head if carry is None else concatenate([carry, head])
            else:
                merged = tail
            carry = _steps(merged, slice(-k, None))
        return counts


@dataclass(frozen=True)
class ContextFamily:
    """The adaptive context model (:mod:`lfo_recognizer.context`) as a count family: its
    finest-level counts add up exactly over traces
    (:class:`~lfo_recognizer.context.ContextCounts`). Contexts and hyper-parameters default
    to those the grid experiment selected; pass what ``experiment --world diff_drive``
    selected for a differential-drive robot."""

    label: str = ""
    alphabet: Any = None                      # an Alphabet, a preset name or None (grid)
    contexts: tuple[str, ...] = DEFAULT_CONTEXTS
    strength: float = DEFAULT_STRENGTH
    adapt: float = DEFAULT_ADAPT
    population: float = DEFAULT_POPULATION
    discount: float = 0.0                     # ContextModel.discount (0: off)

    @property
    def suffix(self) -> str:
        return "context"

    def count(self, trace: Trace) -> ContextCounts:
        return context_trace_counts(trace, self.contexts, trace.n_percepts, trace.n_actions,
                                    DEFAULT_RUN_CAP, cache=False)   # each bag is seen once

    def build(self, counts: ContextCounts, n_traces: int) -> ContextModel:
        model = ContextModel.from_counts(counts, label=self.label, strength=self.strength,
                                         adapt=self.adapt, population=self.population,
                                         discount=self.discount)
        alphabet = load_alphabet(self.alphabet)
        if (alphabet.n_percepts, alphabet.n_actions) != (counts.n_percepts, counts.n_actions):
            raise LfoError(f"traces have {counts.n_percepts} percepts and {counts.n_actions} "
                           f"actions but alphabet {alphabet.name!r} has {alphabet.n_percepts} "
                           f"and {alphabet.n_actions}")
        model.alphabet_ = alphabet.to_dict()
        return model


class ChainCounts:
    """Finest-level counts #(c_K, a) under each of several chains, as sorted arrays.

    The chain mixture's count family sums tables of nine chains per bag, then per chunk on
    the driver: as arrays (sorted context keys, counts per action) a sum is a numpy merge and
    a pickle is two arrays per chain, where a :class:`~lfo_recognizer.context.ContextCounts`
    (one small array per context in a dict) costs a Python step per context for both."""

    def __init__(self, specs: Sequence[tuple], keys: Sequence[np.ndarray],
                 counts: Sequence[np.ndarray], n_traces: int):
        self.specs, self.keys, self.counts = list(specs), list(keys), list(counts)
        self.n_traces = n_traces

    @classmethod
    def of_trace(cls, trace: Trace, chains: Sequence[Sequence[str]], run_cap: int
                 ) -> ChainCounts:
        """One trace's counts under every chain (its context features computed once)."""
        n_x, n_y = trace.n_percepts, trace.n_actions
        specs, keys, counts = [], [], []
        feats = None
        for chain in chains:
            chain = tuple(chain)
            specs.append((chain, n_x, n_y, run_cap))
            if len(trace) == 0:
                keys.append(np.zeros(0, np.int64))
                counts.append(np.zeros((0, n_y), np.int64))
                continue
            if feats is None:
                feats = {k: v[0] for k, v in trace_features(trace.percepts, trace.actions,
                                                            n_x, n_y, run_cap).items()}
            contexts, table = count_arrays(
                context_keys(feats, chain, feature_sizes(chain, n_x, n_y, run_cap)),
                trace.actions, n_y)
            keys.append(contexts)
            counts.append(table)
        return cls(specs, keys, counts, 1)

    def __add__(self, other: ChainCounts) -> ChainCounts:
        out = ChainCounts(self.specs, self.keys, self.counts, self.n_traces)
        out += other
        return out

    def __iadd__(self, other: ChainCounts) -> ChainCounts:
        if self.specs != other.specs:
            raise LfoError("cannot add the counts of different chains or alphabets")
        for c, (keys, counts) in enumerate(zip(other.keys, other.counts)):
            union = np.union1d(self.keys[c], keys)
            table = np.zeros((union.size, counts.shape[1]), np.int64)
            table[np.searchsorted(union, self.keys[c])] += self.counts[c]
            table[np.searchsorted(union, keys)] += counts
            self.keys[c], self.counts[c] = union, table
        self.n_traces += other.n_traces
        return self

    def to_counts(self) -> list[ContextCounts]:
        """The tables as :class:`~lfo_recognizer.context.ContextCounts`, one per chain."""
        return [ContextCounts(*spec, dict(zip(keys.tolist(), counts.copy())), self.n_traces)
                for spec, keys, counts in zip(self.specs, self.keys, self.counts)]


@dataclass(frozen=True)
class MixtureFamily:
    """The chain mixture (:mod:`lfo_recognizer.mixture`) as a count family: one count table
    per chain (:class:`ChainCounts`), each adding up exactly over traces. Writes the same
    ``NAME.context.json`` a :class:`ContextFamily` does (version 3)."""

    label: str = ""
    alphabet: Any = None
    chains: tuple[tuple[str, ...], ...] = ()
    strength: float = DEFAULT_STRENGTH
    adapt: float = DEFAULT_ADAPT
    population: float = DEFAULT_POPULATION
    discount: float = 0.0

    @property
    def suffix(self) -> str:
        return "context"

    def count(self, trace: Trace) -> ChainCounts:
        return ChainCounts.of_trace(trace, self.chains, DEFAULT_RUN_CAP)

    def build(self, counts: ChainCounts, n_traces: int):
        from lfo_recognizer.mixture import ChainMixture

        alphabet = load_alphabet(self.alphabet)
        tables = counts.to_counts()
        first = tables[0]
        if (alphabet.n_percepts, alphabet.n_actions) != (first.n_percepts, first.n_actions):
            raise LfoError(f"traces have {first.n_percepts} percepts and {first.n_actions} "
                           f"actions but alphabet {alphabet.name!r} has {alphabet.n_percepts} "
                           f"and {alphabet.n_actions}")
        model = ChainMixture.from_counts(tables, label=self.label,
                                         strength=self.strength, adapt=self.adapt,
                                         population=self.population, discount=self.discount)
        for component in model.components_:
            component.alphabet_ = alphabet.to_dict()
        model.alphabet_ = alphabet.to_dict()
        return model


def trace_edges(trace: Trace, k: int) -> tuple[Trace, Trace | None]:
    """(first k steps, last k steps) of a trace; (whole trace, None) if it has <= 2k steps."""
    if len(trace) <= 2 * k:
        return trace, None
    return _steps(trace, slice(None, k)), _steps(trace, slice(-k, None))


def _steps(trace: Trace, part: slice) -> Trace:
    return Trace(trace.percepts[part], trace.actions[part], trace.n_percepts, trace.n_actions)


# ------------------------------------------------------------------------------ map
class CountTables:
    """Named integer count tables of fixed shapes that add up (the PFA's #q, #(q, a),
    #(q, a, x')). Pickled as their non-zero cells only: what travels from a worker."""

    def __init__(self, tables: dict[str, np.ndarray]):
        self.tables = {name: np.asarray(t, dtype=np.int64) for name, t in tables.items()}

    def __add__(self, other: CountTables) -> CountTables:
        if self.tables.keys() != other.tables.keys():
            raise LfoError("count tables of different families cannot be added")
        return CountTables({name: t + other.tables[name] for name, t in self.tables.items()})

    def __getstate__(self) -> dict:
        state = {}
        for name, table in self.tables.items():
            flat = table.reshape(-1)
            index = np.flatnonzero(flat)
            state[name] = (table.shape, index.astype(np.int32), flat[index])
        return state

    def __setstate__(self, state: dict) -> None:
        self.tables = {}
        for name, (shape, index, count) in state.items():
            table = np.zeros(int(np.prod(shape)), dtype=np.int64)
            table[index] = count
            self.tables[name] = table.reshape(shape)


@dataclass
class BagFailure:
    """A bag that could not be read, with its one-line reason."""

    path: str
    message: str

    def line(self) -> str:
        text = self.message if self.message.startswith(self.path) else \
            f"{self.path}: {self.message}"
        return text.splitlines()[0] if text else self.path


@dataclass
class BagSummary:
    """What one bag gave besides its counts (small: it travels back)."""

    path: str
    stats: Any                                    # lfo_recognizer.bags.BagTraceStats
    steps: int
    edges: tuple[Trace, Trace | None] | None = None


@dataclass
class ChunkCounts:
    """The map result of a few consecutive bags: per-bag summaries (or failures) and the sum
    of their count tables per family, sparse."""

    bags: list[BagSummary | BagFailure]
    counts: dict[str, Any]                        # family suffix -> summed counts


def read_bag_trace(path: str, settings: BagSettings):
    """(trace, BagTraceStats) of one bag (runs on a worker)."""
    from lfo_recognizer.bags import extract_observations
    from lfo_recognizer.observations import observations_to_trace

    alphabet = load_alphabet(settings.alphabet, settings.obstacle_range)
    observations, stats = extract_observations(path, settings.scan_topic, settings.cmd_topic,
                                               alphabet=alphabet)
    return observations_to_trace(observations, alphabet), stats


def count_bags(paths: Sequence[str], settings: BagSettings, families: Sequence[CountFamily]
               ) -> ChunkCounts:
    """The map step: bags -> their summed count tables (a failed bag adds nothing)."""
    k = max([getattr(f, "edge_steps", 0) for f in families] + [0])
    sums: dict[str, Any] = {}
    bags: list[BagSummary | BagFailure] = []
    for path in paths:
        try:
            trace, stats = read_bag_trace(path, settings)
            counts = {f.suffix: f.count(trace) for f in families}
        except LfoError as exc:
            bags.append(BagFailure(str(path), str(exc)))
            continue
        for suffix, part in counts.items():
            if suffix in sums:
                sums[suffix] += part        # in place where the family's counts allow it
            else:
                sums[suffix] = part
        bags.append(BagSummary(str(path), stats, len(trace), trace_edges(trace, k) if k
                               else None))
    return ChunkCounts(bags, sums)


def read_bags(paths: Sequence[str], settings: BagSettings) -> list:
    """Map step of learners that need every training pair: bags -> [(trace, stats)]."""
    out = []
    for path in paths:
        try:
            out.append(read_bag_trace(path, settings))
        except LfoError as exc:
            out.append(BagFailure(str(path), str(exc)))
    return out


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: on a new LocalCluster of ``workers`` processes, or connected
    to ``scheduler``; None (run in this process) when neither is given."""
    if workers is None and scheduler is None:
        yield None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:                                  # pragma: no cover - pinned dependency
        raise LfoError("--workers/--scheduler need dask[distributed]; install "
                       "requirements.txt") from None
    import logging
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise LfoError(f"cannot reach the Dask scheduler {scheduler} ({exc}); start one "
                           f"with 'dask scheduler' and give its tcp://HOST:PORT") from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise LfoError(f"--workers {workers}: give at least 1")
    import dask

    # Forked workers inherit the bag reader and rclpy's serialisation, imported here first
    # (no DDS: rclpy is not initialised); spawned ones import them again, which took 2-20 s
    # per worker on the loaded 2-core machine, more than reading 700 bags.
    with contextlib.suppress(ImportError):
        importlib.import_module("rclpy.serialization")
    importlib.import_module("lfo_recognizer.bags")
    scratch = tempfile.mkdtemp(prefix="lfo-dask-")
    # Our tasks are uniform and short-lived: no statistical profiler (it samples every 10 ms),
    # slower health ticks and no work stealing cut the cluster's idle CPU about 4x (3 % to
    # under 1 % of a core per worker), which on 2 shared cores is taken from the bags.
    quiet = {"distributed.worker.multiprocessing-method": "fork",
             "distributed.worker.profile.enabled": False,
             "distributed.admin.tick.interval": "1s",
             "distributed.admin.system-monitor.interval": "2s",
             "distributed.scheduler.work-stealing": False}
    # memory_limit=0: no memory monitor polling each worker's RSS 10 times a second (in the
    # worker and in its nanny, i.e. the driver): a task holds one chunk's counts, nothing to
    # spill or pause for.
    with dask.config.set(quiet):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR,
                               local_directory=scratch, memory_limit=0)
    client = Client(cluster)
    client.run(freeze_gc)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
        with contextlib.suppress(OSError):
            import shutil
            shutil.rmtree(scratch)


#: Most bags in one task: a task of 16 bags takes about a second, so the scheduler's per-task
#: cost (a few ms) is under 1 % of it.
MAX_CHUNK = 16


def chunk_size(n_bags: int, threads: int) -> int:
    """Bags per task of the serial map: about 8 chunks per thread, at most ``MAX_CHUNK``."""
    return max(1, min(MAX_CHUNK, n_bags // (8 * max(threads, 1))))


def chunk_plan(n_bags: int, threads: int) -> list[tuple[int, int]]:
    """(start, stop) of consecutive chunks covering the bags, for ``threads`` worker threads.

    Guided self-scheduling: each chunk holds the not yet planned bags / (2 x threads), at most
    ``MAX_CHUNK`` and at least 1. Most tasks are full size; near the end they shrink to single
    bags, so no worker waits long for another's last chunk (with fixed chunks of 16 bags, about
    half a chunk, 0.4 s, on average).
    """
    plan, start, threads = [], 0, max(threads, 1)
    while start < n_bags:
        size = max(1, min(MAX_CHUNK, -(-(n_bags - start) // (2 * threads))))
        plan.append((start, start + size))
        start += size
    return plan


def freeze_gc() -> None:
    """Move every object this process holds to the garbage collector's permanent generation
    (:func:`gc.freeze`); run once on each local worker after its start.

    A worker holds the modules and state inherited from the forked driver and its own, about
    80,000 long-lived objects, twice as many as a serial ``train``. The map step allocates many
    short-lived objects, so full collections run every few bags, and without this each walks
    them all.
    """
    import gc
    gc.collect()
    gc.freeze()


def map_bags(function: Callable, paths: Sequence[str | os.PathLike], *args,
             client=None, progress: bool = False) -> Iterator[tuple[int, Any]]:
    """Yield (i, function(paths[i:j], *args)) for consecutive chunks of the bags, in
    completion order (in order without ``client``).

    At most ``WINDOW_PER_THREAD`` chunks per worker thread are in flight, so the driver's
    memory is bounded. An exception on a worker (or a lost worker) becomes a
    :class:`BagFailedError` naming the chunk's bags.
    """
    from tqdm import tqdm

    paths = [str(p) for p in paths]
    bar = tqdm(total=len(paths), unit="bag", desc="bags", file=sys.stderr,
               disable=None if progress else True, dynamic_ncols=True)  # None: on a tty only
    try:
        if client is None:
            n = chunk_size(len(paths), 1)
            for i in range(0, len(paths), n):
                result = function(paths[i:i + n], *args)
                bar.update(len(paths[i:i + n]))
                yield i, result
            return
        yield from _map_on_cluster(function, paths, args, client, bar)
    finally:
        bar.close()


def _map_on_cluster(function, paths, args, client, bar):
    from distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    chunks = iter(chunk_plan(len(paths), threads))
    span_of = {}             # settings and families are small: they go with each task
    tag = f"{os.getpid()}-{id(span_of)}"

    def submit(span):
        start, stop = span
        future = client.submit(function, paths[start:stop], *args, pure=False,
                               key=f"lfo-bags-{start}-{tag}")
        span_of[future.key] = span
        return future

    futures = as_completed([submit(span) for span in itertools.islice(
        chunks, WINDOW_PER_THREAD * threads)])
    try:
        for future in futures:
            start, stop = span_of.pop(future.key)
            try:
                result = future.result()
            except Exception as exc:        # the worker raised or died: name the bags
                names = ", ".join(paths[start:stop])
                raise BagFailedError(f"{names}: {type(exc).__name__}: "
                                     f"{str(exc).splitlines()[0] if str(exc) else ''}"
                                     ) from None
            future.release()
            bar.update(stop - start)
            nxt = next(chunks, None)
            if nxt is not None:
                futures.add(submit(nxt))
            yield start, result
    finally:
        for future in list(futures.futures):
            future.cancel()


def check_bag(entry, skip_bad: bool, on_failure: Callable[[BagFailure], None] | None) -> bool:
    """True for a bag that was read; a :class:`BagFailure` raises unless ``skip_bad``."""
    if not isinstance(entry, BagFailure):
        return True
    if not skip_bad:
        raise BagFailedError(f"{entry.line()} (pass --skip-bad to leave it out)")
    if on_failure is not None:
        on_failure(entry)
    return False


# ------------------------------------------------------------------------------ reduce
@dataclass
class TrainingResult:
    """What training over many bags gave: the models and the totals of what was read."""

    models: dict[str, Any]
    bags: int = 0
    steps: int = 0
    skipped: list[BagFailure] = field(default_factory=list)
    pairing: PairingStats = field(default_factory=PairingStats)
    truncated: int = 0


def train_counts(paths: Sequence[str | os.PathLike], families: Sequence[CountFamily],
                 settings: BagSettings = BagSettings(), workers: int | None = None,
                 scheduler: str | None = None, skip_bad: bool = False,
                 progress: bool = False,
                 on_bag: Callable[[Any], None] | None = None,
                 on_failure: Callable[[BagFailure], None] | None = None) -> TrainingResult:
    """Fit every family from the bags: map :func:`count_bags`, add the tables, build.

    ``on_bag(stats)`` is called with each bag's ``BagTraceStats`` as it arrives (completion
    order on a cluster).
    """
    from lfo_recognizer.bags import expand_bag_paths

    bags = [str(p) for p in expand_bag_paths(paths)]
    families = list(families)
    if len({f.suffix for f in families}) != len(families):
        raise LfoError("two model families with one file suffix")
    totals: dict[str, Any] = {}
    edges: dict[int, tuple] = {}
    result = TrainingResult({})

    def skipped(failure: BagFailure) -> None:
        result.skipped.append(failure)
        if on_failure is not None:
            on_failure(failure)


    with dask_client(workers, scheduler) as client:
        for first, chunk in map_bags(count_bags, bags, settings, families, client=client,
                                     progress=progress):
            for suffix, part in chunk.counts.items():
                if suffix in totals:
                    totals[suffix] += part
                else:
                    totals[suffix] = part
            for i, bag in enumerate(chunk.bags, start=first):
                if not check_bag(bag, skip_bad, skipped):
                    continue
                if bag.edges is not None:
                    edges[i] = bag.edges
                result.bags += 1
                result.steps += bag.steps
                _add_pairing(result.pairing, bag.stats.pairing)
                result.truncated += bool(bag.stats.truncated)
                if on_bag is not None:
                    on_bag(bag.stats)
    if result.bags == 0:
        raise BagFailedError(f"none of the {len(bags)} bag(s) could be read")
    for family in families:
        counts = totals[family.suffix]
        if getattr(family, "edge_steps", 0):
            counts = family.join(counts, [edges[i] for i in sorted(edges)])
        result.models[family.suffix] = family.build(counts, result.bags)
    return result


def _add_pairing(total: PairingStats, part: PairingStats) -> None:
    for name, value in vars(part).items():
        if isinstance(value, int):
            setattr(total, name, getattr(total, name) + value)


def read_traces_mapped(paths: Sequence[str | os.PathLike],
                       settings: BagSettings = BagSettings(), workers: int | None = None,
                       scheduler: str | None = None, skip_bad: bool = False,
                       progress: bool = False,
                       on_failure: Callable[[BagFailure], None] | None = None):
    """(traces, stats) of the bags in bag order, read on the cluster (for learners that need
    every training pair, e.g. ``lfo_cloner fit``): the traces travel, not count tables."""
    from lfo_recognizer.bags import expand_bag_paths

    bags = [str(p) for p in expand_bag_paths(paths)]
    found: dict[int, tuple] = {}
    with dask_client(workers, scheduler) as client:
        for first, chunk in map_bags(read_bags, bags, settings, client=client,
                                     progress=progress):
            for i, entry in enumerate(chunk, start=first):
                if check_bag(entry, skip_bad, on_failure):
                    found[i] = entry
    order = sorted(found)
    return [found[i][0] for i in order], [found[i][1] for i in order]


__all__ = ["BagFailedError", "BagFailure", "BagSettings", "ChainCounts", "CountFamily",
           "CountTables", "MixtureFamily",
           "PFAFamily", "TrainingResult", "count_bags", "dask_client", "map_bags",
           "read_traces_mapped", "train_counts", "trace_edges"]

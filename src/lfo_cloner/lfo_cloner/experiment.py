"""The behavioural cloning experiment of §3.5: Tables 4, 5 and 6 for memory models 1–3.

Every learner (PFA, DT, PNN, KNN, RProp, NB) is trained per strategy on the six training-map
traces (9000 steps; the PFA counts inside each trace, the baselines use every (q, y) pair), then
tested on the recognition experiment's 100 random maps with the same seeds
(``test_maps`` / ``test_traces`` of :mod:`lfo_recognizer.recognition`): Table 4 is the
predictive accuracy (Eq. 6) on the strategies' own test traces (the stochastic PFA three ways:
one sampled draw per step, its exact expectation, and its most probable action, ``PFA
(argmax)``, the one the paper's PFA column matches), Table 5 the Monte Carlo
distance H(T, T') (Eq. 8) between each clone's rollout T and the strategy's trace T' on the
same map, Table 6 the per-map winner distribution.

Beside the paper's learners, ``CTX``: the adaptive context model of
:mod:`lfo_recognizer.context` as a clone (:mod:`lfo_cloner.context_learner`; not a per-state
table, so it has its own path). It is the same for every memory model (its contexts are its
own); per model it is scored on that model's steps and its rollouts' H uses that model's
observations. Table 4 gets ``CTX`` (sampled), ``CTX (argmax)`` and ``CTX, E[Eq. 6]``; Table 5
``CTX`` (sampled rollouts) and ``CTX (argmax)``; Table 6 the maps each would win against the
table learners (the table learners' own Table 6 is computed without it, as before). Its
predictions use the recognition settings; its rollouts use settings chosen on validation maps
(:func:`select_rollout_settings` over :func:`rollout_candidates`, on :func:`grid_validation`'s
maps, seeds disjoint from the test maps), recorded in the JSON.

``--world diff_drive`` runs the same tables on the continuous world
(:mod:`lfo_cloner.diff_drive`).

Example::

    ros2 run lfo_cloner experiment --json cloning.json --plots plots/
    ros2 run lfo_cloner experiment --world diff_drive --json diff_drive_cloning.json
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lfo_cloner.context_learner import (
    CONTEXT_LEARNER_NAME,
    ContextCloner,
    ContextPolicy,
    accuracy_from_proba,
)
from lfo_cloner.learners import EXTRA_LEARNER_NAMES, LEARNER_NAMES, make_learner, one_hot_argmax
from lfo_cloner.metrics import mc_distance, predictive_accuracy, winner_distribution
from lfo_cloner.paper_tables import TABLE4_ACCURACY, TABLE5_MC_DISTANCE, TABLE6_WINNERS
from lfo_cloner.rollout import TablePolicy, stuck_agents
from lfo_recognizer import cli
from lfo_recognizer.cli import markdown_table, natural, run_tool, write_json
from lfo_recognizer.recognition import (
    DEFAULT_SEED,
    DEFAULT_STEPS,
    DEFAULT_TEST_MAPS,
    VALIDATION_STREAMS,
    derive_seeds,
    test_maps,
    test_traces,
    training_traces,
)
from roomba_sim.batch import BatchResult, simulate
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import DEFAULT_OBSTACLES

#: Streams of :func:`derive_seeds` used here (0–2 are the recognition experiment's).
ROLLOUT_STREAM, ACCURACY_STREAM = 3, 4
#: Streams of the context clone (its own, so the table learners' numbers do not move).
CONTEXT_ROLLOUT_STREAM, CONTEXT_ACCURACY_STREAM = 5, 6
#: The default experiment: the paper's six, then the context model.
DEFAULT_LEARNERS = LEARNER_NAMES + (CONTEXT_LEARNER_NAME,)
CTX_COLUMNS = (CONTEXT_LEARNER_NAME, f"{CONTEXT_LEARNER_NAME} (argmax)")


@dataclass
class ContextColumns:
    """The context clone's columns of one memory model; arrays are (strategy[, map]), the
    rollout ones (mode, strategy[, map]) with mode 0 = sampled, 1 = argmax."""

    params: dict
    accuracy: np.ndarray            # Table 4, one draw per step
    expected_accuracy: np.ndarray   # its expectation
    argmax_accuracy: np.ndarray     # the most probable action (ties: lowest code)
    distance: np.ndarray            # Table 5, mean H over maps, (2, strategy)
    winners: np.ndarray             # maps won against the table learners, (2, strategy)
    distances: np.ndarray           # H per map, (2, strategy, map)
    stuck: np.ndarray               # (2, strategy)


@dataclass
class CloningTables:
    """Tables 4–6 of one memory model; arrays are (strategy, learner[, map])."""

    model: int
    learners: list[str]
    accuracy: np.ndarray            # Table 4, the paper's sampled Eq. 6
    expected_accuracy: np.ndarray   # Eq. 6 in expectation (same as accuracy when deterministic)
    argmax_accuracy: np.ndarray     # Eq. 6 of the most probable action (ties: lowest code)
    tied_accuracy: np.ndarray       # the same in expectation when ties are drawn uniformly
    distance: np.ndarray            # Table 5, mean H over maps
    winners: np.ndarray             # Table 6
    distances: np.ndarray           # H per map
    stuck: np.ndarray               # maps on which the clone never moved in its last half
    context: ContextColumns | None = None   # the CTX columns, when it was run


def split_context_learner(learners: Sequence[str]) -> tuple[list[str], bool]:
    """The table learners' canonical names, and whether CTX was asked for beside them."""
    with_context = any(str(n).upper() == CONTEXT_LEARNER_NAME for n in learners)
    tables = [make_learner(name).name for name in learners
              if str(name).upper() != CONTEXT_LEARNER_NAME]
    if not tables:
        raise LfoError(f"{CONTEXT_LEARNER_NAME} is compared with the table learners; give at "
                       f"least one of {', '.join(LEARNER_NAMES + EXTRA_LEARNER_NAMES)} beside it")
    return tables, with_context


def run_experiment(models: Sequence[int] = (1, 2, 3), seed: int = DEFAULT_SEED,
                   n_maps: int = DEFAULT_TEST_MAPS, steps: int = DEFAULT_STEPS,
                   obstacles: int = DEFAULT_OBSTACLES,
                   learners: Sequence[str] = DEFAULT_LEARNERS,
                   progress: bool = False, validation_maps: int = 20
                   ) -> dict[int, CloningTables]:
    """Train, test and roll out every learner for every strategy and memory model."""
    learners, with_context = split_context_learner(learners)
    n_s, n_l = len(STRATEGY_NAMES), len(learners)
    bar = tqdm(total=2 + 3 * len(models), desc="cloning", unit="stage", disable=not progress,
               file=sys.stderr)
    train = training_traces(steps, seed)
    bar.update()
    maps = test_maps(seed, n_maps, obstacles)
    test = test_traces(maps, steps, seed)           # agent s * n_maps + i: strategy s, map i
    bar.update()
    # clone agent (l * n_s + s) * n_maps + i: learner l cloning strategy s on map i
    grids = [g for _ in range(n_l * n_s) for g in maps]
    groups = np.repeat(np.arange(n_l * n_s), n_maps)
    rollout_seeds = derive_seeds(seed, len(grids), stream=ROLLOUT_STREAM)
    ref_x = np.tile(test.percepts, (n_l, 1))
    ref_y = np.tile(test.actions, (n_l, 1))
    bar.set_postfix_str(f"{CONTEXT_LEARNER_NAME}: fitting, predicting, rollouts")
    context = (_context_run(train, maps, test, steps, seed, n_maps, validation_maps)
               if with_context else None)
    results = {}
    for model in models:
        bar.set_postfix_str(f"Model {model}: fitting")
        tables = np.stack([make_learner(name, model).fit(train[s]).action_table()
                           for name in learners for s in STRATEGY_NAMES])  # (l*s, Q, 4)
        bar.update()
        bar.set_postfix_str(f"Model {model}: accuracy")
        rng = np.random.default_rng(derive_seeds(seed, 1, stream=ACCURACY_STREAM)[0] + model)
        accuracy, expected, argmax, tied = accuracy_tables(tables, test.percepts, test.actions,
                                                           model, n_l, n_maps, rng)
        bar.update()
        bar.set_postfix_str(f"Model {model}: rollouts")
        clones = simulate(grids, TablePolicy(tables, model, groups), steps, rollout_seeds)
        h = mc_distance(clones.percepts, clones.actions, ref_x, ref_y, model)
        h = h.reshape(n_l, n_s, n_maps).transpose(1, 0, 2)                    # (s, l, map)
        stuck = stuck_agents(clones).reshape(n_l, n_s, n_maps).sum(axis=2).T
        ctx = None if context is None else _context_columns(context, model, seed, n_maps, h)
        results[model] = CloningTables(model, learners, accuracy, expected, argmax, tied,
                                       h.mean(axis=2), winner_distribution(h), h, stuck, ctx)
        bar.update()
    bar.close()
    return results


def accuracy_tables(tables: np.ndarray, percepts: np.ndarray, actions: np.ndarray, model: int,
                    n_learners: int, n_maps: int, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Table 4 of every learner: (strategy, learner) arrays of the sampled Eq. 6, its
    expectation, the argmax's and the argmax's with ties drawn uniformly. ``tables`` is
    (learner * n_s + strategy, |Q|, |Y|); test trace s * n_maps + i is strategy s on map i."""
    n_s = len(tables) // n_learners
    test_groups = np.arange(n_s).repeat(n_maps)
    out = [np.empty((n_s, n_learners)) for _ in range(4)]
    for li in range(n_learners):
        own = tables[li * n_s:(li + 1) * n_s]
        sampled = predictive_accuracy(own, percepts, actions, model, rng, groups=test_groups)
        exact = predictive_accuracy(own, percepts, actions, model, groups=test_groups)
        # the most probable action: for the PFA the argmax of #(q, a), since the
        # smoothing adds the same pseudo-count to every action of a state
        best = predictive_accuracy(one_hot_argmax(own.reshape(-1, own.shape[-1]))
                                   .reshape(own.shape), percepts, actions, model,
                                   groups=test_groups)
        ties = np.isclose(own, own.max(axis=-1, keepdims=True), rtol=0, atol=1e-12)
        shared = predictive_accuracy(ties / ties.sum(axis=-1, keepdims=True), percepts,
                                     actions, model, groups=test_groups)
        for column, values in zip(out, (sampled, exact, best, shared)):
            column[:, li] = values.reshape(n_s, n_maps).mean(axis=1)
    return tuple(out)


def rollout_candidates(base: dict) -> list[dict]:
    """The CTX clone's rollout settings tried on validation maps: adaptive counts as for
    recognition (``base['adapt']``) or none (adapt = 0: the clone does not learn from its own
    actions), with the contexts as selected for recognition or with the percept x at the front
    of the back-off chain, moved there or added if the selection did not use it (an unseen
    context then still keeps the percept)."""
    contexts = tuple(base["contexts"])
    orders = [contexts] + ([("x",) + tuple(c for c in contexts if c != "x")]
                           if contexts[0] != "x" else [])
    return [{**base, "contexts": list(order), "adapt": adapt}
            for order in orders for adapt in dict.fromkeys((float(base["adapt"]), 0.0))]


def select_rollout_settings(train: dict, base: dict, rollout, reference, n_worlds: int,
                            models: Sequence[int], sizes: tuple[int, int] = (16, 4),
                            alphabet=None) -> tuple[dict, list[dict]]:
    """The candidate (:func:`rollout_candidates`) whose rollouts have the lowest mean H on the
    validation set, averaged over the sampled and argmax clones, the memory models and the
    strategies. ``rollout(policy_models, greedy)`` runs one clone per model and validation
    world (model-major: strategy s of candidate k is model k * 6 + s; ``reference`` is
    strategy-major), acting greedily where ``greedy`` (one flag per model) says; candidates
    sharing contexts run in one batch, sampled and argmax together. Returns (chosen
    settings, trail)."""
    candidates = rollout_candidates(base)
    n_s = len(STRATEGY_NAMES)
    h = {}
    for order in dict.fromkeys(tuple(c["contexts"]) for c in candidates):
        group = [k for k, c in enumerate(candidates) if tuple(c["contexts"]) == order]
        clones = [ContextCloner(order, alphabet=alphabet,
                                **{p: v for p, v in candidates[k].items() if p != "contexts"})
                  .fit(train[s]).model_ for k in group for s in STRATEGY_NAMES]
        # one batch: the sampled clones of every candidate, then the same clones greedy
        run = rollout(clones + clones, [False] * len(clones) + [True] * len(clones))
        ref_x = np.tile(reference.percepts, (2 * len(group), 1))
        ref_y = np.tile(reference.actions, (2 * len(group), 1))
        for model in models:
            values = mc_distance(run.percepts, run.actions, ref_x, ref_y, model,
                                 n_percepts=sizes[0], n_actions=sizes[1])
            for block, (greedy, k) in enumerate((g, k) for g in (False, True) for k in group):
                h[(k, greedy, model)] = float(
                    values[block * n_s * n_worlds:(block + 1) * n_s * n_worlds].mean())
    trail = [{"settings": c,
              "mean_h": float(np.mean([h[(k, g, m)] for g in (False, True) for m in models])),
              "mean_h_per_model": {str(m): round((h[(k, False, m)] + h[(k, True, m)]) / 2, 6)
                                   for m in models}}
             for k, c in enumerate(candidates)]
    best = min(trail, key=lambda t: t["mean_h"])
    return best["settings"], trail


def grid_validation(seed: int, steps: int, n_maps: int = 20, obstacles: int = DEFAULT_OBSTACLES):
    """The validation maps and reference traces of the grid (seed streams of
    :data:`~lfo_recognizer.recognition.VALIDATION_STREAMS`, disjoint from the test maps), and a
    rollout function for :func:`select_rollout_settings`."""
    map_stream, agent_stream = VALIDATION_STREAMS
    maps = test_maps(seed, n_maps, obstacles, stream=map_stream)
    reference = test_traces(maps, steps, derive_seeds(seed, 1, stream=agent_stream)[0])
    n_s = len(STRATEGY_NAMES)
    seeds = derive_seeds(seed, n_s * n_maps, stream=agent_stream + 10)

    def rollout(models, greedy):          # the same maps and seeds for every candidate
        k = len(models) // n_s
        return simulate(list(maps) * n_s * k, ContextPolicy(models, np.repeat(
            np.arange(len(models)), n_maps), greedy), steps, seeds * k)

    record = {"seed": seed, "map_stream": map_stream, "agent_stream": agent_stream,
              "maps": n_maps, "steps": steps}
    return reference, rollout, record


def _context_run(train, maps, test, steps: int, seed: int, n_maps: int,
                 validation_maps: int = 20) -> dict:
    """Fit the context clone of every strategy, predict along the test traces (the default
    settings, as for recognition), choose its rollout settings on validation maps and roll it
    out (sampled and argmax) once: none of it depends on the memory model."""
    clones = [ContextCloner().fit(train[s]) for s in STRATEGY_NAMES]
    n_s = len(STRATEGY_NAMES)
    proba = np.concatenate([np.stack(c.predict_proba((test.percepts[s * n_maps:(s + 1) * n_maps],
                                                      test.actions[s * n_maps:(s + 1) * n_maps])))
                            for s, c in enumerate(clones)])              # (s*map, m, |Y|)
    params = {k: v for k, v in vars(clones[0]).items() if not k.endswith("_")}
    params["contexts"] = list(params["contexts"])
    params.pop("alphabet", None)
    if not params.get("discount"):       # an estimator option off by default: not recorded
        params.pop("discount", None)
    reference, validation_rollout, record = grid_validation(seed, steps, validation_maps)
    chosen, trail = select_rollout_settings(train, params, validation_rollout, reference,
                                            validation_maps, (1, 2, 3))
    actors = [ContextCloner(tuple(chosen["contexts"]),
                            **{k: v for k, v in chosen.items() if k != "contexts"})
              .fit(train[s]).model_ for s in STRATEGY_NAMES]
    seeds = derive_seeds(seed, n_s * n_maps, stream=CONTEXT_ROLLOUT_STREAM)
    # sampled and argmax in one batch (agents are independent: the same runs as two batches)
    both = simulate(list(maps) * n_s * 2, ContextPolicy(actors + actors, np.repeat(
        np.arange(2 * n_s), n_maps), [False] * n_s + [True] * n_s), steps, seeds * 2)
    half = n_s * n_maps
    rollouts = [BatchResult(both.percepts[sl], both.actions[sl], both.positions[sl])
                for sl in (slice(0, half), slice(half, 2 * half))]
    params["rollout"] = chosen
    params["rollout_selection"] = {"validation": record, "criterion":
                                   "lowest mean H over sampled and argmax clones, memory "
                                   "models and strategies", "trail": trail}
    return {"proba": proba, "rollouts": rollouts, "test": test, "params": params}


def _context_columns(run: dict, model: int, seed: int, n_maps: int,
                     h_learners: np.ndarray, sizes: tuple[int, int] = (16, 4),
                     accuracy_stream: int = CONTEXT_ACCURACY_STREAM,
                     stuck=stuck_agents) -> ContextColumns:
    """Table 4-6 columns of the context clone for one memory model (``h_learners``: the
    table learners' H per (strategy, learner, map), for the maps each mode would win)."""
    n_s = len(STRATEGY_NAMES)
    test = run["test"]
    rng = np.random.default_rng(derive_seeds(seed, 1, stream=accuracy_stream)[0] + model)

    def per_strategy(values: np.ndarray) -> np.ndarray:
        return values.reshape(n_s, n_maps).mean(axis=1)

    sampled = per_strategy(accuracy_from_proba(run["proba"], test.actions, model, rng))
    expected = per_strategy(accuracy_from_proba(run["proba"], test.actions, model))
    argmax = per_strategy(accuracy_from_proba(run["proba"], test.actions, model, greedy=True))
    h = np.stack([mc_distance(r.percepts, r.actions, test.percepts, test.actions, model,
                              n_percepts=sizes[0], n_actions=sizes[1]).reshape(n_s, n_maps)
                  for r in run["rollouts"]])                              # (mode, s, map)
    # the points each mode would take if it competed with the table learners (alone)
    winners = np.stack([winner_distribution(np.concatenate([h_learners, h[mode][:, None]],
                                                           axis=1))[:, -1]
                        for mode in range(2)])
    stuck_runs = np.stack([stuck(r).reshape(n_s, n_maps).sum(axis=1) for r in run["rollouts"]])
    return ContextColumns(run["params"], sampled, expected, argmax, h.mean(axis=2), winners,
                          h, stuck_runs)


def _paper(table: dict, model: int, learners: Sequence[str]) -> np.ndarray:
    """The paper's values for these learner columns (NaN: a dash, or a learner of ours)."""
    values = np.array([[np.nan if v is None else v for v in row] for row in table[model]])
    return np.stack([values[:, LEARNER_NAMES.index(name)] if name in LEARNER_NAMES
                     else np.full(len(values), np.nan) for name in learners], axis=1)


def _cells(ours: np.ndarray, paper: np.ndarray, fmt: str, best: str | None) -> list[list[str]]:
    rows = []
    for s, name in enumerate(STRATEGY_NAMES):
        top = None if best is None else (ours[s].max() if best == "max" else ours[s].min())
        row = [name]
        for li, value in enumerate(ours[s]):
            text = fmt % value
            if top is not None and np.isclose(value, top, rtol=0, atol=1e-12):
                text = f"**{text}**"
            ref = "–" if np.isnan(paper[s, li]) else fmt % paper[s, li]
            row.append(f"{text} ({ref})")
        rows.append(row)
    mean_ours = ours.mean(axis=0)
    mean_paper = [np.nanmean(col) if np.isfinite(col).any() else np.nan for col in paper.T]
    rows.append(["Average"] + [f"{fmt % a} (" + ("–" if np.isnan(b) else fmt % b) + ")"
                               for a, b in zip(mean_ours, mean_paper)])
    return rows


def accuracy_columns(t: CloningTables) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Table 4's columns: every learner (sampled for stochastic ones), then ``NAME (argmax)``
    of each stochastic learner; with the paper's values (its PFA column beside both PFA ones).
    """
    paper = _paper(TABLE4_ACCURACY, t.model, t.learners)
    stochastic = [li for li, name in enumerate(t.learners) if make_learner(name).stochastic]
    names = list(t.learners) + [f"{t.learners[li]} (argmax)" for li in stochastic]
    ours = np.concatenate([t.accuracy, t.argmax_accuracy[:, stochastic]], axis=1)
    paper = np.concatenate([paper, paper[:, stochastic]], axis=1)
    if t.context is not None:
        names += list(CTX_COLUMNS)
        ours = np.concatenate([ours, np.stack([t.context.accuracy, t.context.argmax_accuracy],
                                              axis=1)], axis=1)
        paper = np.concatenate([paper, np.full((len(paper), 2), np.nan)], axis=1)
    return names, ours, paper


def rollout_columns(t: CloningTables, table: dict) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Table 5 (``table`` = TABLE5_MC_DISTANCE) or 6 columns: the learners, then CTX's two."""
    ours = t.distance if table is TABLE5_MC_DISTANCE else t.winners
    paper = _paper(table, t.model, t.learners)
    if t.context is None:
        return list(t.learners), ours, paper
    extra = t.context.distance if table is TABLE5_MC_DISTANCE else t.context.winners
    return (list(t.learners) + list(CTX_COLUMNS), np.concatenate([ours, extra.T], axis=1),
            np.concatenate([paper, np.full((len(paper), 2), np.nan)], axis=1))


def format_tables(results: dict[int, CloningTables]) -> str:
    """Tables 4–6 per model as Markdown, each cell 'ours (paper)', each row's best in bold."""
    out = []
    for model, t in results.items():
        names, ours, paper = accuracy_columns(t)
        header = ["strategy \\ learner"] + names
        rows = _cells(ours, paper, "%.3f", "max")
        for li, name in enumerate(t.learners):
            if make_learner(name).stochastic:
                header = header + [f"{name}, E[Eq. 6]"]
                for row, value in zip(rows, list(t.expected_accuracy[:, li])
                                      + [t.expected_accuracy[:, li].mean()]):
                    row.append(f"{value:.3f}")
        if t.context is not None:
            header = header + [f"{CONTEXT_LEARNER_NAME}, E[Eq. 6]"]
            for row, value in zip(rows, list(t.context.expected_accuracy)
                                  + [t.context.expected_accuracy.mean()]):
                row.append(f"{value:.3f}")
        out.append(f"### Table 4, Model {model}: predictive accuracy (higher is better; "
                   f"paper in brackets)\n")
        out.append(markdown_table(header, rows) + "\n")
        names, ours, paper = rollout_columns(t, TABLE5_MC_DISTANCE)
        out.append(f"### Table 5, Model {model}: Monte Carlo distance H (lower is better; "
                   f"paper in brackets, – = paper's empty trace)\n")
        out.append(markdown_table(["strategy \\ learner"] + names,
                                  _cells(ours, paper, "%.3f", "min")) + "\n")
        out.append(f"### Table 6, Model {model}: maps won (smallest H, ties shared; paper in "
                   f"brackets)\n")
        names, ours, paper = rollout_columns(t, TABLE6_WINNERS)
        rows = _cells(t.winners, paper[:, :len(t.learners)], "%.2f", "max")
        if t.context is not None:   # not bold: each is the share it would take, alone
            out.append(f"The {' and '.join(CTX_COLUMNS)} columns: the maps each would win "
                       f"if it competed with the table learners alone (their columns are "
                       f"computed without it).\n")
            for row, extra in zip(rows, _cells(ours[:, len(t.learners):],
                                               paper[:, len(t.learners):], "%.2f", None)):
                row.extend(extra[1:])
        out.append(markdown_table(["strategy \\ learner"] + names, rows) + "\n")
        stuck_counts = t.stuck if t.context is None else np.concatenate(
            [t.stuck, t.context.stuck.T], axis=1)
        stuck = [f"{s}/{name}: {int(stuck_counts[si, li])}"
                 for si, s in enumerate(STRATEGY_NAMES) for li, name in enumerate(names)
                 if stuck_counts[si, li]]
        out.append(f"Clones stuck against an obstacle for the whole second half of the run "
                   f"(maps of {t.distances.shape[2]}; where the paper's rule gives empty "
                   f"traces): {', '.join(stuck) if stuck else 'none'}\n")
    return "\n".join(out)


def tables_to_json(results: dict[int, CloningTables], config: dict) -> dict:
    def clean(table: dict, model: int, learners) -> list:
        paper = _paper(table, model, learners)
        return [[None if np.isnan(v) else float(v) for v in row] for row in paper]

    return {
        "experiment": "behavioural cloning (Tirnauca et al. 2016, section 3.5)",
        "config": config, "strategies": list(STRATEGY_NAMES),
        "models": {str(m): {
            "learners": t.learners,
            "accuracy": t.accuracy.round(6).tolist(),
            "expected_accuracy": t.expected_accuracy.round(6).tolist(),
            "argmax_accuracy": t.argmax_accuracy.round(6).tolist(),
            "argmax_tied_accuracy": t.tied_accuracy.round(6).tolist(),
            "mc_distance": t.distance.round(6).tolist(),
            "winners": t.winners.round(4).tolist(),
            "mc_distance_per_map": t.distances.round(5).tolist(),
            "stuck_clones": t.stuck.astype(int).tolist(),
            "paper_accuracy": clean(TABLE4_ACCURACY, m, t.learners),
            "paper_mc_distance": clean(TABLE5_MC_DISTANCE, m, t.learners),
            "paper_winners": clean(TABLE6_WINNERS, m, t.learners),
            **({} if t.context is None else {"context": _context_json(t.context)})}
            for m, t in results.items()},
    }


def _context_json(c: ContextColumns) -> dict:
    """The CTX columns of one model (rows per strategy; paper: none, it is ours)."""
    return {
        "learner": CONTEXT_LEARNER_NAME, "columns": list(CTX_COLUMNS), "params": c.params,
        "accuracy": c.accuracy.round(6).tolist(),
        "expected_accuracy": c.expected_accuracy.round(6).tolist(),
        "argmax_accuracy": c.argmax_accuracy.round(6).tolist(),
        "mc_distance": c.distance[0].round(6).tolist(),
        "mc_distance_argmax": c.distance[1].round(6).tolist(),
        "winners_vs_learners": c.winners[0].round(4).tolist(),
        "winners_vs_learners_argmax": c.winners[1].round(4).tolist(),
        "mc_distance_per_map": c.distances[0].round(5).tolist(),
        "mc_distance_per_map_argmax": c.distances[1].round(5).tolist(),
        "stuck_clones": c.stuck[0].astype(int).tolist(),
        "stuck_clones_argmax": c.stuck[1].astype(int).tolist()}


def plot_tables(results: dict[int, CloningTables], directory: Path) -> list[Path]:
    """One PNG per model: Tables 4–6 as heatmaps, ours above the paper's."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for model, t in results.items():
        fig, axes = plt.subplots(2, 3, figsize=(16, 9), constrained_layout=True)
        names, ours4, paper4 = accuracy_columns(t)
        panels = (("Table 4 accuracy", names, ours4, paper4, "viridis", (0, 1)),
                  ("Table 5 H", *rollout_columns(t, TABLE5_MC_DISTANCE), "viridis_r", (0, 9)),
                  ("Table 6 wins", *rollout_columns(t, TABLE6_WINNERS), "viridis", (0, 100)))
        for col, (title, columns, ours, paper, cmap, (lo, hi)) in enumerate(panels):
            for row, (matrix, who) in enumerate(((ours, "ours"), (paper, "paper"))):
                ax = axes[row, col]
                ax.imshow(matrix, vmin=lo, vmax=hi, cmap=cmap)
                ax.set_xticks(range(len(columns)), [c.replace(" (argmax)", "\nargmax")
                                                    for c in columns])
                ax.set_yticks(range(len(STRATEGY_NAMES)), STRATEGY_NAMES)
                ax.set_title(f"Model {model} {title} ({who})")
                for (m, n), value in np.ndenumerate(matrix):
                    label = "–" if np.isnan(value) else (f"{value:.1f}" if hi == 100
                                                         else f"{value:.2f}")
                    # inside the axes, so out of the layout (its bounding boxes are costly)
                    ax.text(n, m, label, ha="center", va="center", fontsize=7,
                            color="white" if (value - lo) / (hi - lo) < 0.5 else "black",
                            in_layout=False)
        path = directory / f"cloning_model{model}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def build_parser() -> argparse.ArgumentParser:
    from lfo_recognizer.diff_drive import add_start_arguments

    parser = cli.ArgumentParser(
        prog="experiment", description=__doc__.split("\n")[0],
        epilog="example: ros2 run lfo_cloner experiment --json cloning.json --plots plots/; "
               "ros2 run lfo_cloner experiment --world diff_drive --json diff_drive_cloning.json",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--models", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3],
                        help="memory models to run")
    parser.add_argument("--learners", nargs="+", default=list(DEFAULT_LEARNERS),
                        metavar="NAME",
                        help=f"learners among {', '.join(LEARNER_NAMES + EXTRA_LEARNER_NAMES)}"
                             f" and {CONTEXT_LEARNER_NAME} (the context model)")
    parser.add_argument("--seed", type=natural, default=DEFAULT_SEED, help="master random seed")
    parser.add_argument("--world", choices=["grid", "diff_drive"], default="grid",
                        help="grid (the paper's) or diff_drive (the continuous world, "
                             "docs/diff_drive.md)")
    parser.add_argument("--maps", type=natural,
                        help=f"random test maps (default {DEFAULT_TEST_MAPS}; diff_drive: "
                             f"held-out worlds, default 20)")
    parser.add_argument("--steps", type=natural,
                        help=f"steps per trace (default {DEFAULT_STEPS}; diff_drive: test "
                             f"traces and rollouts, default 1500; training stays 3000)")
    parser.add_argument("--obstacles", type=natural,
                        help=f"obstacles per random map (default {DEFAULT_OBSTACLES}; "
                             f"diff_drive 25 rectangles)")
    parser.add_argument("--training-steps", type=natural,
                        help="diff_drive: steps of each of the 36 training runs (default 3000, "
                             "the bags')")
    parser.add_argument("--validation-maps", type=natural,
                        help="validation maps (worlds) on which the CTX clone's rollout "
                             "settings are chosen (default 20; diff_drive 4)")
    add_start_arguments(parser)
    parser.add_argument("--alphabet", metavar="PRESET|FILE",
                        help="diff_drive: observation alphabet (default: the diff_drive preset)")
    parser.add_argument("--commands", choices=["alphabet", "demonstrator"], default="alphabet",
                        help="diff_drive: the (v, w) a clone sends per action: the alphabet's "
                             "(as the clone node) or the strategy's mean training command")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the tables here")
    parser.add_argument("--plots", type=Path, metavar="DIR", help="write heatmaps here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if (args.maps is not None and args.maps < 1) or (args.steps is not None and args.steps < 3):
        raise LfoError("--maps must be at least 1 and --steps at least 3")
    if args.world == "diff_drive":
        from lfo_cloner import diff_drive
        return diff_drive.main(args)
    if (args.alphabet is not None or args.commands != "alphabet" or args.training_steps
            or args.starts != "fixed" or getattr(args, "train_starts", None) is not None):
        raise LfoError("--alphabet, --commands, --training-steps, --starts and --train-starts "
                       "apply to --world diff_drive only")
    args.maps = DEFAULT_TEST_MAPS if args.maps is None else args.maps
    args.steps = DEFAULT_STEPS if args.steps is None else args.steps
    args.obstacles = DEFAULT_OBSTACLES if args.obstacles is None else args.obstacles
    started = time.perf_counter()
    results = run_experiment(args.models, args.seed, args.maps, args.steps, args.obstacles,
                             args.learners, progress=not args.quiet,
                             validation_maps=args.validation_maps or 20)
    elapsed = time.perf_counter() - started
    config = {"seed": args.seed, "maps": args.maps, "steps": args.steps,
              "obstacles": args.obstacles, "learners": results[args.models[0]].learners
              + ([CONTEXT_LEARNER_NAME] if results[args.models[0]].context else []),
              "training": "6 training maps x steps per strategy", "seconds": round(elapsed, 2)}
    print(f"# Behavioural cloning (paper §3.5): seed {args.seed}, {args.maps} random maps, "
          f"{args.steps} steps\n")
    print(format_tables(results))
    print(f"_computed in {elapsed:.2f} s_")
    if args.json:
        write_json(args.json, tables_to_json(results, config))
    if args.plots:
        try:
            paths = plot_tables(results, args.plots)
        except OSError as exc:
            raise LfoError(f"cannot write plots to {args.plots} ({exc.strerror}); choose a "
                           f"writable directory") from None
        for path in paths:
            print(f"wrote {path}", file=sys.stderr)
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()

"""Behavioural cloning on the continuous differential-drive world (issue 9, part 5).

The grid experiment's protocol (:mod:`lfo_cloner.experiment`, Tables 4-6) on
:mod:`roomba_sim.diff_drive`, with the recognition experiment's set-up
(:mod:`lfo_recognizer.diff_drive`): the same 36 training runs (each strategy 3000 steps on
each of the six training worlds, the runs in ``bags/diff_drive/``), the same held-out test
worlds (the first ``n_worlds`` of its seeds), the same alphabet (``diff_drive``: 24
percepts, 7 (v, ω) actions).

* **Table 4**: every learner's action table (or the CTX clone's P(· | h_t)) scored on each
  strategy's own test traces (Eq. 6), exactly as on the grid.
* **Tables 5-6**: each clone drives the vectorised engine
  (:class:`roomba_sim.diff_drive.BatchEngine`, equal to IR-SIM): per step the lidar becomes a
  percept (:class:`lfo_recognizer.diff_drive.BatchObserver`), the clone picks an action
  symbol, and the symbol becomes a (v, ω) command. ``commands="alphabet"`` (default): the
  alphabet's own command of each bin (:meth:`Alphabet.command`, what ``ros2 run lfo_cloner
  clone`` publishes: forward 0.2 m/s, turns 0.8 rad/s); ``commands="demonstrator"``: per
  strategy, the mean training command of each bin (a bin the strategy never used gets the
  alphabet's). H (Eq. 8) compares the clone's symbols with the strategy's test trace on the
  same world.
* **CTX**: predictions (Table 4) with the contexts and hyper-parameters the recognition
  experiment selected on diff-drive validation worlds; rollout settings chosen by the grid's
  rule (:func:`lfo_cloner.experiment.select_rollout_settings`) on diff-drive validation
  worlds (:func:`select_diff_drive_rollout`).
* **Stuck** clones: those whose position stays within ``STUCK_RADIUS`` (the robot's radius) of
  where they were half-way through the run, i.e. that turn in place or push against an
  obstacle for the whole second half.

Deterministic learners whose tables are identical (frequent in Model 1: 24 states) make
identical rollouts whatever their uniforms, so each distinct (model, strategy, table) is
simulated once and shared; results are the same as simulating every one.

Example::

    ros2 run lfo_cloner experiment --world diff_drive --json diff_drive_cloning.json
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from lfo_cloner.context_learner import CONTEXT_LEARNER_NAME, ContextCloner, ContextPolicy
from lfo_cloner.experiment import (
    CloningTables,
    _context_columns,
    accuracy_tables,
    format_tables,
    split_context_learner,
    tables_to_json,
)
from lfo_cloner.learners import make_learner
from lfo_cloner.metrics import mc_distance, winner_distribution
from lfo_cloner.rollout import TablePolicy
from lfo_recognizer.alphabets import Alphabet, load_alphabet
from lfo_recognizer.diff_drive import DEFAULT_STEPS as TRAINING_STEPS
from lfo_recognizer.diff_drive import (
    DIFF_DRIVE_CONTEXT_PARAMS,
    DIFF_DRIVE_CONTEXTS,
    BatchObserver,
    check_starts,
    held_out_worlds,
    starts_of,
    test_runs,
    traces_by_strategy,
    training_runs,
    validation_worlds,
)
from lfo_recognizer.recognition import DEFAULT_SEED, derive_seeds
from roomba_sim.batch import MixedPolicy, Policy, agent_uniforms
from roomba_sim.diff_batch import ContinuousResult
from roomba_sim.diff_drive import (
    DEFAULT_OBSTACLES,
    RANGE_MAX,
    ROBOT_RADIUS,
    BatchEngine,
    World,
)
from roomba_sim.diff_strategies import STRATEGY_NAMES
from roomba_sim.errors import LfoError

#: defaults sized for a few minutes on a 2-core machine (``--maps``/``--steps`` for more)
DEFAULT_TEST_WORLDS = 20
DEFAULT_STEPS = 1500
#: randomness streams (the recognition experiment's diff-drive streams are 20-24, and 29-31
#: for random starts: 30 and 31 there with seed 2016 itself, here with seed + model or an
#: offset, so no generator is shared)
ROLLOUT_STREAM, ACCURACY_STREAM, CONTEXT_ROLLOUT_STREAM, CONTEXT_ACCURACY_STREAM = 30, 31, 32, 33
VALIDATION_ROLLOUT_STREAM = 34
#: validation worlds on which the CTX clone's rollout settings are chosen
DEFAULT_VALIDATION_WORLDS = 4
COMMAND_MODES = ("alphabet", "demonstrator")
STUCK_RADIUS = ROBOT_RADIUS
# The CTX clone's contexts and hyper-parameters (DIFF_DRIVE_CONTEXTS, DIFF_DRIVE_CONTEXT_PARAMS)
# are those the recognition experiment selected, from lfo_recognizer.diff_drive.


def command_table(alphabet: Alphabet, mode: str = "alphabet",
                  train: ContinuousResult | None = None) -> np.ndarray:
    """(n_strategies, |Y|, 2) the (v, ω) a clone of each strategy sends for each action."""
    if mode not in COMMAND_MODES:
        raise LfoError(f"unknown command mode {mode!r}; choose one of {', '.join(COMMAND_MODES)}")
    own = np.array([[alphabet.command(a)[0], alphabet.command(a)[2]]
                    for a in range(alphabet.n_actions)])
    table = np.tile(own, (len(STRATEGY_NAMES), 1, 1))
    if mode == "demonstrator":
        if train is None:
            raise LfoError("demonstrator commands need the training runs")
        per = len(train.actions) // len(STRATEGY_NAMES)
        for s in range(len(STRATEGY_NAMES)):
            y = train.actions[s * per:(s + 1) * per].ravel()
            c = train.commands[s * per:(s + 1) * per].reshape(-1, 2).astype(np.float64)
            for a in np.unique(y):
                table[s, a] = c[y == a].mean(axis=0)
    return table


def continuous_rollout(worlds: Sequence[World], policy: Policy, steps: int,
                       seeds: Sequence[int], alphabet: Alphabet, commands: np.ndarray,
                       command_groups: np.ndarray, progress: tqdm | None = None
                       ) -> ContinuousResult:
    """Robot i in ``worlds[i]`` driven by ``policy`` (percept symbols in, action symbols out)
    through ``commands[command_groups[i]]`` (|Y|, 2) for ``steps`` steps."""
    n = len(worlds)
    observer = BatchObserver(alphabet)
    engine = BatchEngine(list(worlds), sense_range=min(observer.max_threshold + 0.1,
                                                       RANGE_MAX))
    policy.reset(n)
    uniforms = agent_uniforms(seeds, steps)
    percepts = np.empty((n, steps), np.int64)
    actions = np.empty((n, steps), np.int64)
    sent = np.empty((n, steps, 2), np.float32)
    poses = np.empty((n, steps, 3), np.float32)
    groups = np.asarray(command_groups, dtype=np.int64)
    for t in range(steps):
        x = observer.percepts(engine.ranges())
        y = np.asarray(policy.act(x, uniforms[:, t]), dtype=np.int64)
        vw = commands[groups, y]
        percepts[:, t], actions[:, t], sent[:, t], poses[:, t] = x, y, vw, engine.pose
        engine.step(vw[:, 0], vw[:, 1])
        if progress is not None:
            progress.update()
    return ContinuousResult(percepts, actions, sent, poses, engine.collisions.copy())


def stuck_robots(result: ContinuousResult, radius: float = STUCK_RADIUS) -> np.ndarray:
    """True for robots that stay within ``radius`` of their half-way position to the end."""
    steps = result.poses.shape[1]
    xy = result.poses[:, min(steps // 2, steps - 1):, :2].astype(np.float64)
    return (np.hypot(*(xy - xy[:, :1]).transpose(2, 0, 1)) < radius).all(axis=1)


def _representatives(tables: np.ndarray, stochastic: Sequence[bool], n_s: int) -> np.ndarray:
    """Per table (learner * n_s + strategy), the first table of the same strategy that is
    identical and deterministic (itself otherwise)."""
    rep = np.arange(len(tables))
    for i in range(len(tables)):
        if stochastic[i // n_s]:
            continue
        for j in range(i % n_s, i, n_s):
            if not stochastic[j // n_s] and np.array_equal(tables[i], tables[j]):
                rep[i] = rep[j]
                break
    return rep


def run_diff_drive(models: Sequence[int] = (1, 2, 3), seed: int = DEFAULT_SEED,
                   n_worlds: int = DEFAULT_TEST_WORLDS, steps: int = DEFAULT_STEPS,
                   obstacles: int = DEFAULT_OBSTACLES,
                   learners: Sequence[str] = ("PFA", "DT", "PNN", "KNN", "RProp", "NB",
                                              CONTEXT_LEARNER_NAME),
                   alphabet: Alphabet | str = "diff_drive", commands: str = "alphabet",
                   training_steps: int = TRAINING_STEPS, progress: bool = False,
                   n_validation_worlds: int = DEFAULT_VALIDATION_WORLDS,
                   starts: str = "fixed", train_starts: int = 1
                   ) -> tuple[dict[int, CloningTables], dict]:
    """Tables 4-6 of every learner and memory model on the diff-drive world; and timings.
    ``starts``/``train_starts``: the recognition experiment's start poses
    (:mod:`lfo_recognizer.diff_drive`); the clones start where the test robots did."""
    check_starts(starts, train_starts)
    alphabet = load_alphabet(alphabet)
    learners, with_context = split_context_learner(learners)
    n_s, n_l, sizes = len(STRATEGY_NAMES), len(learners), (alphabet.n_percepts,
                                                            alphabet.n_actions)
    timing: dict[str, float] = {}
    started = time.perf_counter()
    train_runs = training_runs(training_steps, seed, alphabet, starts, train_starts)
    train = traces_by_strategy(train_runs, alphabet)
    test = test_runs(n_worlds, steps, seed, obstacles, alphabet, starts)
    timing["simulate_training_and_test_s"] = round(time.perf_counter() - started, 2)
    worlds = held_out_worlds(n_worlds, seed, obstacles, starts)
    cmd = command_table(alphabet, commands, train_runs)

    # fit every table learner, score Table 4, collect the distinct rollouts
    t0 = time.perf_counter()
    fitted = {}
    for model in models:
        tables = np.stack([make_learner(name, model, alphabet=alphabet).fit(train[s])
                           .action_table() for name in learners for s in STRATEGY_NAMES])
        rng = np.random.default_rng(derive_seeds(seed, 1, stream=ACCURACY_STREAM)[0] + model)
        fitted[model] = (tables, accuracy_tables(tables, test.percepts, test.actions, model,
                                                 n_l, n_worlds, rng))
    if with_context:
        clones = [ContextCloner(DIFF_DRIVE_CONTEXTS, alphabet=alphabet,
                                **DIFF_DRIVE_CONTEXT_PARAMS).fit(train[s])
                  for s in STRATEGY_NAMES]
        proba = np.concatenate([np.stack(c.predict_proba(
            (test.percepts[s * n_worlds:(s + 1) * n_worlds],
             test.actions[s * n_worlds:(s + 1) * n_worlds]))) for s, c in enumerate(clones)])
    timing["fit_and_accuracy_s"] = round(time.perf_counter() - t0, 2)
    if with_context:     # the CTX clone's rollout settings, chosen on validation worlds
        t0 = time.perf_counter()
        ctx_params = _context_params(clones[0])
        chosen, selection = select_diff_drive_rollout(train, ctx_params, seed, steps,
                                                      n_validation_worlds, alphabet, cmd,
                                                      progress, starts)
        ctx_params["rollout"] = chosen
        ctx_params["rollout_selection"] = selection
        actors = [ContextCloner(tuple(chosen["contexts"]), alphabet=alphabet,
                                **{k: v for k, v in chosen.items() if k != "contexts"})
                  .fit(train[s]) for s in STRATEGY_NAMES]
        timing["ctx_rollout_selection_s"] = round(time.perf_counter() - t0, 2)

    # one batch of robots: per model the distinct table clones, then CTX sampled and argmax
    policies, agent_worlds, agent_seeds, agent_cmd, blocks = [], [], [], [], {}
    stochastic = [make_learner(name).stochastic for name in learners]
    for model, (tables, _) in fitted.items():
        rep = _representatives(tables, stochastic, n_s)
        distinct = np.unique(rep)
        all_seeds = derive_seeds(seed + model, len(tables) * n_worlds, stream=ROLLOUT_STREAM)
        policies.append(TablePolicy(tables[distinct], model,
                                    np.repeat(np.arange(len(distinct)), n_worlds)))
        blocks[model] = (len(agent_worlds), rep, distinct)
        agent_worlds += [w for _ in distinct for w in worlds]
        agent_seeds += [all_seeds[t * n_worlds + i] for t in distinct for i in range(n_worlds)]
        agent_cmd += [int(t % n_s) for t in distinct for _ in range(n_worlds)]
    if with_context:
        ctx_seeds = derive_seeds(seed, n_s * n_worlds, stream=CONTEXT_ROLLOUT_STREAM)
        ctx_groups = np.repeat(np.arange(n_s), n_worlds)
        for greedy in (False, True):
            blocks[("ctx", greedy)] = (len(agent_worlds), None, None)
            policies.append(ContextPolicy([c.model_ for c in actors], ctx_groups, greedy))
            agent_worlds += list(worlds) * n_s
            agent_seeds += ctx_seeds
            agent_cmd += list(ctx_groups)
    membership = np.concatenate([np.full(len(p.groups), k) for k, p in enumerate(policies)])
    t0 = time.perf_counter()
    bar = tqdm(total=steps, desc=f"diff-drive cloning: {len(agent_worlds)} robots",
               unit="step", disable=not progress, file=sys.stderr)
    runs = continuous_rollout(agent_worlds, MixedPolicy(policies, membership), steps,
                              agent_seeds, alphabet, cmd, np.array(agent_cmd), bar)
    bar.close()
    timing["rollouts_s"] = round(time.perf_counter() - t0, 2)
    timing["robots"] = len(agent_worlds)
    stuck_all = stuck_robots(runs)
    collision_share = runs.collisions / steps

    def block(start: int, count: int) -> ContinuousResult:
        sl = slice(start, start + count)
        return ContinuousResult(runs.percepts[sl], runs.actions[sl], runs.commands[sl],
                                runs.poses[sl], runs.collisions[sl])

    results, collisions = {}, {}
    for model, (_, (accuracy, expected, argmax, tied)) in fitted.items():
        start, rep, distinct = blocks[model]
        index = np.searchsorted(distinct, rep)                       # table -> distinct slot
        agents = (start + index[:, None] * n_worlds + np.arange(n_worlds)).ravel()
        h = mc_distance(runs.percepts[agents], runs.actions[agents],
                        np.tile(test.percepts, (n_l, 1)), np.tile(test.actions, (n_l, 1)),
                        model, n_percepts=sizes[0], n_actions=sizes[1])
        h = h.reshape(n_l, n_s, n_worlds).transpose(1, 0, 2)                  # (s, l, world)
        stuck = stuck_all[agents].reshape(n_l, n_s, n_worlds).sum(axis=2).T
        collisions[model] = collision_share[agents].reshape(n_l, n_s, n_worlds).mean(axis=2).T
        ctx = None
        if with_context:
            run = {"proba": proba, "test": test, "params": ctx_params,
                   "rollouts": [block(blocks[("ctx", g)][0], n_s * n_worlds)
                                for g in (False, True)]}
            ctx = _context_columns(run, model, seed, n_worlds, h, sizes,
                                   CONTEXT_ACCURACY_STREAM, stuck_robots)
        results[model] = CloningTables(model, learners, accuracy, expected, argmax, tied,
                                       h.mean(axis=2), winner_distribution(h), h, stuck, ctx)
    info = {"timing": timing, "collision_share": collisions}
    if with_context:
        info["context_collision_share"] = [
            collision_share[blocks[("ctx", g)][0]:blocks[("ctx", g)][0] + n_s * n_worlds]
            .reshape(n_s, n_worlds).mean(axis=1) for g in (False, True)]
    return results, info


def select_diff_drive_rollout(train: dict, base: dict, seed: int, steps: int, n_worlds: int,
                              alphabet: Alphabet, commands: np.ndarray, progress: bool = False,
                              starts: str = "fixed") -> tuple[dict, dict]:
    """The grid's rule (:func:`lfo_cloner.experiment.select_rollout_settings`) on diff-drive
    validation worlds (:func:`lfo_recognizer.diff_drive.validation_runs`: seeds disjoint from
    the test and training worlds) with ``steps``-step reference runs; returns (chosen
    settings, record with the trail)."""
    from lfo_cloner.experiment import rollout_candidates, select_rollout_settings
    from lfo_recognizer.diff_drive import validation_runs

    reference, record = validation_runs(n_worlds, steps, seed, alphabet, starts)
    worlds = validation_worlds(n_worlds, seed, starts)
    n_s = len(STRATEGY_NAMES)
    seeds = derive_seeds(seed, n_s * n_worlds, stream=VALIDATION_ROLLOUT_STREAM)
    strategy_of = np.repeat(np.arange(n_s), n_worlds)

    orders = {tuple(c["contexts"]) for c in rollout_candidates(base)}
    bar = tqdm(total=len(orders) * steps,           # sampled and argmax together per order
               desc="CTX rollout settings (validation)", unit="step", disable=not progress,
               file=sys.stderr)

    def rollout(models, greedy):          # the same worlds and seeds for every candidate
        k = len(models) // n_s
        policy = ContextPolicy(models, np.repeat(np.arange(len(models)), n_worlds), greedy)
        return continuous_rollout(list(worlds) * n_s * k, policy, steps, seeds * k, alphabet,
                                  commands, np.tile(strategy_of, k), bar)

    chosen, trail = select_rollout_settings(train, base, rollout, reference, n_worlds,
                                            (1, 2, 3), (alphabet.n_percepts,
                                                        alphabet.n_actions), alphabet)
    bar.close()
    record = {**{k: v for k, v in record.items() if k != "world_seeds"},
              "world_seeds": record["world_seeds"], "rollout_stream": VALIDATION_ROLLOUT_STREAM}
    return chosen, {"validation": record, "criterion": "lowest mean H over sampled and argmax "
                    "clones, memory models and strategies", "trail": trail}


def _context_params(clone: ContextCloner) -> dict:
    params = {k: v for k, v in vars(clone).items() if not k.endswith("_") and k != "alphabet"}
    params["strength"], params["adapt"] = float(params["strength"]), float(params["adapt"])
    params["contexts"] = list(params["contexts"])
    if not params.get("discount"):       # an estimator option off by default: not recorded
        params.pop("discount", None)
    return params


def format_diff_drive(results: dict[int, CloningTables], info: dict, config: dict) -> str:
    """The Markdown report: Tables 4-6 (paper's grid values in brackets) and collisions."""
    from lfo_recognizer.cli import markdown_table

    text = format_tables(results).replace(
        "against an obstacle for the whole second half of the run",
        f"for the whole second half of the run (within {STUCK_RADIUS:g} m of the half-way "
        f"position: turning in place or pushing against an obstacle)").replace(
        "paper in brackets", "the paper's grid value in brackets")
    out = [f"# Behavioural cloning on the diff-drive world: seed {config['seed']}, "
           f"{config['worlds']} held-out worlds, {config['steps']} steps, alphabet "
           f"{config['alphabet']}, commands {config['commands']}"
           + (", random start poses" if config.get("starts") == "random" else "") + "\n",
           text]
    for model, share in info["collision_share"].items():
        names = results[model].learners
        rows = [[s] + [f"{v:.3f}" for v in share[i]] for i, s in enumerate(STRATEGY_NAMES)]
        header = ["strategy \\ learner"] + names
        if "context_collision_share" in info:
            header += [CONTEXT_LEARNER_NAME, f"{CONTEXT_LEARNER_NAME} (argmax)"]
            for i, row in enumerate(rows):
                row += [f"{c[i]:.3f}" for c in info["context_collision_share"]]
        out.append(f"### Model {model}: share of rollout steps that collided\n")
        out.append(markdown_table(header, rows) + "\n")
    return "\n".join(out)


def diff_drive_json(results: dict[int, CloningTables], info: dict, config: dict) -> dict:
    """The grid's cloning JSON shape, plus the collision shares and timings."""
    doc = tables_to_json(results, config)
    doc["experiment"] = "behavioural cloning on the continuous diff-drive world (issue 9)"
    for model, share in info["collision_share"].items():
        doc["models"][str(model)]["collision_share"] = share.round(6).tolist()
        if "context_collision_share" in info:
            doc["models"][str(model)]["context"]["collision_share"] = (
                info["context_collision_share"][0].round(6).tolist())
            doc["models"][str(model)]["context"]["collision_share_argmax"] = (
                info["context_collision_share"][1].round(6).tolist())
    doc["timing"] = info["timing"]
    return doc


def main(args) -> int:
    """``experiment --world diff_drive`` (the parsed arguments of lfo_cloner.experiment)."""
    from lfo_recognizer.cli import write_json

    n_worlds = args.maps or DEFAULT_TEST_WORLDS
    steps = args.steps or DEFAULT_STEPS
    obstacles = DEFAULT_OBSTACLES if args.obstacles is None else args.obstacles
    alphabet = load_alphabet(args.alphabet or "diff_drive")
    started = time.perf_counter()
    training_steps = args.training_steps or TRAINING_STEPS
    if training_steps < 3:
        raise LfoError("--training-steps must be at least 3")
    starts, train_starts = starts_of(args)
    results, info = run_diff_drive(args.models, args.seed, n_worlds, steps, obstacles,
                                   args.learners, alphabet, args.commands, training_steps,
                                   progress=not args.quiet,
                                   n_validation_worlds=args.validation_maps
                                   or DEFAULT_VALIDATION_WORLDS, starts=starts,
                                   train_starts=train_starts)
    elapsed = time.perf_counter() - started
    first = results[args.models[0]]
    config = {"world": "diff_drive", "seed": args.seed, "worlds": n_worlds, "maps": n_worlds,
              "steps": steps, "obstacles": obstacles, "alphabet": alphabet.name,
              "commands": args.commands,
              "learners": first.learners + ([CONTEXT_LEARNER_NAME] if first.context else []),
              "training": f"6 training worlds (seeds 101-106) x {training_steps} steps per "
                          f"strategy" + (" (bags/diff_drive)" if training_steps == TRAINING_STEPS
                                         else ""),
              "seconds": round(elapsed, 2)}
    if starts == "random":
        # only here, so that the fixed start's output stays what is committed
        config.update(starts="random", train_starts=train_starts,
                      training=f"6 training worlds (seeds 101-106) x {train_starts} random "
                               f"starts x {training_steps} steps per strategy (simulated)")
    print(format_diff_drive(results, info, config))
    if first.context is not None:
        chosen = first.context.params["rollout"]
        record = first.context.params["rollout_selection"]["validation"]
        print(f"CTX rollout settings, chosen on {record['worlds']} validation worlds x "
              f"{record['steps']} steps (lowest mean H; trail in the JSON): contexts "
              f"{' < '.join(chosen['contexts'])}, adapt {chosen['adapt']:g}\n")
    print(f"_computed in {elapsed:.2f} s_")
    if args.json:
        write_json(args.json, diff_drive_json(results, info, config))
    return 0

"""The context model in the recognition experiment: validation, Table 3, ablation, decisions.

Everything the context model uses is chosen on a validation set of random maps whose seeds
come from their own streams (:data:`~lfo_recognizer.recognition.VALIDATION_STREAMS`), disjoint
from the test maps' (checked), and always drawn from the default map distribution, so runs
with ``--obstacles``/``--obstacle-size`` test a model that was not tuned on them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfo_recognizer.cli import markdown_table
from lfo_recognizer.context import GRID_FEATURES, context_log_proba
from lfo_recognizer.context_select import (
    GRID,
    Selection,
    fit_mixtures,
    fit_models,
    select,
    validation_loss,
)
from lfo_recognizer.paper_tables import TABLE3_CONFUSION
from lfo_recognizer.recognition import (
    VALIDATION_STREAMS,
    RecognitionTables,
    derive_seeds,
    test_maps,
)
from lfo_recognizer.traces import Trace
from roomba_sim.batch import BatchResult, simulate_strategies
from roomba_sim.errors import LfoError
from roomba_sim.strategies import STRATEGY_NAMES
from roomba_sim.world import DEFAULT_OBSTACLES

DEFAULT_VALIDATION_MAPS = 15
#: maps of the per-behaviour strength step (the first 15 are the selection's; same streams)
DEFAULT_REFINE_MAPS = 40


@dataclass
class ContextResult:
    """The context model's test results and how its settings were chosen."""

    confusion: np.ndarray                  # (recognised, true)
    decision_steps: np.ndarray             # (true strategy, map): right-and-stays-right step
    selection: Selection
    validation: dict
    ablation: list[dict] = field(default_factory=list)
    #: the chain mixture of the same hyper-parameters (None: not run)
    mixture: MixtureResult | None = None

    @property
    def diagonal(self) -> np.ndarray:
        return np.diag(self.confusion)


@dataclass
class MixtureResult:
    """The chain mixture's test results (:mod:`lfo_recognizer.mixture`)."""

    confusion: np.ndarray
    decision_steps: np.ndarray
    chains: tuple[tuple[str, ...], ...]
    validation_log_loss: float
    validation_errors: int

    @property
    def diagonal(self) -> np.ndarray:
        return np.diag(self.confusion)


def mixture_chains(selected: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """The mixture's chains: the selected chain first, then the other candidates of
    :data:`lfo_recognizer.mixture.DEFAULT_CHAINS` (fixed before any test map is scored)."""
    from lfo_recognizer.mixture import DEFAULT_CHAINS

    chains = [tuple(selected)] + [c for c in DEFAULT_CHAINS if c != tuple(selected)]
    return tuple(chains)


def validation_set(seed: int, n_maps: int, steps: int) -> tuple[dict[str, list[Trace]], dict]:
    """Every strategy on ``n_maps`` validation maps (default distribution), and its record."""
    map_stream, agent_stream = VALIDATION_STREAMS
    map_seeds = derive_seeds(seed, n_maps, stream=map_stream)
    if set(map_seeds) & set(derive_seeds(seed, max(n_maps, 1000), stream=0)):
        raise LfoError("validation map seeds overlap the test map seeds; choose another seed")
    maps = test_maps(seed, n_maps, DEFAULT_OBSTACLES, 1, stream=map_stream)
    grids = [g for _ in STRATEGY_NAMES for g in maps]
    names = [s for s in STRATEGY_NAMES for _ in maps]
    result = simulate_strategies(grids, names, steps,
                                 derive_seeds(seed, len(grids), stream=agent_stream))
    traces: dict[str, list[Trace]] = {s: [] for s in STRATEGY_NAMES}
    for i, name in enumerate(names):
        traces[name].append(Trace(result.percepts[i], result.actions[i]))
    record = {"seed": seed, "map_stream": map_stream, "agent_stream": agent_stream,
              "maps": n_maps, "steps": steps, "obstacles": DEFAULT_OBSTACLES,
              "obstacle_size": 1, "map_seeds": [int(s) for s in map_seeds],
              "disjoint_from_test_maps": True}
    return traces, record


def decision_steps(log_proba: Sequence[np.ndarray], truth: np.ndarray) -> np.ndarray:
    """Per trace, the first step T after which the running decision (argmax of the summed
    log-likelihood over steps 1..t) is the true behaviour for every t ≥ T; inf if it is wrong
    at the end."""
    out = np.empty(len(log_proba))
    for i, (rows, true) in enumerate(zip(log_proba, truth)):
        wrong = np.flatnonzero(np.cumsum(rows, axis=1).argmax(axis=0) != true)
        if wrong.size and wrong[-1] == rows.shape[1] - 1:
            out[i] = np.inf
        else:
            out[i] = wrong[-1] + 2 if wrong.size else 1
    return out


def evaluate(models, test: BatchResult | list[Trace], n_maps: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """(confusion (recognised, true), decision steps (true, map)) of ``models`` on the test
    (pass the same list of traces to every call: their context features are computed once)."""
    traces = test if isinstance(test, list) else [
        Trace(x, y) for x, y in zip(test.percepts, test.actions)]
    k = len(models)
    log_proba = context_log_proba(models, traces)
    totals = np.stack([r.sum(axis=1) for r in log_proba], axis=1)          # (M, traces)
    winners = totals.argmax(axis=0).reshape(k, n_maps)
    confusion = np.stack([(winners == m).mean(axis=1) for m in range(k)])
    truth = np.repeat(np.arange(k), n_maps)
    return confusion, decision_steps(log_proba, truth).reshape(k, n_maps)


def ablation_variants(selection: Selection
                      ) -> list[tuple[str, tuple[str, ...], dict, dict]]:
    """(name, contexts, params, per-behaviour strengths) of the selected model with one
    ingredient taken out."""
    contexts, params, own = selection.contexts, selection.params, selection.strengths
    fewer = tuple(c for c in contexts if c != "recency") if "recency" in contexts \
        else contexts[:-1]
    variants = [
        ("selected model", contexts, params, own),
        ("no adaptive counts (adapt 0)", contexts, {**params, "adapt": 0.0}, own),
        ("no population prior (population 0)", contexts, {**params, "population": 0.0}, own),
        ("fixed first-order context (x only)", ("x",), params, own),
        (f"without '{'recency' if 'recency' in contexts else contexts[-1]}'", fewer, params,
         own),
        ("near-uniform smoothing (strength 100)", contexts, {**params, "strength": 100.0}, {}),
    ]
    if own:
        variants.append(("one strength for every behaviour", contexts, params, {}))
    return [v for v in variants if v[1]]


def run_context(train: dict[str, list[Trace]], test: BatchResult, n_maps: int, seed: int,
                steps: int, validation_maps: int = DEFAULT_VALIDATION_MAPS,
                ablation: bool = True, bar=None, refine_maps: int = DEFAULT_REFINE_MAPS,
                mixture: bool = True) -> ContextResult:
    """Select on validation, fit on the training maps, report the test set once."""
    validation, record = validation_set(seed, validation_maps, steps)
    refine_maps = max(refine_maps, validation_maps)
    refine, refine_record = validation_set(seed, refine_maps, steps)
    record["refine_maps"] = refine_maps
    record["refine_map_seeds"] = refine_record["map_seeds"]
    selection = select(train, validation, progress=bar, refine=refine)
    models = fit_models(train, selection.contexts, selection.strengths, **selection.params)
    test = [Trace(x, y) for x, y in zip(test.percepts, test.actions)]
    confusion, decisions = evaluate(models, test, n_maps)
    if bar is not None:
        bar.update()
    result = ContextResult(confusion, decisions, selection, record)
    if mixture:
        chains = mixture_chains(selection.contexts)
        mixed = fit_mixtures(train, chains, selection.strengths, **selection.params)
        flat = [t for name in STRATEGY_NAMES for t in refine[name]]
        truth = np.repeat(np.arange(len(STRATEGY_NAMES)), [len(refine[n]) for n in
                                                           STRATEGY_NAMES])
        errors, loss = validation_loss(mixed, flat, truth)
        result.mixture = MixtureResult(*evaluate(mixed, test, n_maps), chains, loss, errors)
        if bar is not None:
            bar.update()
    if ablation:
        for name, contexts, params, own in ablation_variants(selection):
            if name == "selected model":
                diag = np.diag(confusion)
            else:
                diag = np.diag(evaluate(fit_models(train, contexts, own, **params), test,
                                        n_maps)[0])
            result.ablation.append({"variant": name, "contexts": list(contexts), **params,
                                    "strengths": own, "diagonal": diag.round(6).tolist(),
                                    "mean": round(float(diag.mean()), 6)})
            if bar is not None:
                bar.update()
    return result


def stages(ablation: bool) -> int:
    """Progress-bar steps :func:`run_context` reports (an upper bound for the selection)."""
    n_features = len(GRID_FEATURES)
    selection = sum(range(n_features - 4, n_features + 1)) + int(np.prod(
        [len(v) for v in GRID.values()]))
    refine = 2 * 6                                   # step 3: two factors per behaviour
    return selection + refine + 2 + (6 if ablation else 0)


def format_context(result: ContextResult, pfa: dict[int, RecognitionTables],
                   policy: dict[int, RecognitionTables] | None) -> str:
    """Table 3 of the context model, the comparison rows, decisions and the ablation."""
    names = list(STRATEGY_NAMES)
    header = ["recognised \\ true"] + names
    rows = [[name] + [f"{result.confusion[m, n]:.2f}" for n in range(len(names))]
            for m, name in enumerate(names)]
    sel, val = result.selection, result.validation
    out = ["### Beyond the paper: the adaptive context model (action-only, back-off contexts, "
           "Witten–Bell, online counts, population prior)\n",
           f"Chosen on {val['maps']} validation maps (seed {val['seed']}, streams "
           f"{val['map_stream']}/{val['agent_stream']}, "
           f"disjoint from the test maps) by greedy forward selection on the recogniser's "
           f"log-loss: contexts {' < '.join(sel.contexts)}; strength {sel.params['strength']:g}, "
           f"adapt {sel.params['adapt']:g}, population {sel.params['population']:g} "
           f"(validation log-loss {sel.log_loss:.4f} nats, {sel.errors} errors); "
           f"per-behaviour strengths on {val.get('refine_maps', 0)} validation maps: "
           + (", ".join(f"{k} {v:g}" for k, v in sel.strengths.items()) or "none changed")
           + (f" (log-loss {sel.refine_log_loss:.4f} nats)" if sel.refine_log_loss is not None
              else "") + ".\n",
           "#### Table 3, context model: confusion (recognised row, true column)\n",
           markdown_table(header, rows),
           f"\nMean recognition rate: {result.diagonal.mean():.3f}\n"]
    header = ["method"] + names + ["mean"]
    rows = []
    for model in pfa:
        paper = np.diag(np.array(TABLE3_CONFUSION[model]))
        rows.append([f"paper PFA, Model {model}, Eq. 5"] + [f"{v:.2f}" for v in paper]
                    + [f"{paper.mean():.3f}"])
    for model, t in pfa.items():
        d = np.diag(t.confusion)
        rows.append([f"our PFA, Model {model}, Eq. 5"] + [f"{v:.2f}" for v in d]
                    + [f"{d.mean():.3f}"])
    for model, t in (policy or {}).items():
        d = np.diag(t.confusion)
        rows.append([f"our PFA, Model {model}, policy"] + [f"{v:.2f}" for v in d]
                    + [f"{d.mean():.3f}"])
    d = result.diagonal
    rows.append(["**context model**"] + [f"**{v:.2f}**" for v in d] + [f"**{d.mean():.3f}**"])
    if result.mixture is not None:
        d = result.mixture.diagonal
        rows.append(["**context model, chain mixture**"] + [f"**{v:.2f}**" for v in d]
                     + [f"**{d.mean():.3f}**"])
    out += ["#### Recognition rate (diagonal of Table 3) by method\n",
            markdown_table(header, rows)]
    med, p90 = decision_summary(result.decision_steps)
    rows = [[name, _steps(med[n]), _steps(p90[n]),
             f"{np.isfinite(result.decision_steps[n]).mean():.2f}"]
            for n, name in enumerate(names)]
    out += ["\n#### Steps to decision (context model): the step after which the running "
            "decision is right and stays right\n",
            markdown_table(["true strategy", "median", "90th percentile", "right at the end"],
                           rows)]
    mix = result.mixture
    if mix is not None:
        med, p90 = decision_summary(mix.decision_steps)
        rows = [[name, _steps(med[n]), _steps(p90[n]),
                 f"{np.isfinite(mix.decision_steps[n]).mean():.2f}"]
                for n, name in enumerate(names)]
        out += ["\n#### The chain mixture (lfo_recognizer.mixture)\n",
                f"Each behaviour is the Bayesian average, uniform prior, of {len(mix.chains)} "
                f"context models with the selection's hyper-parameters, one per chain: "
                + "; ".join(" < ".join(c) for c in mix.chains)
                + f" (the selected chain and the fixed candidates, no selection among them; "
                f"log-loss on the {val.get('refine_maps', 0)} validation maps "
                f"{mix.validation_log_loss:.4f} nats, {mix.validation_errors} errors).\n",
                "Confusion (recognised row, true column):\n",
                markdown_table(["recognised \\ true"] + names,
                               [[name] + [f"{mix.confusion[m, n]:.2f}"
                                          for n in range(len(names))]
                                for m, name in enumerate(names)]),
                "\nSteps to decision (chain mixture):\n",
                markdown_table(["true strategy", "median", "90th percentile",
                                "right at the end"], rows)]
    if result.ablation:
        rows = [[a["variant"]] + [f"{v:.2f}" for v in a["diagonal"]] + [f"{a['mean']:.3f}"]
                for a in result.ablation]
        out += ["\n#### Ablation (test set): each ingredient taken out of the selected model\n",
                markdown_table(["variant"] + names + ["mean"], rows)]
    return "\n".join(out) + "\n"


def decision_summary(steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median and 90th percentile per strategy (inf where a trace is never decided)."""
    return (np.percentile(steps, 50, axis=1, method="higher"),
            np.percentile(steps, 90, axis=1, method="higher"))


def _steps(value: float) -> str:
    return f"{value:.0f}" if np.isfinite(value) else "never"


def context_json(result: ContextResult) -> dict:
    med, p90 = decision_summary(result.decision_steps)

    def finite(values):
        return [float(v) if np.isfinite(v) else None for v in values]

    return {"selection": result.selection.as_dict(), "validation": result.validation,
            "steps_to_decision": {"median": finite(med), "p90": finite(p90),
                                  "per_map": [finite(r) for r in result.decision_steps]},
            "ablation": result.ablation,
            **({} if result.mixture is None else {"mixture": {
                "chains": [list(c) for c in result.mixture.chains],
                "refine_log_loss": round(result.mixture.validation_log_loss, 6),
                "refine_errors": result.mixture.validation_errors,
                "steps_to_decision": dict(zip(("median", "p90"), (
                    finite(v) for v in decision_summary(result.mixture.decision_steps)))),
            }})}


def plot_decisions(result: ContextResult, directory: Path) -> Path:
    """The fraction of test maps decided (right and staying right) by each step."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.5, 4.5), constrained_layout=True)
    runs = [(result.decision_steps, "-", "one chain")]
    if result.mixture is not None:
        runs.insert(0, (result.mixture.decision_steps, "-", "chain mixture"))
        runs[1] = (result.decision_steps, ":", "one chain")
    for decisions, style, method in runs:
        for n, name in enumerate(STRATEGY_NAMES):
            steps = np.sort(decisions[n])
            finite = steps[np.isfinite(steps)]
            ax.step(np.r_[0, finite], np.arange(finite.size + 1) / steps.size, where="post",
                    linestyle=style, color=f"C{n}",
                    label=f"{name}" + (f" ({method})" if len(runs) > 1 else ""))
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("observed steps")
    ax.set_ylabel("fraction of test maps decided right for good")
    ax.set_title("Context model: steps to decision"
                 + (" (solid: chain mixture, dotted: one chain)" if len(runs) > 1 else ""))
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7, ncol=2 if len(runs) > 1 else 1)
    path = directory / "steps_to_decision.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

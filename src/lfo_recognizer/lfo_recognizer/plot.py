"""Picture a run: the map with the robot's trajectory beside each PFA's running risk.

``ros2 run lfo_recognizer plot BAG [--models DIR] [--out PNG]`` reads a bag: the map from its
``map`` topic (nav_msgs/OccupancyGrid; without one, the odometry's extent is drawn blank), the
trajectory from ``odom`` (nav_msgs/Odometry), and the paired observations from ``scan`` +
``cmd_vel`` (the same pipeline as ``train`` and ``recognize``), scored step by step by a
:class:`~lfo_recognizer.recognition.RiskStream` over the PFAs in ``--models`` (model files of
one memory model). :func:`plot_run` is the reusable part (the live demo calls it too).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfo_recognizer import cli
from lfo_recognizer.alphabets import check_alphabet, load_alphabet
from lfo_recognizer.bags import BagError, BagReader, extract_observations, get_message
from lfo_recognizer.cli import add_bag_arguments, any_case, output_file, run_tool
from lfo_recognizer.observations import DEFAULT_OBSTACLE_RANGE
from lfo_recognizer.pfa import SCORES, ModelFileError, load_models
from roomba_sim.errors import LfoError

EXAMPLE = """examples:
  ros2 run lfo_recognizer plot bags/RND_WALK_office --models models/ --model 3 --out run.png
  ros2 run lfo_recognizer plot my_bag/ --scan-topic /r1/scan --cmd-topic /r1/cmd_vel"""


@dataclass
class MapImage:
    """An occupancy image in the map frame: ``occupied[i, j]`` is the cell at
    x = origin_x + (j + 0.5) resolution, y = origin_y + (i + 0.5) resolution (rows bottom-up,
    as in nav_msgs/OccupancyGrid); ``unknown`` marks cells with no information."""

    occupied: np.ndarray
    origin: tuple[float, float] = (-0.5, -0.5)
    resolution: float = 1.0
    unknown: np.ndarray | None = None

    @classmethod
    def from_grid(cls, grid) -> MapImage:
        """A :class:`roomba_sim.world.Grid` in the sim's frame (x = col, y = rows-1-row)."""
        return cls(np.asarray(grid.occupied, bool)[::-1])

    @classmethod
    def from_occupancy_grid(cls, msg) -> MapImage:
        data = np.asarray(msg.data, dtype=np.int16).reshape(msg.info.height, msg.info.width)
        origin = msg.info.origin.position
        return cls(data >= 50, (float(origin.x), float(origin.y)),
                   float(msg.info.resolution) or 1.0, data < 0)

    @property
    def extent(self) -> list[float]:
        h, w = self.occupied.shape
        x0, y0 = self.origin
        return [x0, x0 + w * self.resolution, y0, y0 + h * self.resolution]


def plot_run(grid_or_none, positions, risk_history, labels: Sequence[str], path,
             title: str | None = None, truth: str | None = None,
             risk_label: str = "running risk R (Eq. 5)", risk_unit: str = "nats") -> Path:
    """Write a PNG: map + trajectory (left), running risk per PFA over the steps (right).

    grid_or_none: a :class:`MapImage`, a roomba_sim ``Grid``, or None (blank, odometry extent).
    positions: (n, 2) robot positions (x, y) in the map frame (metres). risk_history: (steps,
    k) running risks, one column per label (inf/NaN before the first state are not drawn), in
    ``risk_unit`` (``RiskStream`` computes natural logs: nats). The trajectory is coloured by
    time (so the direction of travel shows); the risk legend is ranked, lowest (most likely)
    first; both legends sit outside the data.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    risks = np.asarray(risk_history, dtype=float)
    if risks.size:
        risks = risks.reshape(len(risks), -1)
    image = grid_or_none
    if image is not None and not isinstance(image, MapImage):
        image = MapImage.from_grid(image)
    fig, (ax_map, ax_risk) = plt.subplots(1, 2, figsize=(15, 5.8),
                                          gridspec_kw={"width_ratios": [1.25, 1]})
    if image is not None:
        shown = np.where(image.occupied, 0.15, 1.0)
        if image.unknown is not None:
            shown = np.where(image.unknown, 0.6, shown)
        ax_map.imshow(shown, cmap="gray", vmin=0, vmax=1, origin="lower",
                      extent=image.extent, interpolation="nearest")
    elif len(pos):
        lo, hi = pos.min(axis=0) - 1, pos.max(axis=0) + 1
        ax_map.set_xlim(lo[0], hi[0])
        ax_map.set_ylim(lo[1], hi[1])
    if len(pos):
        if len(pos) > 1:
            segments = np.stack([pos[:-1], pos[1:]], axis=1)
            line = LineCollection(segments, cmap="viridis", linewidths=1.4, alpha=0.9)
            line.set_array(np.arange(1, len(pos)))
            ax_map.add_collection(line)
            bar = fig.colorbar(line, ax=ax_map, fraction=0.035, pad=0.02)
            bar.set_label("step (trajectory colour: early → late)")
        ax_map.plot(*pos[0], "o", color="tab:green", ms=7, label="start", mec="black")
        ax_map.plot(*pos[-1], "s", color="tab:red", ms=7, label="end", mec="black")
        ax_map.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8,
                      frameon=False)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    cells = "" if image is None else f", {image.resolution:g} m cells"
    ax_map.set_title(f"map and trajectory ({len(pos)} poses{cells})")
    if risks.size and len(labels):
        steps = np.arange(1, len(risks) + 1)
        final = risks[-1]
        best = int(np.nanargmin(np.where(np.isfinite(final), final, np.nan))) if np.isfinite(
            final).any() else None
        ranked = sorted(range(len(labels)),
                        key=lambda j: final[j] if np.isfinite(final[j]) else np.inf)
        for j in ranked:                  # legend order: lowest final risk (most likely) first
            col = np.where(np.isfinite(risks[:, j]), risks[:, j], np.nan)
            ax_risk.plot(steps, col, lw=2.2 if j == best else 1.1, color=f"C{j % 10}",
                         label=f"{labels[j]} ({final[j]:.3f} {risk_unit})")
        ax_risk.set_xlabel("step (paired observations)")
        ax_risk.set_ylabel(f"{risk_label} [{risk_unit} per step]\nlower = more likely")
        ax_risk.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                       title="final risk, ranked", title_fontsize=8)
        verdict = f"recognised {labels[best]}" if best is not None else "no state yet"
        if truth:
            verdict += f" (truth {truth})"
        ax_risk.set_title(verdict)
        ax_risk.grid(alpha=0.3)
    else:
        ax_risk.text(0.5, 0.5, "no models given (--models DIR)", ha="center", va="center",
                     transform=ax_risk.transAxes)
        ax_risk.set_axis_off()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def read_run(bag, scan_topic: str = "scan", cmd_topic: str = "cmd_vel",
             map_topic: str = "map", odom_topic: str = "odom",
             obstacle_range: float = DEFAULT_OBSTACLE_RANGE, alphabet=None):
    """(MapImage or None, (n, 2) odom positions, observations, stats) of one bag, its scans
    and commands read through ``alphabet`` (default ``grid``)."""
    from rclpy.serialization import deserialize_message
    reader = BagReader(bag)
    names = {}
    for key, topic, type_name in (("map", map_topic, "nav_msgs/msg/OccupancyGrid"),
                                  ("odom", odom_topic, "nav_msgs/msg/Odometry")):
        try:
            info = reader.resolve(topic)
        except BagError:
            continue
        if info.type == type_name and info.message_count:
            names[key] = info.name
    image, positions = None, []
    if names:
        grid_cls, odom_cls = (get_message("nav_msgs/msg/OccupancyGrid"),
                              get_message("nav_msgs/msg/Odometry"))
        for msg in reader.messages(names.values()):
            if msg.topic == names.get("map"):
                image = MapImage.from_occupancy_grid(deserialize_message(msg.data, grid_cls))
            else:
                p = deserialize_message(msg.data, odom_cls).pose.pose.position
                positions.append((p.x, p.y))
    observations, stats = extract_observations(reader, scan_topic, cmd_topic, obstacle_range,
                                               alphabet)
    return image, np.array(positions, dtype=float).reshape(-1, 2), observations, stats


def risk_history(pfas, observations, window: int = 100, score: str = "joint") -> np.ndarray:
    """(steps, k) running risk after every observation."""
    from lfo_recognizer.recognition import RiskStream
    stream = RiskStream(pfas, window=window, score=score)
    out = np.empty((len(observations), len(pfas)))
    for t, obs in enumerate(observations):
        stream.update(obs.percept, obs.action)
        out[t] = stream.risk
    return out


def model_files(paths: Sequence[Path], model: int | None) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            pattern = f"*.model{model}.json" if model else "*.json"
            # PFAs only: not the context models or run n-gram classifiers
            files += sorted(f for f in p.glob(pattern)
                            if not f.name.endswith((".context.json", ".run_grams.json")))
        elif p.is_file():
            files.append(p)
        else:
            raise ModelFileError(f"--models {p}: no such file or directory")
    if not files:
        raise ModelFileError(f"no model files (*.json{f' of model {model}' if model else ''}) "
                             f"in {', '.join(map(str, paths))}; train some with "
                             f"'ros2 run lfo_recognizer train'")
    return files


def build_parser() -> argparse.ArgumentParser:
    parser = cli.ArgumentParser(
        prog="plot", description=__doc__.split("\n")[0], epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path, help="bag directory or .mcap file")
    parser.add_argument("--models", type=Path, nargs="+", metavar="DIR_OR_FILE",
                        help="model files, or directories of them, of one memory model")
    parser.add_argument("--model", type=int, choices=(1, 2, 3),
                        help="in directories, take only NAME.model{N}.json")
    parser.add_argument("--out", type=output_file([".png", ".pdf", ".svg"]),
                        help="picture to write: .png, .pdf or .svg (default: <bag>.png)")
    add_bag_arguments(parser, extra_topics=("map", "odom"))
    parser.add_argument("--score", type=any_case(SCORES), choices=SCORES, default="joint",
                        help="joint: Eq. 5; policy: actions only (default: joint)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    alphabet = load_alphabet(args.alphabet, args.obstacle_range)
    pfas = []
    if args.models:
        try:
            pfas = load_models(model_files(args.models, args.model), args.model)
        except ModelFileError as exc:
            if "mix memory models" in str(exc) and args.model is None:
                raise ModelFileError(f"{exc} (add --model 1, 2 or 3)") from None
            raise
    for pfa in pfas:
        check_alphabet(pfa.alphabet_, alphabet, f"model {pfa.label or '?'!r}",
                       (pfa.n_percepts_, pfa.n_actions_), "--alphabet ")
    image, positions, observations, stats = read_run(
        args.bag, args.scan_topic, args.cmd_topic, args.map_topic, args.odom_topic,
        args.obstacle_range, alphabet)
    risks = risk_history(pfas, observations, score=args.score) if pfas else np.zeros((0, 0))
    out = args.out or Path(str(args.bag).rstrip("/")).with_suffix(".png")
    try:
        plot_run(image, positions, risks, [p.label for p in pfas], out,
                 title=f"{args.bag} — {stats.steps} steps"
                       + (f", memory model {pfas[0].model}" if pfas else ""),
                 risk_label="running risk R (Eq. 5)" if args.score == "joint"
                 else "running policy risk −mean log P(y|q)")
    except OSError as exc:
        raise LfoError(f"cannot write {out} ({exc.strerror})") from None
    verdict = ""
    if pfas and len(risks):
        final = risks[-1]
        verdict = (f"; recognised {pfas[int(np.argmin(final))].label} ("
                   + ", ".join(f"{p.label} {r:.3f}" for p, r in zip(pfas, final)) + ")")
    print(f"wrote {out}: {stats.steps} steps, {len(positions)} poses"
          f"{', map' if image is not None else ', no map'}{verdict}")
    return 0


def entry_point() -> None:
    sys.exit(run_tool(main))


if __name__ == "__main__":
    entry_point()

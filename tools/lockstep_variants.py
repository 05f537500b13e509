#!/usr/bin/env python3
"""Lockstep sim + strategy (diff-drive, IR-SIM) under rclpy executor variants, alternated.

Each round runs every variant once, in order: the `sim` and `strategy` nodes as separate
processes on a private ROS_DOMAIN_ID, ``--steps`` lockstep steps, and prints the sim's own
steps/s. The medians per variant come at the end. Variants patch both nodes before they
start (a diagnosis, nothing here is used by the nodes):

* ``base``: the nodes as shipped;
* ``events``: publishers and subscriptions without rclpy's default QoS event handlers (the
  "incompatible QoS" and "incompatible type" warnings), which are waitables in every wait;
* ``guard``: the executor's callback handler does not trigger its guard condition, so a
  message costs one wait instead of two (safe for a single-threaded executor only);
* ``both``: the two together.

With ``--timing`` each node also prints the median time of its callbacks (IR-SIM's step,
the scan and odom publish, the strategy's callback and its publish). Used for docs/diff_drive.md,
Bench ("The bar at the host's edge").

    PYTHONPATH=src/roomba_sim:src/lfo_recognizer .venv/bin/python tools/lockstep_variants.py \\
        --rounds 8 --variants base,events,guard
"""

from __future__ import annotations

import argparse
import atexit
import os
import re
import statistics
import subprocess
import sys
import time

VARIANTS = ("base", "events", "guard", "both")


def patch_events() -> None:
    """New publishers and subscriptions get no default QoS event handlers."""
    import rclpy.node
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    create_publisher = rclpy.node.Node.create_publisher
    create_subscription = rclpy.node.Node.create_subscription

    def publisher(self, *args, event_callbacks=None, **kwargs):
        event_callbacks = event_callbacks or PublisherEventCallbacks()
        event_callbacks.use_default_callbacks = False
        return create_publisher(self, *args, event_callbacks=event_callbacks, **kwargs)

    def subscription(self, *args, event_callbacks=None, **kwargs):
        event_callbacks = event_callbacks or SubscriptionEventCallbacks()
        event_callbacks.use_default_callbacks = False
        return create_subscription(self, *args, event_callbacks=event_callbacks, **kwargs)

    rclpy.node.Node.create_publisher = publisher
    rclpy.node.Node.create_subscription = subscription


def patch_guard() -> None:
    """The executor's handlers get a guard whose trigger does nothing."""
    import rclpy.executors

    class Silent:
        def trigger(self) -> None:
            pass

    make_handler = rclpy.executors.Executor._make_handler
    silent = Silent()

    def handler(self, entity, node, take_from_wait_list):
        guard, self._guard = self._guard, silent
        try:
            return make_handler(self, entity, node, take_from_wait_list)
        finally:
            self._guard = guard

    rclpy.executors.Executor._make_handler = handler


def add_timers(which: str) -> None:
    """Time the node's callbacks; print the medians (ms) to stderr at exit."""
    times: dict[str, list[float]] = {}

    def timed(owner, name: str, key: str) -> None:
        function = getattr(owner, name)

        def wrapper(*args, **kwargs):
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                times.setdefault(key, []).append(time.perf_counter() - started)

        setattr(owner, name, wrapper)

    import rclpy.publisher

    timed(rclpy.publisher.Publisher, "publish", "publish")
    if which == "sim":
        from roomba_sim import irsim_world, sim_node
        timed(irsim_world.IrSimWorld, "step", "IR-SIM step")
        timed(sim_node.SimNode, "publish_state", "publish_state")
        timed(sim_node.SimNode, "on_command_lockstep", "command callback")
    else:
        from roomba_sim import driver_node, strategy_node
        timed(strategy_node.StrategyNode, "answer", "strategy")
        timed(driver_node.DriverNode, "on_scan", "scan callback")
    atexit.register(lambda: print(f"{which} timing: " + ", ".join(
        f"{k} {statistics.median(v) * 1e3:.3f} ms" for k, v in times.items()),
        file=sys.stderr, flush=True))


def run_node(which: str, variant: str, timing: bool, ros_args: list[str]) -> int:
    if variant in ("events", "both"):
        patch_events()
    if variant in ("guard", "both"):
        patch_guard()
    if timing:
        add_timers(which)
    if which == "sim":
        from roomba_sim import sim_node
        return sim_node.main(["sim", *ros_args])
    from roomba_sim import strategy_node
    return strategy_node.main(["strategy", *ros_args])


def one_run(variant: str, steps: int, domain: int, timing: bool) -> tuple[float, str]:
    """(the sim's steps/s, the timing lines) of one lockstep run."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    me = [sys.executable, os.path.abspath(__file__), "--variant", variant] + (
        ["--timing"] if timing else [])
    common = ["--ros-args", "-r", f"__ns:=/lockstep_variants_{os.getpid()}",
              "-p", "world:=diff_drive"]
    strategy = subprocess.Popen(
        [*me, "--node", "strategy", *common, "-p", "strategy:=RND_CRASH", "-p", "seed:=7"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        sim = subprocess.run(
            [*me, "--node", "sim", *common, "-p", "seed:=3", "-p", f"max_steps:={steps}",
             "-p", "wait_subscribers:=1", "-p", "mode:=lockstep"],
            env=env, capture_output=True, text=True, timeout=120)
    finally:
        strategy.send_signal(2)
        try:
            _, strategy_err = strategy.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            strategy.kill()
            _, strategy_err = strategy.communicate()
    found = re.search(r"\(([0-9]+) steps/s\)", sim.stderr)
    if not found:
        sys.exit(f"lockstep_variants: the sim printed no rate:\n{sim.stderr[-2000:]}")
    lines = [ln for ln in (sim.stderr + strategy_err).splitlines() if " timing: " in ln]
    return float(found.group(1)), "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False,
                                     epilog="example: tools/lockstep_variants.py --rounds 8 "
                                            "--variants base,events,guard")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--variants", default="base,events",
                        help=f"comma-separated, of {', '.join(VARIANTS)}")
    parser.add_argument("--timing", action="store_true", help="time the nodes' callbacks")
    parser.add_argument("--domain", type=int, default=163, help="ROS_DOMAIN_ID of the runs")
    parser.add_argument("--node", choices=("sim", "strategy"), help=argparse.SUPPRESS)
    parser.add_argument("--variant", default="base", help=argparse.SUPPRESS)
    args, ros_args = parser.parse_known_args()
    if args.node:
        return run_node(args.node, args.variant, args.timing, ros_args)
    variants = args.variants.split(",")
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variant(s) {', '.join(unknown)}; choose from {VARIANTS}")
    rates: dict[str, list[float]] = {v: [] for v in variants}
    for round_ in range(1, args.rounds + 1):
        for variant in variants:
            rate, timing = one_run(variant, args.steps, args.domain, args.timing)
            rates[variant].append(rate)
            print(f"round {round_} {variant}: {rate:.0f} steps/s" + (
                f"\n{timing}" if timing else ""), flush=True)
    for variant, values in rates.items():
        print(f"{variant}: median {statistics.median(values):.0f} steps/s over "
              f"{len(values)} runs ({', '.join(f'{v:.0f}' for v in values)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

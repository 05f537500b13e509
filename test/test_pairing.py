"""Pairing survives reordered delivery (unit test, no DDS): ObservationPairer fed real
sensor_msgs/LaserScan and geometry_msgs/TwistStamped / Twist objects out of order."""

from __future__ import annotations

import math
import random

import pytest
from geometry_msgs.msg import Twist, TwistStamped
from sensor_msgs.msg import LaserScan

from lfo_recognizer.observations import (
    ACTION_VELOCITIES,
    ObservationPairer,
    discretize_scan,
    stamp_to_ns,
    twist_to_action,
)
from roomba_sim.sensors import grid_ranges
from roomba_sim.world import random_map

BASE_NS = 1_700_000_000 * 1_000_000_000


def make_scan(stamp_ns: int, ranges) -> LaserScan:
    scan = LaserScan()
    scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    scan.angle_min, scan.angle_increment = 0.0, math.pi / 2
    scan.angle_max, scan.range_max = 3 * math.pi / 2, 100.0
    scan.ranges = [float(r) for r in ranges]
    return scan


def make_command(stamp_ns: int | None, action: int):
    vx, vy = ACTION_VELOCITIES[action]
    if stamp_ns is None:
        msg = twist = Twist()
    else:
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        twist = msg.twist
    twist.linear.x, twist.linear.y = vx, vy
    return msg


def feed(pairer: ObservationPairer, msg):
    """What recognize_node does with one message."""
    if isinstance(msg, LaserScan):
        return pairer.add_scan(discretize_scan(msg), stamp_to_ns(msg.header.stamp))
    stamp = stamp_to_ns(msg.header.stamp) if isinstance(msg, TwistStamped) else None
    return pairer.add_command(twist_to_action(msg), stamp)


@pytest.fixture
def episode():
    """60 steps of (stamp, scan, command) from a random map, stamps 1 ms + jitter apart."""
    grid = random_map(7)
    rng = random.Random(3)
    row, col = grid.start
    steps = []
    stamp = BASE_NS
    for _ in range(60):
        stamp += 1_000_000 + rng.randrange(1000)     # unique, increasing, not round numbers
        action = rng.randrange(4)
        steps.append((stamp, grid.percept(row, col), action,
                      make_scan(stamp, grid_ranges(grid, row, col))))
        row, col = grid.step(row, col, action)
    return steps


def test_scan_message_gives_the_grid_percept(episode):
    for _, percept, _, scan in episode:
        assert discretize_scan(scan) == percept


def test_in_order_stamped(episode):
    pairer = ObservationPairer(stamped=True)
    out = []
    for stamp, _, action, scan in episode:
        out += feed(pairer, scan)
        out += feed(pairer, make_command(stamp, action))
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (s, x, y) for s, x, y, _ in episode]
    assert pairer.stats.as_dict() == {"paired": 60, "unpaired_scans": 0,
                                      "unpaired_commands": 0, "duplicate_scans": 0,
                                      "duplicate_commands": 0, "late": 0, "invalid": 0}


def interleave(scans, commands, rng, max_lead=6):
    """A random interleaving of two in-order streams (DDS keeps each topic's order, not the
    order across topics); either stream runs up to ``max_lead`` messages ahead."""
    i = j = 0
    out = []
    while i < len(scans) or j < len(commands):
        can_scan = i < len(scans) and i - j < max_lead
        can_cmd = j < len(commands) and j - i < max_lead
        if can_scan and (not can_cmd or rng.random() < 0.5):
            out.append(scans[i])
            i += 1
        else:
            out.append(commands[j])
            j += 1
    return out


@pytest.mark.parametrize("shuffle_seed", range(10))
def test_out_of_order_stamped_pairs_exactly(episode, shuffle_seed):
    """Commands before their scans, scans several steps ahead: pairs stay exact, in order."""
    scans = [scan for *_, scan in episode]
    commands = [make_command(stamp, action) for stamp, _, action, _ in episode]
    messages = interleave(scans, commands, random.Random(shuffle_seed))
    pairer = ObservationPairer(stamped=True)
    out = []
    for msg in messages:
        out += feed(pairer, msg)
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (s, x, y) for s, x, y, _ in episode]          # all released without a flush
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_scans, stats.unpaired_commands, stats.late,
            stats.duplicate_scans, stats.duplicate_commands) == (60, 0, 0, 0, 0, 0)


def test_scans_overtaking_each_other(episode):
    """scan 2 before scan 1, and the command of step 1 before scan 1: still exact."""
    (s1, x1, a1, scan1), (s2, x2, a2, scan2), (s3, x3, a3, scan3) = episode[:3]
    pairer = ObservationPairer(stamped=True)
    out = []
    for msg in (scan2, make_command(s1, a1), make_command(s2, a2), scan3, scan1,
                make_command(s3, a3)):
        out += feed(pairer, msg)
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (s1, x1, a1), (s2, x2, a2), (s3, x3, a3)]


def test_a_whole_step_overtaken_is_counted_not_mixed_in(episode):
    """Both messages of step 1 after the complete step 2: step 2 was already released, so
    step 1 is reported (late command, duplicate scan) and never inserted out of order."""
    (s1, _, a1, scan1), (s2, x2, a2, scan2) = episode[:2]
    pairer = ObservationPairer(stamped=True)
    out = []
    for msg in (scan2, make_command(s2, a2), scan1, make_command(s1, a1)):
        out += feed(pairer, msg)
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [(s2, x2, a2)]
    stats = pairer.stats
    assert (stats.paired, stats.duplicate_scans, stats.late) == (1, 1, 1)


def test_command_first_then_scan(episode):
    stamp, percept, action, scan = episode[0]
    pairer = ObservationPairer(stamped=True)
    assert feed(pairer, make_command(stamp, action)) == []
    (obs,) = feed(pairer, scan)
    assert (obs.stamp_ns, obs.percept, obs.action) == (stamp, percept, action)


def test_duplicates_and_late_commands_are_counted(episode):
    pairer = ObservationPairer(stamped=True)
    (s0, _, a0, scan0), (s1, _, a1, scan1) = episode[:2]
    feed(pairer, scan0)
    feed(pairer, scan0)                                   # the lockstep sim's re-send
    assert len(feed(pairer, make_command(s0, a0))) == 1
    assert feed(pairer, make_command(s0, a0)) == []       # answered twice: after release
    feed(pairer, scan1)
    feed(pairer, make_command(s1, a1))
    assert feed(pairer, scan0) == []                      # a scan already paired
    stats = pairer.stats
    assert (stats.paired, stats.duplicate_scans, stats.late) == (2, 2, 1)


class FakeClock:
    """Seconds, advanced by hand: the pairer's timeouts without sleeping."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_a_scan_never_answered_is_given_up_after_the_timeout(episode):
    """Scan 0 never gets its command: the later pairs wait behind it for pair_timeout, not
    for a count of newer stamps; then it is counted unpaired and they come out in order."""
    clock = FakeClock()
    pairer = ObservationPairer(stamped=True, pair_timeout=1.0, clock=clock)
    out = feed(pairer, episode[0][3])
    for stamp, _, action, scan in episode[1:50]:         # 49 newer steps, 0.01 s apart
        clock.now += 0.01
        out += feed(pairer, scan)
        out += feed(pairer, make_command(stamp, action))
    assert out == [] and pairer.pending == 50
    clock.now += 0.6                                      # 1.09 s after scan 0 arrived
    out += pairer.expire()
    assert [o.stamp_ns for o in out] == [s for s, *_ in episode[1:50]]
    assert pairer.stats.unpaired_scans == 1 and pairer.pending == 0


def test_in_order_topics_give_up_a_skipped_scan_at_once(episode):
    """in_order (recognize's default): the command of step 1 arriving shows that scan 0 will
    never be answered, so nothing waits pair_timeout behind it, and the result is the same."""
    clock = FakeClock()
    pairer = ObservationPairer(stamped=True, pair_timeout=1.0, clock=clock, in_order=True)
    out = feed(pairer, episode[0][3])
    for stamp, _, action, scan in episode[1:50]:
        clock.now += 0.01
        out += feed(pairer, scan)
        out += feed(pairer, make_command(stamp, action))
    assert [o.stamp_ns for o in out] == [s for s, *_ in episode[1:50]]
    assert pairer.stats.unpaired_scans == 1 and pairer.pending == 0


def test_in_order_topics_joined_mid_stream(episode):
    """Joining a running robot, cmd_vel matched first: the commands of scans sent before the
    scan subscription matched are given up when the first later scan comes, not after 10 s."""
    pairer = ObservationPairer(stamped=True, in_order=True)
    out = []
    for stamp, _, action, _ in episode[:5]:               # their scans were never received
        out += feed(pairer, make_command(stamp, action))
    for stamp, _, action, scan in episode[5:20]:
        out += feed(pairer, scan)
        out += feed(pairer, make_command(stamp, action))
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (s, x, y) for s, x, y, _ in episode[5:20]]
    assert pairer.stats.unpaired_commands == 5 and pairer.pending == 0


@pytest.mark.parametrize("shuffle_seed", range(5))
def test_in_order_topics_interleaved_pair_exactly(episode, shuffle_seed):
    """Each topic in order, either up to 6 messages ahead: in_order changes nothing."""
    scans = [scan for *_, scan in episode]
    commands = [make_command(stamp, action) for stamp, _, action, _ in episode]
    pairer = ObservationPairer(stamped=True, in_order=True)
    out = []
    for msg in interleave(scans, commands, random.Random(shuffle_seed)):
        out += feed(pairer, msg)
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (s, x, y) for s, x, y, _ in episode]
    assert pairer.stats.unpaired_scans == pairer.stats.unpaired_commands == 0


def test_one_topic_delayed_2_s_loses_nothing(episode):
    """Every command arrives 2 s after its scan (100 scans in between at 50 Hz): with
    pair_timeout 3 s every step is paired, in stamp order, and nothing is counted lost."""
    clock = FakeClock()
    pairer = ObservationPairer(stamped=True, pair_timeout=3.0, clock=clock)
    steps = [episode[i % len(episode)] for i in range(300)]
    events = []                                   # (arrival s, message); 300 steps at 50 Hz
    for k, (_, _, action, scan) in enumerate(steps):
        stamp = BASE_NS + k * 20_000_000
        events.append((k * 0.02, make_scan(stamp, scan.ranges)))
        events.append((k * 0.02 + 2.0, make_command(stamp, action)))
    out = []
    for arrival, msg in sorted(events, key=lambda e: e[0]):
        clock.now = 1000.0 + arrival
        out += feed(pairer, msg)
    assert [(o.stamp_ns, o.percept, o.action) for o in out] == [
        (BASE_NS + k * 20_000_000, x, y) for k, (_, x, y, _) in enumerate(steps)]
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_scans, stats.unpaired_commands, stats.late,
            stats.duplicate_scans, stats.duplicate_commands) == (300, 0, 0, 0, 0, 0)


@pytest.mark.parametrize("lost", ["scan", "command"])
def test_a_lost_message_delays_output_by_at_most_the_timeout(episode, lost):
    """Step 10's scan (or command) is lost at 100 Hz: every later step is still released, in
    order, at most pair_timeout (plus one period of the timer that calls ``expire`` once the
    stream has stopped) after it arrived; step 10's partner is counted unpaired."""
    clock = FakeClock()
    timeout = 0.5
    pairer = ObservationPairer(stamped=True, pair_timeout=timeout, clock=clock)
    arrived, released = {}, {}
    for k, (stamp, _, action, scan) in enumerate(episode):
        for msg in (scan, make_command(stamp, action)):
            clock.now = 1000.0 + k * 0.01
            if k == 10 and isinstance(msg, LaserScan) == (lost == "scan"):
                continue
            arrived[stamp] = clock.now
            for obs in feed(pairer, msg):
                released[obs.stamp_ns] = clock.now
    period = 0.05
    while pairer.pending:                          # then the stream stops: the timer's job
        clock.now += period
        for obs in pairer.expire():
            released[obs.stamp_ns] = clock.now
    stamps = [s for s, *_ in episode]
    assert list(released) == stamps[:10] + stamps[11:]
    delays = [released[s] - arrived[s] for s in released]
    assert max(delays) <= timeout + period and max(delays) > timeout / 2
    assert sum(d > 1e-9 for d in delays) == 49            # only the steps behind the loss
    unpaired = (pairer.stats.unpaired_commands if lost == "scan"
                else pairer.stats.unpaired_scans)
    assert unpaired == 1 and pairer.stats.paired == 59


def test_the_pending_bound_holds_under_a_flood():
    """100,000 commands whose scans never come, then a scan whose command never comes and
    100,000 complete pairs behind it, all within the timeout: at most max_pending entries are
    held, the excess is counted unpaired, and the complete pairs all come out in order."""
    clock = FakeClock()
    pairer = ObservationPairer(stamped=True, pair_timeout=60.0, max_pending=1000, clock=clock)
    peak = 0
    for k in range(100_000):
        assert pairer.add_command(k % 4, BASE_NS + 2 * k + 1) == []
        peak = max(peak, pairer.pending)
    assert peak == 1000 and pairer.stats.unpaired_commands == 99_000
    start = BASE_NS + 10**9
    out = pairer.add_scan(3, start)
    for k in range(1, 100_001):
        out += pairer.add_scan(k % 16, start + k)
        out += pairer.add_command(k % 4, start + k)
        peak = max(peak, pairer.pending)
    out += pairer.flush()
    assert peak == 1000
    assert [o.stamp_ns for o in out] == [start + k for k in range(1, 100_001)]
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_scans, stats.unpaired_commands) == (
        100_000, 1, 100_000)
    assert len(pairer._waiting) <= 2000 and len(pairer._arrivals) <= 2000


def test_a_partner_after_the_timeout_is_late_not_paired(episode):
    clock = FakeClock()
    pairer = ObservationPairer(stamped=True, pair_timeout=1.0, clock=clock)
    (s0, _, a0, scan0), (s1, x1, a1, scan1) = episode[:2]
    feed(pairer, scan0)
    feed(pairer, scan0)                                   # a re-sent scan: duplicate
    clock.now += 1.5
    assert pairer.expire() == []
    assert feed(pairer, scan0) == []                      # re-sent after giving up: dup
    assert feed(pairer, make_command(s0, a0)) == []       # its command, too late
    feed(pairer, scan1)
    (obs,) = feed(pairer, make_command(s1, a1))
    assert (obs.stamp_ns, obs.percept, obs.action) == (s1, x1, a1)
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_scans, stats.unpaired_commands, stats.late,
            stats.duplicate_scans) == (1, 1, 0, 1, 2)


def test_a_command_whose_scan_never_comes_is_unpaired_at_flush(episode):
    pairer = ObservationPairer(stamped=True)
    feed(pairer, make_command(episode[0][0], episode[0][2]))
    assert pairer.flush() == []
    assert pairer.stats.unpaired_commands == 1 and pairer.stats.paired == 0


def test_unstamped_twist_pairs_with_latest_scan(episode):
    pairer = ObservationPairer(stamped=False)
    (s0, x0, _, scan0), (s1, x1, a1, scan1), (s2, x2, a2, scan2) = episode[:3]
    assert feed(pairer, make_command(None, a1)) == []     # no scan yet
    feed(pairer, scan0)
    feed(pairer, scan1)                                   # scan0 never answered
    (obs,) = feed(pairer, make_command(None, a1))
    assert (obs.stamp_ns, obs.percept, obs.action) == (s1, x1, a1)
    assert feed(pairer, make_command(None, a2)) == []     # a second command for scan1
    feed(pairer, scan2)
    (obs,) = feed(pairer, make_command(None, a2))
    assert (obs.percept, obs.action) == (x2, a2)
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_commands, stats.unpaired_scans,
            stats.duplicate_commands) == (2, 1, 1, 1)


def test_unstamped_ignores_header_stamps_of_stamped_messages(episode):
    """In plain-Twist mode the command's order of arrival is what counts."""
    pairer = ObservationPairer(stamped=False)
    stamp, percept, action, scan = episode[5]
    feed(pairer, make_scan(0, scan.ranges))               # a robot that never stamps scans
    (obs,) = pairer.add_command(action, None)
    assert (obs.percept, obs.action) == (percept, action)


# ------------------------------------------------------------- plain Twist, publication order
def test_unstamped_command_that_overtook_its_scan_waits_for_it():
    """Twist mode on two topics: a busy receiver may take a command before the scan it
    answers. With the publication order known, it waits for that scan instead of being
    counted a duplicate (and the scan unpaired)."""
    now = [0.0]
    pairer = ObservationPairer(stamped=False, pair_timeout=1.0, clock=lambda: now[0])
    out = pairer.add_scan(1, 10, order_ns=10) + pairer.add_command(0, order_ns=11)
    out += pairer.add_command(2, order_ns=21)        # overtook scan 20
    out += pairer.add_scan(3, 20, order_ns=20)
    out += pairer.add_scan(5, 30, order_ns=30) + pairer.add_command(1, order_ns=31)
    assert [(o.percept, o.action) for o in out] == [(1, 0), (3, 2), (5, 1)]
    stats = pairer.stats
    assert (stats.paired, stats.unpaired_scans, stats.duplicate_commands) == (3, 0, 0)


def test_unstamped_command_with_no_scan_of_its_own_is_a_duplicate():
    now = [0.0]
    pairer = ObservationPairer(stamped=False, pair_timeout=1.0, clock=lambda: now[0])
    out = pairer.add_scan(1, 10, order_ns=10) + pairer.add_command(0, order_ns=11)
    out += pairer.add_command(2, order_ns=12)        # a second answer to scan 10
    assert pairer.pending == 1
    out += pairer.add_scan(3, 20, order_ns=20)       # published after it: not its scan
    assert pairer.stats.duplicate_commands == 1 and pairer.pending == 0
    out += pairer.add_command(1, order_ns=15)        # stale: answered scan 10
    out += pairer.add_command(2, order_ns=22)
    assert [(o.percept, o.action) for o in out] == [(1, 0), (3, 2)]
    assert pairer.stats.duplicate_commands == 2
    out = pairer.add_command(0, order_ns=40)         # its scan never comes
    now[0] = 1.5
    assert pairer.expire() == [] and pairer.stats.duplicate_commands == 3
    assert pairer.pending == 0


# ------------------------------------------- whole-bag pairing: numpy path = event by event
def _whole_bag_pairer(**stats) -> ObservationPairer:
    from lfo_recognizer.observations import PairingStats

    return ObservationPairer(stamped=True, pair_timeout=None, max_pending=None,
                             stats=PairingStats(**stats))


def _both_ways(monkeypatch, scans, commands, pairer_of=_whole_bag_pairer):
    """(observations, stats, final released stamp) of pair_by_stamp, checked to take the
    numpy path, and of feeding each event; asserted equal."""
    from lfo_recognizer import observations as obs

    slow = pairer_of()
    expected = obs._pair_by_feeding(list(scans), list(commands), slow)
    fast = pairer_of()
    with monkeypatch.context() as m:
        m.setattr(obs, "_pair_by_feeding", lambda *a: pytest.fail("fed event by event"))
        got = obs.pair_by_stamp(iter(scans), iter(commands), fast)
    assert got == expected
    assert fast.stats == slow.stats
    assert fast._released_up_to == slow._released_up_to and fast.pending == 0
    return got, fast.stats


def test_whole_bag_pairing_of_clean_streams(monkeypatch, episode):
    scans = [(t, x) for t, x, _, _ in episode]
    commands = [(t, y) for t, _, y, _ in episode]
    got, stats = _both_ways(monkeypatch, scans[::-1], commands)      # any input order
    assert [(o.stamp_ns, o.percept, o.action) for o in got] == [s[:3] for s in episode]
    assert stats.paired == 60 and stats.as_dict() == {**stats.as_dict(), "late": 0,
                                                      "duplicate_scans": 0}


@pytest.mark.parametrize("case", ["empty", "scans only", "commands only", "one pair"])
def test_whole_bag_pairing_edge_cases(monkeypatch, case):
    scans = {"empty": [], "scans only": [(5, 1), (3, 2)], "commands only": [],
             "one pair": [(7, 3)]}[case]
    commands = {"empty": [], "scans only": [], "commands only": [(4, 0), (4, 0), (9, 1)],
                "one pair": [(7, 2), (7, 1)]}[case]
    got, stats = _both_ways(monkeypatch, scans, commands)
    assert len(got) == stats.paired == (case == "one pair")
    if case == "one pair":         # the smaller action pairs; the other command is late
        assert (got[0].action, stats.late, stats.duplicate_commands) == (1, 1, 0)
    if case == "commands only":
        assert (stats.unpaired_commands, stats.duplicate_commands) == (2, 1)


def test_whole_bag_duplicates_before_and_after_an_unpaired_stamp(monkeypatch):
    """A second command of a paired stamp is late while nothing waits before it (its pair was
    released), a duplicate after an unpaired stamp (its pair is held back until the flush)."""
    scans = [(1, 0), (1, 5), (2, 1), (4, 2), (4, 2)]            # stamp 3: command only
    commands = [(1, 3), (1, 3), (2, 0), (3, 1), (3, 2), (4, 1), (4, 0), (6, 2)]
    got, stats = _both_ways(monkeypatch, scans, commands)
    assert [(o.stamp_ns, o.percept, o.action) for o in got] == [(1, 0, 3), (2, 1, 0),
                                                                (4, 2, 0)]
    assert stats.as_dict() == {"paired": 3, "unpaired_scans": 0, "unpaired_commands": 2,
                               "duplicate_scans": 2, "duplicate_commands": 2, "late": 1,
                               "invalid": 0}


def test_whole_bag_pairing_keeps_counts_already_made(monkeypatch):
    _, stats = _both_ways(monkeypatch, [(1, 0)], [(2, 0)],
                          pairer_of=lambda: _whole_bag_pairer(invalid=4, paired=1))
    assert (stats.invalid, stats.paired, stats.unpaired_scans) == (4, 1, 1)


@pytest.mark.parametrize("seed", range(300))
def test_whole_bag_pairing_equals_feeding_on_random_streams(monkeypatch, seed):
    """Lost, repeated and re-stamped messages of both topics, any order: the same
    observations and statistics as feeding each event."""
    rng = random.Random(seed)
    n = rng.randrange(0, 30)
    span = rng.choice([n + 1, 2 * n + 2, 10 * n + 10])        # how often stamps collide
    scans = [(BASE_NS + rng.randrange(span), rng.randrange(16)) for _ in range(n)]
    commands = [(BASE_NS + rng.randrange(span), rng.randrange(4))
                for _ in range(rng.randrange(0, 30))]
    commands += [(t, rng.randrange(4)) for t, _ in rng.sample(scans, len(scans) // 2)]
    scans += rng.sample(scans, rng.randrange(0, 1 + len(scans) // 4))   # exact repeats
    rng.shuffle(scans)
    rng.shuffle(commands)
    _both_ways(monkeypatch, scans, commands)


def test_other_pairers_and_huge_stamps_are_fed_event_by_event(monkeypatch):
    from lfo_recognizer import observations as obs

    for pairer in (ObservationPairer(pair_timeout=1.0, max_pending=None),
                   ObservationPairer(pair_timeout=None, max_pending=10),
                   ObservationPairer(pair_timeout=None, max_pending=None, in_order=True)):
        assert not obs._whole_stream_pairer(pairer)
    used = _whole_bag_pairer()
    used.add_scan(0, 1)
    assert not obs._whole_stream_pairer(used)
    huge = 2 ** 64
    a, b = _whole_bag_pairer(), _whole_bag_pairer()
    assert obs.pair_by_stamp([(huge, 1)], [(huge, 2)], a) == \
        obs._pair_by_feeding([(huge, 1)], [(huge, 2)], b) == [obs.Observation(huge, 1, 2)]
    assert a.stats == b.stats

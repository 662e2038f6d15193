"""The world's tick coordinator (world/coordinator.py, its records in world/tick_events.py),
without Zenoh: each rule by example, then property tests over event orders (hypothesis.stateful)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from dsa.world import coordinator as co
from dsa.world import tick_events

BatchArrived = co.BatchArrived
CommandArrived = co.CommandArrived
DeclareFrozen = co.DeclareFrozen
Finish = co.Finish
HostJoined = co.HostJoined
HostLeft = co.HostLeft
Joined = co.Joined
Left = co.Left
MarkDead = co.MarkDead
Recovered = co.Recovered
Refuse = co.Refuse
Resend = co.Resend
Revive = co.Revive
SendFrame = co.SendFrame
Signal = co.Signal
Start = co.Start
Started = co.Started
Step = co.Step
Stepped = co.Stepped
Timer = co.Timer
TickCoordinator = co.TickCoordinator

A, B = b"agent-A", b"agent-B"
"""Two agent incarnations (seal senders)."""


def kinds(decisions: list) -> list[type]:
    return [type(d) for d in decisions]


def of(decisions: list, cls: type) -> list:
    return [d for d in decisions if isinstance(d, cls)]


def running(n: int = 3, ticks: int = 10, clock: str = "lockstep", **kw) -> TickCoordinator:
    """A coordinator whose n robots all joined (incarnation A each) and whose tick 0 is open at t=0."""
    kw.setdefault("physics_hz", 10.0)
    c = TickCoordinator(n, ticks, clock, **kw)
    out: list = []
    for r in range(n):
        out += c.handle(Joined(r, 0.0))
    assert of(out, Start) == [Start(tuple(range(n)), ())]
    out = c.handle(Started(0.0))
    assert out == [SendFrame(0, tuple(range(n)), {})]
    return c


def cmd(r: int, k: int, t: float, inc: bytes | None = A, tag: str = "") -> CommandArrived:
    return CommandArrived(r, k, inc, t, f"c{r}@{k}{tag}")


# --- the module itself --------------------------------------------------------------------


@pytest.mark.parametrize("module", [co, tick_events])
def test_module_is_pure_stdlib(module):
    """No I/O, threads, clocks or transport: only the standard library's pure parts (and, for the
    machine, its own records module)."""
    tree = ast.parse(Path(module.__file__).read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods |= {f"{node.module}.{a.name}" if node.module == "dsa.world" else node.module for a in node.names}
    ours = {"dsa.world.tick_events"} if module is co else set()
    assert mods <= {"__future__", "collections.abc", "dataclasses", "typing"} | ours, mods


def test_the_records_are_re_exported():
    """world/tick_events.py holds the records; every one is importable from the coordinator."""
    public = {n for n, v in vars(tick_events).items() if not n.startswith("_") and getattr(v, "__module__", "") ==
              tick_events.__name__} | {"CLOCKS", "EVENTS", "EVENT_KINDS", "FINISHED", "JOINING", "REFUSED_MAX",
                                       "RESEND_AFTER_S", "RUNNING", "STARTING", "Event", "Decision"}
    assert public == set(tick_events.__all__)
    assert all(getattr(co, n) is getattr(tick_events, n) for n in tick_events.__all__)
    assert co.ranges([5, 0, 1, 2, 9, 8]) == "0-2,5,8-9" and co.ranges([]) == ""


def test_constructor_checks_its_arguments():
    for bad in ({"clock": "wall"}, {"physics_hz": 0}, {"cmd_timeout": 0}, {"join_timeout": -1}, {"resend_after": 0}):
        with pytest.raises(ValueError):
            TickCoordinator(2, 5, **bad)
    for n, ticks in ((-1, 5), (2, -1), (2.0, 5), (True, 5)):
        with pytest.raises(ValueError):
            TickCoordinator(n, ticks)
    c = TickCoordinator(2, 5)
    with pytest.raises(TypeError):
        c.handle(("joined", 0))
    assert c.now == 0.0 and c.joined == set()


# --- join ---------------------------------------------------------------------------------


def test_join_waits_for_every_robot_then_starts():
    c = TickCoordinator(3, 5, join_timeout=10.0, t0=100.0)
    assert c.next_deadline() == 110.0
    assert c.handle(Joined(0, 100.5)) == []
    assert c.handle(Joined(2, 101.0)) == []
    assert c.handle(Timer(105.0)) == []
    assert c.handle(Joined(1, 106.0)) == [Start((0, 1, 2), ())]
    assert c.state == co.STARTING and c.next_deadline() is None
    assert c.handle(Timer(200.0)) == []  # the shell's on_start may take its time
    assert c.handle(Started(200.0)) == [SendFrame(0, (0, 1, 2), {})]
    assert c.state == co.RUNNING and c.wall_start == 200.0


def test_join_timeout_starts_without_the_absent_who_may_join_late():
    c = TickCoordinator(3, 5, join_timeout=3.0)
    c.handle(Joined(0, 0.1))
    c.handle(Joined(1, 0.2))
    assert c.handle(Timer(2.99)) == []
    assert c.handle(Timer(3.0)) == [Start((0, 1), (2,))]
    assert c.absent_at_start == (2,)
    assert c.handle(Started(3.5)) == [SendFrame(0, (0, 1), {})]
    # robot 2 joins during tick 0: not waited for now, driven from tick 1
    assert c.handle(Joined(2, 4.0)) == []
    assert c.waiting == {0, 1}
    c.handle(cmd(0, 0, 4.1))
    out = c.handle(cmd(1, 0, 4.2))
    assert out == [Step(0, {0: ("c0@0",), 1: ("c1@0",)}), SendFrame(1, (0, 1, 2), {})]
    assert c.waiting == {0, 1, 2}
    f = c.faults_report()
    assert f["absent_at_start"] == [2] and f["late_joined"] == [{"id": 2, "tick": 0, "t_s": 0.0}]
    assert f["never_joined"] == []


def test_events_queued_before_the_join_deadline_are_applied_before_it():
    """Tokens that arrived before the deadline (stamped so) count as joined at start, even when
    the shell hands them over later; one stamped after it is a late join."""
    c = TickCoordinator(3, 5, join_timeout=0.0, t0=10.0)
    assert c.handle(Joined(0, 9.0)) == []  # already there when run() started
    assert c.handle(Joined(1, 10.0)) == []
    assert c.handle(Joined(2, 10.5)) == [Start((0, 1), (2,))]
    assert c.faults_report()["late_joined"] == [{"id": 2, "tick": 0, "t_s": 0.0}]


def test_leaving_before_tick_0_is_not_death():
    c = TickCoordinator(2, 5, join_timeout=1.0)
    c.handle(Joined(0, 0.1))
    assert c.handle(Left(0, 0.2)) == []
    assert c.faults_report()["left_before_start"] == [{"id": 0}]
    assert c.handle(Timer(1.0)) == [Start((), (0, 1))]
    assert c.dead == set()


def test_no_robots_and_no_ticks():
    c = TickCoordinator(0, 0)
    assert c.next_deadline() == 0.0
    assert c.handle(Timer(0.0)) == [Start((), ())]
    assert c.handle(Started(0.0)) == [Finish("run ended")]
    assert c.state == co.FINISHED and c.next_deadline() is None


def test_unknown_robot_tokens_are_counted():
    c = TickCoordinator(2, 5)
    assert c.handle(Joined(7, 0.0)) == [] and c.handle(Left(-1, 0.0)) == []
    assert c.counters.unknown_tokens == 2 and c.joined == set()


# --- lockstep -----------------------------------------------------------------------------


def test_lockstep_waits_for_every_live_robot():
    c = running(3)
    assert c.handle(cmd(0, 0, 0.1)) == []
    assert c.handle(cmd(2, 0, 0.2)) == []
    assert c.waiting == {1}
    assert c.next_deadline() == 2.0  # the resend, before the 5 s timeout
    out = c.handle(cmd(1, 0, 0.3))
    assert out == [Step(0, {0: ("c0@0",), 1: ("c1@0",), 2: ("c2@0",)}), SendFrame(1, (0, 1, 2), {})]
    assert out[0].newest() == {0: "c0@0", 1: "c1@0", 2: "c2@0"}
    assert c.tick == 1 and c.collecting == 1


def test_lockstep_duplicate_stale_future_and_unexpected_commands():
    c = running(2)
    c.handle(cmd(0, 0, 0.1))
    assert c.handle(cmd(0, 0, 0.2, tag="again")) == []
    c.handle(cmd(1, 0, 0.3))  # tick 0 stepped, tick 1 open
    assert c.handle(cmd(0, 0, 0.4)) == []  # for a closed tick
    assert c.handle(cmd(0, 5, 0.5)) == []  # for a tick not sent yet
    assert c.handle(cmd(3, 1, 0.5)) == []  # no such robot
    k = c.counters
    assert (k.duplicate_commands, k.stale_commands, k.garbage_commands) == (1, 1, 2)
    c.handle(Left(1, 0.6))
    assert c.handle(cmd(1, 1, 0.7, inc=B)) == []  # dead: unexpected (binding was released)
    assert c.counters.unexpected_commands == 1


def test_commands_before_tick_0_are_garbage_or_unexpected():
    c = TickCoordinator(2, 5, join_timeout=5.0)
    c.handle(Joined(0, 0.0))
    c.handle(cmd(0, 0, 0.1))
    c.handle(cmd(1, 0, 0.1))
    k = c.counters
    assert (k.garbage_commands, k.unexpected_commands) == (1, 1)


def test_resend_after_2_s_to_the_robots_still_waited_for():
    c = running(3)
    c.handle(cmd(0, 0, 0.5))
    assert c.handle(Timer(1.99)) == []
    assert c.handle(Timer(2.0)) == [Resend(0, (1, 2), (), (1, 2))]
    assert c.next_deadline() == 4.0
    c.handle(cmd(1, 0, 3.0))
    assert c.handle(Timer(4.0)) == [Resend(0, (2,), (), (2,))]
    assert c.next_deadline() == 5.0  # then the timeout comes first
    assert c.counters.resent_frames == 3


def test_resend_goes_to_the_batching_host_once():
    c = TickCoordinator(4, 5, physics_hz=10.0)
    c.handle(HostJoined(0, frozenset({0, 1}), 0.0))
    for r in range(4):
        c.handle(Joined(r, 0.0))
    assert c.handle(Started(0.0)) == [SendFrame(0, (0, 1, 2, 3), {0: (0, 1)})]
    assert c.handle(Timer(2.0)) == [Resend(0, (2, 3), (0,), (0, 1, 2, 3))]
    assert c.counters.resent_frames == 3
    out = c.handle(BatchArrived(0, ((0, 0, "h0"), (1, 0, "h1"), (3, 0, "not mine")), A, 2.1))
    assert out == [] and c.waiting == {2, 3} and c.counters.garbage_commands == 1
    assert c.handle(Timer(4.1)) == [Resend(0, (2, 3), (), (2, 3))]


def _batches_run(c: TickCoordinator) -> tuple[list, co.StepCounters, frozenset[int]]:
    """Batches the fast path takes and batches it must leave (one robot already answered, a
    future tick and a duplicate, a robot that left): the decisions, counters and waiting."""
    c.handle(HostJoined(0, frozenset({0, 1, 2}), 0.0))
    for r in range(5):
        c.handle(Joined(r, 0.0))
    out = c.handle(Started(0.0))
    out += c.handle(BatchArrived(0, ((0, 0, "a"), (1, 0, "b"), (2, 0, "c")), A, 0.1))
    out += c.handle(cmd(3, 0, 0.1)) + c.handle(cmd(4, 0, 0.1))
    out += c.handle(cmd(2, 1, 0.2))
    out += c.handle(BatchArrived(0, ((0, 1, "d"), (1, 1, "e"), (2, 1, "f")), A, 0.3))
    out += c.handle(BatchArrived(0, ((0, 2, "g"), (1, 1, "h")), A, 0.4))
    out += c.handle(Left(4, 0.5)) + c.handle(cmd(3, 1, 0.5))
    out += c.handle(BatchArrived(0, ((0, 2, "i"), (1, 2, "j"), (2, 2, "k")), A, 0.6))
    out += c.handle(BatchArrived(0, ((0, 2, "l"), (1, 2, "m"), (2, 2, "n")), A, 0.7))
    return out, c.counters, c.waiting


def test_a_whole_batch_is_filed_as_its_commands_one_by_one(monkeypatch):
    """The fast path for a host's batch (every robot waited for, the open tick) gives the
    decisions and counters of filing its commands one by one, and leaves what it cannot take."""
    taken = []
    whole = TickCoordinator._file_whole
    monkeypatch.setattr(TickCoordinator, "_file_whole",
                        lambda self, commands, members: taken.append(ok := whole(self, commands, members)) or ok)
    fast = _batches_run(TickCoordinator(5, 4, physics_hz=10.0))
    monkeypatch.setattr(TickCoordinator, "_file_whole", lambda self, commands, members: False)
    assert fast == _batches_run(TickCoordinator(5, 4, physics_hz=10.0))
    assert taken == [True, False, False, True, False]
    out, counters, waiting = fast
    assert of(out, Step)[0] == Step(0, {0: ("a",), 1: ("b",), 2: ("c",), 3: ("c3@0",), 4: ("c4@0",)})
    assert of(out, Step)[1] == Step(1, {0: ("d",), 1: ("e",), 2: ("c2@1",), 3: ("c3@1",)})
    assert (counters.duplicate_commands, counters.garbage_commands, counters.accepted_commands) == (5, 1, 12)
    assert waiting == {3}


def test_frozen_after_cmd_timeout_then_recovered_when_it_answers_the_current_tick():
    c = running(2, cmd_timeout=5.0)
    c.handle(cmd(0, 0, 0.1))
    c.handle(Timer(2.0))
    c.handle(Timer(4.0))
    out = c.handle(Timer(5.0))
    assert out == [DeclareFrozen(1, 0), Step(0, {0: ("c0@0",)}), SendFrame(1, (0, 1), {})]
    assert c.unresponsive == {1} and c.waiting == {0}
    assert c.counters.timeouts == 1
    # the world goes on without it: tick 1 steps on robot 0 alone
    assert c.handle(cmd(0, 1, 5.1)) == [Step(1, {0: ("c0@1",)}), SendFrame(2, (0, 1), {})]
    # it answers the open tick again: recovered, its command applies, waited for from now on
    assert c.handle(cmd(1, 2, 6.0)) == [Recovered(1, 2)]
    assert c.handle(cmd(0, 2, 6.1)) == [Step(2, {0: ("c0@2",), 1: ("c1@2",)}), SendFrame(3, (0, 1), {})]
    assert c.waiting == {0, 1}
    f = c.faults_report()
    assert f["frozen"] == [{"id": 1, "timeouts": 1, "ticks": [0]}]
    assert f["recovered"] == [{"id": 1, "tick": 2, "t_s": 2 * (1 / 10.0), "wall_s": 6.0}]


def test_frozen_robot_one_tick_behind_recovers_two_behind_does_not():
    c = running(2, cmd_timeout=1.0)
    c.handle(cmd(0, 0, 0.1))
    c.handle(Timer(1.0))  # robot 1 frozen at 0, tick 1 open
    c.handle(cmd(0, 1, 1.1))  # tick 2 open
    c.handle(cmd(0, 2, 1.2))  # tick 3 open
    assert c.handle(cmd(1, 1, 1.3)) == []  # two behind: stale, still frozen
    assert c.unresponsive == {1}
    assert c.handle(cmd(1, 2, 1.4)) == [Recovered(1, 3)]  # one behind: caught up
    assert c.unresponsive == set() and c.waiting == {0}  # waited for from the next tick
    assert c.counters.stale_commands == 2


def test_a_tick_nobody_is_waited_for_steps_on_the_next_call():
    c = running(1, ticks=3, cmd_timeout=1.0)
    out = c.handle(Timer(1.0))
    assert out == [DeclareFrozen(0, 0), Step(0, {}), SendFrame(1, (0,), {})]
    assert c.waiting == set() and c.next_deadline() == 1.0
    assert c.handle(Timer(1.0)) == [Step(1, {}), SendFrame(2, (0,), {})]
    assert c.handle(Joined(0, 1.0)) == [Step(2, {}), Finish("run ended")]


def test_dead_robot_does_not_block_the_tick():
    c = running(3)
    c.handle(cmd(0, 0, 0.1))
    c.handle(cmd(1, 0, 0.2))
    out = c.handle(Left(2, 0.3))
    assert out == [MarkDead(2, 0), Step(0, {0: ("c0@0",), 1: ("c1@0",)}), SendFrame(1, (0, 1), {})]
    assert c.dead == {2} and c.live == {0, 1}
    assert c.faults_report()["dead"] == [{"id": 2, "tick": 0, "t_s": 0.0, "wall_s": 0.3}]


def test_a_command_of_a_robot_that_dies_during_its_tick_stays_in_the_step():
    """As the server: the world ignores a dead robot's command."""
    c = running(2)
    c.handle(cmd(1, 0, 0.1))
    assert c.handle(Left(1, 0.2)) == [MarkDead(1, 0)]
    assert c.handle(cmd(0, 0, 0.3))[0] == Step(0, {0: ("c0@0",), 1: ("c1@0",)})


def test_dead_robot_rejoins_bound_anew():
    c = running(2)
    c.handle(cmd(1, 0, 0.1))
    c.handle(Left(1, 0.2))
    c.handle(cmd(0, 0, 0.3))  # tick 1 open without robot 1
    assert c.handle(Joined(1, 0.4)) == [Revive(1, 1)]
    assert c.waiting == {0}  # driven from the next tick
    assert c.handle(cmd(0, 1, 0.5)) == [Step(1, {0: ("c0@1",)}), SendFrame(2, (0, 1), {})]
    assert c.owner(1) is None
    assert c.handle(cmd(1, 2, 0.6, inc=B)) == []  # the restarted agent is a new incarnation
    assert c.owner(1) == B
    assert c.faults_report()["rejoined"] == [{"id": 1, "tick": 1, "t_s": 0.1}]


def test_impostor_is_refused_once_and_its_commands_dropped():
    c = running(2)
    c.handle(cmd(0, 0, 0.1, inc=A))
    assert c.handle(cmd(0, 0, 0.2, inc=B)) == [Refuse(0, B)]
    assert c.handle(cmd(0, 0, 0.3, inc=B)) == []  # told once
    assert c.counters.impostor_commands == 2 and c.counters.duplicate_commands == 0
    assert c.owner(0) == A
    # the first to command a robot is bound, even before it joined
    c2 = TickCoordinator(2, 5)
    c2.handle(cmd(1, 0, 0.0, inc=B))
    assert c2.owner(1) == B and c2.counters.unexpected_commands == 1
    c2.handle(Left(1, 0.1))  # its token went: released
    assert c2.owner(1) is None


def test_unsealed_runs_bind_nobody():
    c = running(1)
    assert c.handle(cmd(0, 0, 0.1, inc=None))[0] == Step(0, {0: ("c0@0",)})
    assert c.owner(0) is None and c.counters.impostor_commands == 0


def test_host_impostor_unknown_host_and_host_conflict():
    c = TickCoordinator(4, 5)
    c.handle(HostJoined(0, frozenset({0, 1}), 0.0))
    c.handle(HostJoined(1, frozenset({1, 2}), 0.0))  # claims robot 1, carried by host 0
    assert c.counters.unknown_tokens == 1 and c.hosts == {0: frozenset({0, 1})}
    for r in range(4):
        c.handle(Joined(r, 0.0))
    c.handle(Started(0.0))
    assert c.handle(BatchArrived(3, ((3, 0, "x"),), A, 0.1)) == []
    assert c.counters.garbage_commands == 1
    c.handle(BatchArrived(0, ((0, 0, "h0"),), A, 0.1, agent_garbage=4))
    assert c.handle(BatchArrived(0, ((1, 0, "evil"),), B, 0.2)) == [Refuse(0, B, True)]
    assert c.counters.impostor_commands == 1 and c.waiting == {1, 2, 3}
    assert c.host_garbage == {0: 4}
    c.handle(HostLeft(0, frozenset({0, 1}), 0.3))
    assert c.hosts == {} and c.owner(0, host=True) is None


# --- realtime -----------------------------------------------------------------------------


def test_realtime_steps_one_tick_per_period_whatever_arrived():
    c = running(2, clock="realtime", physics_hz=10.0)
    assert c.next_deadline() == pytest.approx(0.1)
    c.handle(cmd(0, 0, 0.05))
    assert c.handle(Timer(0.099)) == []
    out = c.handle(Timer(0.1))
    assert out == [Step(0, {0: ("c0@0",)}), SendFrame(1, (0, 1), {})]
    k = c.counters
    assert (k.missed_commands, k.robot_ticks_due, k.late_commands) == (1, 4, 0)
    assert c.next_deadline() == pytest.approx(0.2)


def test_realtime_late_command_applies_at_the_next_tick():
    c = running(1, clock="realtime", physics_hz=10.0)
    c.handle(Timer(0.1))  # tick 0 without it
    out = c.handle(cmd(0, 0, 0.15))  # tick 0's command, late
    assert out == []
    out = c.handle(Timer(0.2))
    assert out[0] == Step(1, {0: ("c0@0",)})
    k = c.counters
    assert (k.late_commands, k.late_ticks_sum, k.late_ticks_max, k.missed_commands) == (1, 1, 1, 1)


def test_realtime_command_after_its_deadline_has_missed_it():
    c = running(1, clock="realtime", physics_hz=10.0)
    out = c.handle(cmd(0, 0, 0.1000001))
    assert out == [Step(0, {}), SendFrame(1, (0,), {})]  # the deadline fired first
    assert c.pending_commands() == 1
    assert c.handle(Timer(0.2))[0] == Step(1, {0: ("c0@0",)})


def test_realtime_several_commands_go_to_one_step_in_arrival_order_stale_ones_do_not():
    c = running(1, clock="realtime", physics_hz=10.0)
    c.handle(Timer(0.1))
    c.handle(Timer(0.2))  # ticks 0 and 1 missed; tick 2 open
    c.handle(cmd(0, 1, 0.21))
    c.handle(cmd(0, 0, 0.22))
    c.handle(cmd(0, 2, 0.23))
    step = c.handle(Timer(0.31))[0]
    assert step == Step(2, {0: ("c0@1", "c0@0", "c0@2")})
    assert step.newest() == {0: "c0@2"}
    c.handle(cmd(0, 2, 0.32))  # already applied: stale
    assert c.counters.stale_commands == 1 and c.counters.late_commands == 0


def test_realtime_catch_up_is_one_step_per_call():
    c = running(1, ticks=5, clock="realtime", physics_hz=10.0)
    out = c.handle(Timer(1.0))  # the shell was away for 10 periods
    assert kinds(out) == [Step, SendFrame]
    assert c.next_deadline() <= 1.0
    assert kinds(c.handle(Timer(1.0))) == [Step, SendFrame]


def test_realtime_dead_robot_drops_its_pending_commands_and_is_not_missed():
    c = running(2, clock="realtime", physics_hz=10.0)
    c.handle(cmd(1, 0, 0.01))
    assert c.handle(Left(1, 0.02)) == [MarkDead(1, 0)]
    assert c.counters.orphaned_commands == 1
    assert c.handle(Timer(0.1))[0] == Step(0, {})
    assert c.counters.missed_commands == 1  # robot 0 only


def test_realtime_overrun_counted_from_stepped():
    c = running(1, clock="realtime", physics_hz=10.0)
    c.handle(Timer(0.1))
    c.handle(Stepped(0, 0.15))  # the step took 50 ms: within the period
    assert c.counters.overruns == 0
    c.handle(Timer(0.2))
    c.handle(Stepped(1, 0.35))  # ended after tick 2's deadline (0.3)
    c.handle(Stepped(1, 0.35))  # told twice: counted once
    assert c.counters.overruns == 1


def test_stepped_only_reports():
    c = running(1, clock="realtime", physics_hz=10.0)
    c.handle(Timer(0.1))
    assert c.handle(Stepped(0, 5.0)) == []  # long past tick 1's deadline: the next call steps it
    assert c.now == 0.1 and c.counters.overruns == 1
    assert c.handle(Timer(5.0))[0] == Step(1, {})
    lock = running(1)
    assert lock.handle(cmd(0, 0, 0.1))[0] == Step(0, {0: ("c0@0",)})
    assert lock.handle(Stepped(0, 0.2)) == [] and lock.counters.overruns == 0


def test_realtime_never_freezes_or_resends():
    c = running(1, clock="realtime", physics_hz=10.0, ticks=200)
    out: list = []
    t = 0.0
    while t < 12.0:
        t += 0.1
        out += c.handle(Timer(t))
    assert not of(out, DeclareFrozen) and not of(out, Resend)


# --- the end ------------------------------------------------------------------------------


def test_last_tick_finishes_and_nothing_follows():
    c = running(1, ticks=2)
    c.handle(cmd(0, 0, 0.1))
    assert c.handle(cmd(0, 1, 0.2)) == [Step(1, {0: ("c0@1",)}), Finish("run ended")]
    assert c.state == co.FINISHED and c.next_deadline() is None and c.tick == 2
    for ev in (cmd(0, 2, 0.3), Timer(100.0), Joined(0, 100.0), Signal("SIGINT", 100.0)):
        assert c.handle(ev) == []


def test_signal_finishes_at_once_in_every_phase():
    c = TickCoordinator(2, 5)
    assert c.handle(Signal("SIGTERM", 0.0)) == [Finish("world stopped", "SIGTERM")]
    c = running(2)
    c.handle(cmd(0, 0, 0.1))
    assert c.handle(Signal("SIGINT", 9.0)) == [Finish("world stopped", "SIGINT")]  # no timeout fired first
    assert c.counters.timeouts == 0 and c.pending_commands() == 1
    assert c.handle(Timer(20.0)) == []


def test_time_going_backwards_is_the_latest_time_seen():
    c = running(1, cmd_timeout=1.0)
    c.handle(Timer(0.5))
    assert c.handle(cmd(0, 0, 0.1))[0] == Step(0, {0: ("c0@0",)})
    assert c.now == 0.5
    assert c.next_deadline() == 1.5  # tick 1 opened at 0.5


# --- properties over event orders --------------------------------------------------------

HOSTS = {0: frozenset({0, 1}), 1: frozenset({1, 2}), 2: frozenset({2, 3})}
"""Batching hosts the machine may start: 1 conflicts with 0 and 2."""
HZ = 10.0
CMD_TIMEOUT = 3.0


class CoordinatorMachine(RuleBasedStateMachine):
    """Random interleavings of joins, leaves, hosts, commands (current, old, future ticks,
    duplicates, impostors, unknown robots), timers (at and between deadlines) and a signal,
    fed as a shell would (Started right after Start, Stepped right after each Step).
    Each call's decisions are checked against what the test itself saw; the counters and
    the command ledger after every call."""

    @initialize(clock=st.sampled_from(co.CLOCKS), n=st.integers(1, 4), ticks=st.integers(0, 12),
                join_timeout=st.sampled_from([0.0, 1.0, 3.0]), sealed=st.booleans(),
                pre=st.sets(st.integers(0, 3)), host=st.sampled_from([None, None, 0, 2]), go=st.booleans(),
                step_cost=st.sampled_from([0.0, 0.0, 0.05, 0.25]))
    def setup(self, clock, n, ticks, join_timeout, sealed, pre, host, go, step_cost):
        self.clock, self.n, self.ticks, self.sealed, self.step_cost = clock, n, ticks, sealed, step_cost
        self.c = TickCoordinator(n, ticks, clock, physics_hz=HZ, cmd_timeout=CMD_TIMEOUT, join_timeout=join_timeout)
        self.now = 0.0
        self.seq = 0
        self.present: set[int] = set()
        """Robots whose token the test has given and not taken back."""
        self.started = False
        self.frozen: set[int] = set()
        self.steps: list = []
        self.frames: dict[int, SendFrame] = {}
        self.opened_at: dict[int, float] = {}
        self.waited: dict[int, set[int]] = {}
        self.left_during: dict[int, set[int]] = {}
        self.applied: set = set()
        self.fed = 0
        """Command units fed and not ignored (a batch refused whole is one)."""
        self.finishes: list = []
        self.refused: set = set()
        self.n_frozen = self.n_resent = self.due = self.missed = self.late = self.late_sum = self.overruns = 0
        self.late_max = 0
        self.signalled = False
        self.present_before: set[int] = set()
        self.hosts_before: set[int] = set()
        # the test's own model of filing (rule 6), to predict each command's fate
        self.owner_model: dict[int, bytes] = {}
        self.host_owner_model: dict[int, bytes] = {}
        self.got_model: set[int] = set()
        """Lockstep: robots whose command for the open tick was accepted."""
        self.applied_model: dict[int, int] = {}
        """Realtime: the newest command tick applied, per robot."""
        # most runs start with some robots there (and a host), and often already running
        if host is not None:
            self.feed(HostJoined(host, HOSTS[host], 0.0))
        for r in sorted(pre):
            self.feed(Joined(r, 0.0))
        if go and self.c.state == co.JOINING:
            self.now = join_timeout
            self.feed(Timer(self.now))

    # --- feeding ----------------------------------------------------------------------

    def feed(self, ev, units: int = 0) -> list:
        """Hand ``ev`` over as the shell would, check the decisions. ``units``: the command
        units it carries (a batch refused whole is one)."""
        c = self.c
        if c.state == co.FINISHED:
            counters = c.counters
            assert c.handle(ev) == [], "decisions after Finish"
            if not isinstance(ev, Stepped):
                assert c.counters == counters, "counted after Finish"
            return []
        before, after = set(self.present), set(self.present)
        if isinstance(ev, Joined) and ev.robot < self.n:
            after.add(ev.robot)
        elif isinstance(ev, Left):
            after.discard(ev.robot)
        self.present_before, self.present = before, after
        self.hosts_before = set(c.hosts)
        ledger = self._ledger()
        tick_before, collecting_before = c.tick, c.collecting
        out = c.handle(ev)
        if isinstance(ev, Left):  # the robot is not waited for from now on, whichever tick is open
            for k in (collecting_before, c.collecting):
                self.left_during.setdefault(k, set()).add(ev.robot)
            if not of(out, Finish):
                self.owner_model.pop(ev.robot, None)
        elif isinstance(ev, HostLeft) and not of(out, Finish):
            self.host_owner_model.pop(ev.host, None)
        self.check(ev, out)
        if units:
            delta = self._ledger() - ledger
            if of(out, Finish):
                assert delta in (0, units), (delta, units)  # dropped if a deadline finished the run first
            else:
                assert delta == units, (ev, delta, units)
            self.fed += delta
        if isinstance(ev, Stepped):
            assert out == [], "Stepped only reports"
        if c.lockstep and c.state == co.RUNNING:
            if c.tick == tick_before and not isinstance(ev, Stepped):
                assert c.waiting, "lockstep sits on a complete tick"
            if not c.waiting:
                assert c.next_deadline() == c.now, "a complete tick is due at once"
            assert c.waiting <= self.present, "waiting for a robot that is not live"
        for d in out:
            if isinstance(d, Start):
                self.feed(Started(self.now))
            elif isinstance(d, Step):  # the world's step takes step_cost of wall time
                self.now += self.step_cost
                if self.clock == "realtime" and self.now > c.wall_start + (d.tick + 2) * (1 / HZ):
                    self.overruns += 1
                self.feed(Stepped(d.tick, self.now))
        return out

    def _ledger(self) -> int:
        k = self.c.counters
        return (len(self.applied) + k.stale_commands + k.duplicate_commands + k.unexpected_commands + k.impostor_commands
                + k.garbage_commands + k.orphaned_commands + self.c.pending_commands())

    def check(self, ev, out: list) -> None:
        c = self.c
        assert len(of(out, Step)) <= 1, "two Steps in one call"
        fin = of(out, Finish)
        assert len(fin) <= 1
        if fin:
            assert out[-1] is fin[0], "something after Finish"
            assert not self.finishes, "Finish twice"
            self.finishes.append(fin[0])
            if isinstance(ev, Signal):
                assert out == [Finish("world stopped", ev.name)]
        if c.clock == "realtime":
            assert not of(out, Resend) and not of(out, DeclareFrozen) and not of(out, Recovered)
        lives = (self.present_before, self.present)
        frozen_now: list[int] = []
        for d in out:
            if isinstance(d, Start):
                assert not self.started
                self.started = True
                assert set(d.joined) in lives and set(d.absent) == set(range(self.n)) - set(d.joined)
            elif isinstance(d, SendFrame):
                k = d.tick
                assert k == len(self.steps) and k < self.ticks and k not in self.frames
                assert set(d.robots) in lives, "frames go to every live robot"
                hosted = [r for rs in d.batches.values() for r in rs]
                assert len(hosted) == len(set(hosted)) and set(hosted) <= set(d.robots)
                assert set(d.batches) <= self.hosts_before | set(c.hosts)  # (a deadline may fire before a host event)
                self.frames[k] = d
                self.got_model = set()
                self.opened_at[k] = c.now
                self.waited[k] = set(d.robots) - self.frozen
                if c.clock == "realtime":
                    self.due += len(d.robots)
            elif isinstance(d, Step):
                self.check_step(d, frozen_now)
            elif isinstance(d, DeclareFrozen):
                assert d.tick == len(self.steps)
                assert d.robot in self.waited[d.tick] and d.robot not in self.frozen
                assert d.robot not in self.left_during.get(d.tick, ()), "frozen after it died"
                assert c.now >= self.opened_at[d.tick] + CMD_TIMEOUT
                self.frozen.add(d.robot)
                frozen_now.append(d.robot)
                self.n_frozen += 1
            elif isinstance(d, Recovered):
                assert d.robot in self.frozen
                self.frozen.discard(d.robot)
            elif isinstance(d, Resend):
                assert d.tick == len(self.steps)
                assert set(d.waiting) <= self.waited[d.tick]
                assert set(d.robots) <= set(d.waiting) and (d.robots or d.hosts)
                assert c.now >= self.opened_at[d.tick] + co.RESEND_AFTER_S
                self.n_resent += len(d.robots) + len(d.hosts)
            elif isinstance(d, Refuse):
                key = (d.robot, d.incarnation, d.host)
                assert key not in self.refused, "told twice"
                self.refused.add(key)
            elif isinstance(d, MarkDead):
                assert isinstance(ev, Left) and ev.robot == d.robot and self.started
                self.frozen.discard(d.robot)
            elif isinstance(d, Revive):
                assert isinstance(ev, Joined) and ev.robot == d.robot and self.started
                self.owner_model.pop(d.robot, None)
                self.applied_model.pop(d.robot, None)
            elif isinstance(d, Finish) and d.reason == "run ended":
                assert len(self.steps) == self.ticks, "finished before the last tick"

    def check_step(self, d: Step, frozen_now: list[int]) -> None:
        c = self.c
        k = d.tick
        assert k == len(self.steps), "Steps go 0, 1, 2, ... each once"
        assert k < self.ticks, "stepped past the last tick"
        assert k in self.frames, "stepped a tick never opened"
        for r, cmds in d.commands.items():
            assert cmds, "an empty command list"
            for p in cmds:
                assert p[0] == r, "a command under another robot"
                assert p[3] is None or r in HOSTS[p[3]], "a batch's command for a robot its host does not carry"
                assert p not in self.applied, "a command applied twice"
                self.applied.add(p)
        if c.clock == "lockstep":
            for cmds in d.commands.values():
                assert len(cmds) == 1 and cmds[0][1] == k
            gone = self.left_during.get(k, set())
            for r in self.waited[k] - gone:
                assert r in d.commands or r in frozen_now, f"robot {r} neither commanded tick {k} nor frozen"
            for r in frozen_now:
                assert r not in d.commands
        else:
            assert c.now >= c.wall_start + (k + 1) / HZ - 1e-9, "realtime stepped before the tick's deadline"
            for r, cmds in d.commands.items():
                assert all(p[1] <= k for p in cmds)
                self.applied_model[r] = cmds[-1][1]
                late = k - cmds[-1][1]
                if late > 0:
                    self.late += 1
                    self.late_sum += late
                    self.late_max = max(self.late_max, late)
            live = self.present_before  # realtime steps when a deadline passes: before the event applies
            assert set(d.commands) <= live
            self.missed += len(live) - len(d.commands)
        self.steps.append(d)

    # --- the rules --------------------------------------------------------------------

    @rule(r=st.integers(0, 4))
    def join(self, r):
        self.feed(Joined(r, self.now))

    @rule(r=st.integers(0, 3), go=st.integers(0, 1))
    def leave(self, r, go):
        if go == 0:  # half as often as the other rules
            self.feed(Left(r, self.now))

    @rule(i=st.sampled_from([0, 1]))
    def restart(self, i):
        """A dead robot's agent comes back (perhaps as the other incarnation) and answers."""
        for r in sorted(self.c.dead):
            self.feed(Joined(r, self.now))
            self._command(r, self._tick(0), self._inc(i), self.now)

    @rule(offset=st.sampled_from([-2, -1, 0]))
    def laggards_answer(self, offset):
        """The frozen robots answer the open tick, or an old one."""
        for r in sorted(self.c.unresponsive):
            self._command(r, self._tick(offset), self._inc(0), self.now)

    @rule(h=st.sampled_from(sorted(HOSTS)), up=st.booleans(), go=st.integers(0, 2))
    def host(self, h, up, go):
        if go == 0:
            self.feed((HostJoined if up else HostLeft)(h, HOSTS[h], self.now))

    def _tick(self, offset: int) -> int:
        return max(self.c.collecting, 0) + offset

    def _inc(self, i: int) -> bytes | None:
        return (A, B)[i] if self.sealed else None

    def _command(self, r: int, k: int, inc: bytes | None, t: float) -> None:
        self.seq += 1
        self.feed_commands(CommandArrived(r, k, inc, t, (r, k, self.seq, None)))

    FATES = ("stale_commands", "duplicate_commands", "unexpected_commands", "impostor_commands", "garbage_commands",
             "accepted_commands")

    def feed_commands(self, ev) -> None:
        """Feed a command or a batch, predicting from the test's own model which counter each
        command lands in (or that it is accepted), and which frozen robot it recovers."""
        c = self.c
        if c.state == co.FINISHED:
            self.feed(ev)
            return
        before = c.counters
        frozen, waiting = set(self.frozen), c.waiting
        k_before, running = c.collecting, c.state == co.RUNNING
        deadline = c.next_deadline()
        t = max(ev.t, c.now)
        fates: list[str] = []
        recovers: list[int] = []
        if isinstance(ev, BatchArrived):
            h = ev.host
            if h not in c.hosts:
                fates.append("garbage_commands")
            elif ev.incarnation is not None and self.host_owner_model.setdefault(h, ev.incarnation) != ev.incarnation:
                fates.append("impostor_commands")
            items = [(r, k, True) for r, k, _ in ev.commands] if not fates else []
        else:
            items = [(ev.robot, ev.tick, False)]
        pending = []
        for r, k, hosted in items:
            if hosted and r not in HOSTS[ev.host]:
                fates.append("garbage_commands")
                continue
            if r >= self.n:
                fates.append("garbage_commands")
            elif not hosted and ev.incarnation is not None and self.owner_model.setdefault(r, ev.incarnation) != ev.incarnation:
                fates.append("impostor_commands")
            elif r not in self.present:
                fates.append("unexpected_commands")
            else:
                pending.append((r, k))  # its fate depends on the tick it is filed at
        if self.clock == "lockstep":
            # filed at the open tick as it is now: the machine never hands a command over after a
            # lockstep deadline it has not delivered a Timer for
            assert deadline is None or t <= deadline or not waiting  # (a complete tick is not a deadline)
            for r, k in pending:
                if k > k_before:
                    fates.append("garbage_commands")
                elif k == k_before and running:
                    if r in self.got_model:
                        fates.append("duplicate_commands")
                    else:
                        self.got_model.add(r)  # before the feed: a Step it completes opens the next tick
                        fates.append("accepted_commands")
                        if r in frozen:
                            recovers.append(r)
                            frozen.discard(r)
                else:
                    fates.append("stale_commands")
                    if r in frozen and k >= k_before - 1:
                        recovers.append(r)
                        frozen.discard(r)
            out = self.feed(ev, len(fates))
            if of(out, Finish):
                return
        else:
            out = self.feed(ev, len(fates) + len(pending))
            if of(out, Finish):
                return  # a deadline finished the run before it was filed
            k_file = c.collecting  # after the Step a passed deadline made, if any
            for r, k in pending:
                if k > k_file:
                    fates.append("garbage_commands")
                else:
                    fates.append("stale_commands" if k <= self.applied_model.get(r, -1) else "accepted_commands")
        after = c.counters
        got_fates = {f: getattr(after, f) - getattr(before, f) for f in self.FATES}
        want = {f: fates.count(f) for f in self.FATES}
        assert got_fates == want, (ev, got_fates, want)
        assert [d.robot for d in of(out, Recovered)] == recovers, (ev, out, recovers)

    @rule(r=st.integers(0, 4), offset=st.sampled_from([-2, -1, 0, 0, 0, 0, 1]), i=st.sampled_from([0, 0, 0, 1]),
          early=st.sampled_from([0.0, 0.0, 0.05]))
    def command(self, r, offset, i, early):
        """Any robot (4: unknown), any tick near the open one, sometimes from the other agent,
        sometimes stamped a little in the past (it waited in the queue)."""
        self._command(r, self._tick(offset), self._inc(i), self.now - early)

    @rule(i=st.sampled_from([0, 0, 1]), repeat=st.sampled_from([1, 1, 2]), offset=st.sampled_from([0, 0, 0, -1]))
    def everyone_answers(self, i, repeat, offset):
        """Every live robot commands the open tick (the usual case, so that runs progress);
        twice: duplicates; the tick before: late (realtime) or stale."""
        for r in sorted(self.present):
            for _ in range(repeat):
                self._command(r, self._tick(offset), self._inc(i), self.now)

    @rule(h=st.sampled_from(sorted(HOSTS)), offset=st.sampled_from([-1, 0, 0, 1]), i=st.sampled_from([0, 0, 1]),
          extra=st.sampled_from([None, 0, 3]))
    def batch(self, h, offset, i, extra):
        """A host's batch for a tick near the open one, sometimes with a robot it does not carry."""
        k = self._tick(offset)
        items = []
        for r in sorted(HOSTS[h] | ({extra} if extra is not None else set())):
            self.seq += 1
            items.append((r, k, (r, k, self.seq, h)))
        self.feed_commands(BatchArrived(h, tuple(items), self._inc(i), self.now))

    @rule(dt=st.sampled_from([0.0, 0.01, 0.05, 0.1, 0.5, 1.0, 2.0, 3.0, 5.0]))
    def timer(self, dt):
        self.now += dt
        self.feed(Timer(self.now))

    @rule()
    def timer_at_deadline(self):
        d = self.c.next_deadline()
        if d is None:
            return
        self.now = max(self.now, d)
        before = self.c.next_deadline()
        out = self.feed(Timer(self.now))
        if not out and self.c.state != co.FINISHED:
            after = self.c.next_deadline()
            assert after is None or after > before, "a Timer at the deadline changed nothing: the shell would spin"

    @precondition(lambda self: not self.signalled)
    @rule(go=st.integers(0, 5))
    def signal(self, go):
        if go == 0:
            self.signalled = True
            self.feed(Signal("SIGTERM", self.now))

    # --- invariants ---------------------------------------------------------------------

    @invariant()
    def ledger_balances(self):
        """No event order loses a command: each one fed is in a Step, in one counter, or on its way."""
        assert self._ledger() == self.fed

    @invariant()
    def counters_agree_with_the_decisions(self):
        k = self.c.counters
        assert k.timeouts == self.n_frozen
        assert k.resent_frames == self.n_resent
        assert k.impostor_commands >= len(self.refused)
        assert k.accepted_commands == len(self.applied) + k.orphaned_commands + self.c.pending_commands()
        if self.clock == "realtime":
            assert (k.robot_ticks_due, k.missed_commands) == (self.due, self.missed)
            assert (k.late_commands, k.late_ticks_sum, k.late_ticks_max) == (self.late, self.late_sum, self.late_max)
            assert k.overruns == self.overruns
        else:
            assert k.robot_ticks_due == k.missed_commands == k.late_commands == 0
        assert self.c.tick == len(self.steps) <= self.ticks
        if self.c.state != co.FINISHED:
            assert self.c.live == self.present

    def teardown(self):
        """Whatever happened, delivering Timers at next_deadline() ends the run (unless a signal
        ended it), after every tick."""
        if not hasattr(self, "c"):
            return
        for _ in range(10 * (self.ticks + 2)):
            if self.c.state == co.FINISHED:
                break
            d = self.c.next_deadline()
            assert d is not None, "waiting for nothing"
            self.now = max(self.now, d)
            self.feed(Timer(self.now))
            self.ledger_balances()
            self.counters_agree_with_the_decisions()
        assert self.c.state == co.FINISHED and len(self.finishes) == 1
        if not self.signalled:
            assert len(self.steps) == self.ticks


TestCoordinatorMachine = CoordinatorMachine.TestCase
TestCoordinatorMachine.settings = settings(max_examples=200, stateful_step_count=40, deadline=None)

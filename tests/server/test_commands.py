"""The teleop command queue: bounded, in order, and land/emergency go first and clear the moves."""

import queue

import pytest

from protocol import Action
from server.runtime.commands import CommandQueue, QueueFull


def test_moves_queue_in_order_up_to_the_bound():
    q = CommandQueue(capacity=3)
    for a in (Action.forward, Action.left, Action.forward):
        q.put(a)
    with pytest.raises(QueueFull, match="3 expert commands are waiting"):
        q.put(Action.right)
    assert [q.get_nowait() for _ in range(3)] == [Action.forward, Action.left, Action.forward]
    with pytest.raises(queue.Empty):
        q.get(timeout=0.01)


@pytest.mark.parametrize("urgent", [Action.land, Action.emergency])
def test_land_and_emergency_jump_the_queue_and_clear_the_moves(urgent):
    q = CommandQueue(capacity=4)
    for a in (Action.forward,) * 4:
        q.put(a)
    q.put(urgent)  # accepted even when full
    assert q.qsize() == 1 and q.get_nowait() == urgent
    q.put(Action.forward)
    q.put(Action.land)
    q.put(Action.emergency)  # urgent commands keep their own order, both before any move
    assert [q.get_nowait() for _ in range(2)] == [Action.emergency, Action.land]
    assert q.qsize() == 0

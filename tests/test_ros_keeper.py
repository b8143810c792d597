"""SubscriptionKeeper's decisions, with a fake clock, subscriber and master (no ROS needed;
the live reconnection is in test_ros_live.py)."""

from bevnav.ros.keeper import SubscriptionKeeper


class FakeSub:
    def __init__(self):
        self.connections, self.unregistered = 0, False

    def get_num_connections(self):
        return self.connections

    def unregister(self):
        self.unregistered = True


def make(publishers=1, grace=3.0):
    state = {"t": 0.0, "publishers": publishers, "subs": []}

    def subscribe():
        state["subs"].append(FakeSub())
        return state["subs"][-1]

    def count():
        if state["publishers"] is None:
            raise ConnectionRefusedError("master down")
        return state["publishers"]

    return SubscriptionKeeper("/t", subscribe, count, grace, clock=lambda: state["t"]), state


def test_resubscribes_only_after_grace_with_publishers_and_no_connection():
    keeper, state = make()
    for t in (0.0, 1.0, 2.9):
        state["t"] = t
        assert not keeper.check()
    state["t"] = 3.0
    assert keeper.check()
    assert keeper.resubscribed == 1 and len(state["subs"]) == 2
    assert state["subs"][0].unregistered and keeper.sub is state["subs"][1]
    # the grace starts again for the new subscriber
    state["t"] = 4.0
    assert not keeper.check()


def test_connected_or_no_publisher_or_master_down_never_resubscribes():
    keeper, state = make()
    keeper.check()  # t = 0: no connection, the grace starts
    keeper.sub.connections = 1
    state["t"] = 10.0
    assert not keeper.check()  # connected: the grace is reset
    keeper.sub.connections = 0
    state["t"] = 11.0
    assert not keeper.check()  # the grace starts again here
    state["publishers"] = 0
    state["t"] = 20.0
    assert not keeper.check()  # nobody to connect to
    state["publishers"] = None
    state["t"] = 30.0
    assert not keeper.check()  # master unreachable
    assert keeper.resubscribed == 0 and len(state["subs"]) == 1


def test_closed_keeper_does_nothing():
    keeper, state = make(grace=0.0)
    keeper.close()
    state["t"] = 5.0
    assert not keeper.check() and len(state["subs"]) == 1 and state["subs"][0].unregistered


def test_the_wait_doubles_while_resubscribing_does_not_help_and_resets_once_connected():
    keeper, state = make(grace=1.0)
    times = []
    for i in range(400):  # checks every 0.5 s for 200 s, never a connection
        state["t"] = 0.5 * i
        if keeper.check():
            times.append(state["t"])
    gaps = [b - a for a, b in zip(times, times[1:])]
    # each wait is the grace (1, 2, 4, ... capped at 60 s) after the first check that saw the state
    assert gaps[:5] == [2.5, 4.5, 8.5, 16.5, 32.5] and all(g == 60.5 for g in gaps[6:])
    keeper.sub.connections = 1
    keeper.check()
    assert keeper.grace == 1.0

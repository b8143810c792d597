"""Keep a rospy subscription connected to the topic's publishers.

rospy (1.15, ``tcpros_base.TCPROSTransport.connect``) gives up on a publisher for good when the
TCPROS handshake fails with a socket error it does not retry, ``ECONNRESET`` among them (a
publisher busy, loaded or restarting can reset the connection). The subscriber then stays
registered with the master but never hears that publisher again: for ``ros-node`` a robot that
waits for clouds forever (stopped by the watchdog, so safe, but stuck). ros_comm #533 and #1918
discuss the same path; there is no rospy option to make it retry.

:class:`SubscriptionKeeper` notices the state (the master lists publishers of the topic, the
subscriber has no connection, for ``grace`` seconds) and re-subscribes: unregister, then
subscribe again, which makes the master send the publisher list anew and rospy connect afresh.
"""

from __future__ import annotations

import time
from typing import Callable


class SubscriptionKeeper:
    """One topic's subscriber, re-created when it has publishers but no connection.

    ``subscribe()`` creates the subscriber (anything with ``get_num_connections()`` and
    ``unregister()``, e.g. a ``rospy.Subscriber``); ``publishers()`` says how many publishers
    the master lists for the topic. Call :meth:`check` periodically (``ros-node`` does every
    second); it returns True when it re-subscribed. The wait doubles after each re-subscription
    that did not bring a connection, up to ``max_grace`` (a publisher the master lists but this
    machine cannot reach is then retried every minute, not every few seconds), and is back to
    ``grace`` once connected.

    Only the subscription of this process on this topic may be made through the keeper:
    rospy shares one connection set among a process's subscribers of a topic, so a second
    subscriber would keep the broken set alive through the unregister.
    """

    def __init__(self, topic: str, subscribe: Callable[[], object], publishers: Callable[[], int],
                 grace: float = 3.0, clock: Callable[[], float] = time.monotonic, max_grace: float = 60.0):
        self.topic, self._subscribe, self._publishers = topic, subscribe, publishers
        self.base_grace, self.grace, self.max_grace, self.clock = grace, grace, max_grace, clock
        self.sub = subscribe()
        self.resubscribed, self.closed = 0, False
        self._since = None  # when the subscriber was first seen with publishers and no connection

    def check(self) -> bool:
        if self.closed:  # a timer's last call may come after close()
            return False
        if self.sub.get_num_connections() > 0:
            self._since, self.grace = None, self.base_grace
            return False
        try:
            if self._publishers() == 0:  # nobody to connect to: nothing is wrong
                self._since = None
                return False
        except Exception:  # noqa: BLE001 - master unreachable: rospy itself cannot do better now
            return False
        now = self.clock()
        if self._since is None:
            self._since = now  # connections take a moment after a publisher appears
            return False
        if now - self._since < self.grace:
            return False
        self.sub.unregister()
        self.sub = self._subscribe()
        self.resubscribed += 1
        self._since, self.grace = None, min(2 * self.grace, self.max_grace)
        return True

    def close(self) -> None:
        self.closed = True
        self.sub.unregister()


def master_publishers(caller_id: str) -> Callable[[str], int]:
    """``topic -> number of publishers`` the ROS master lists (one XML-RPC call per query)."""
    import rosgraph.masterapi

    master = rosgraph.masterapi.Master(caller_id)

    def count(topic: str) -> int:
        publishers = master.getSystemState()[0]
        return next((len(nodes) for name, nodes in publishers if name == topic), 0)

    return count


def keep_subscribed(rospy, topic: str, msg_class, callback, grace: float = 3.0, **kwargs) -> SubscriptionKeeper:
    """A :class:`SubscriptionKeeper` around ``rospy.Subscriber(topic, msg_class, callback, **kwargs)``;
    ``topic`` is resolved as rospy resolves it, so the master's names match."""
    resolved = rospy.resolve_name(topic)
    count = master_publishers(rospy.get_name())
    return SubscriptionKeeper(resolved, lambda: rospy.Subscriber(resolved, msg_class, callback, **kwargs),
                              lambda: count(resolved), grace)


def watch_subscriptions(rospy, keepers: list[SubscriptionKeeper], period: float = 1.0):
    """A ``rospy.Timer`` that checks each keeper every ``period`` s and warns at each
    re-subscription; returns the timer (``.shutdown()`` stops it)."""

    def check(_event) -> None:
        for keeper in keepers:
            if not rospy.is_shutdown() and keeper.check():
                rospy.logwarn(f"{keeper.topic}: publishers up but no connection (rospy dropped it): re-subscribed")

    return rospy.Timer(rospy.Duration(period), check)

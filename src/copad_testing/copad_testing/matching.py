"""ROS-free part of :meth:`copad_testing.ros.RosTestNode.wait_for_diagnostics`: which nodes'
writers have not yet matched every subscription the ROS graph shows on their topic.

A node reports ``matched_subscribers.<topic>`` in its ``/diagnostics`` status (the readers its
DDS writer on ``<topic>`` has matched: ``Publisher.get_subscription_count()``). The graph lists a
new subscription as soon as the test's participant has heard of it, which can be well before the
node's writer has matched it; what the writer publishes until then does not reach it.
"""
from __future__ import annotations

PREFIX = 'matched_subscribers.'


def newest_statuses(messages, names) -> dict[str, dict]:
    """{status name: {key: value}} of the newest status of each name starting with one of
    ``names`` among DiagnosticArray ``messages`` (oldest first)."""
    out: dict[str, dict] = {}
    for m in messages:
        for st in m.status:
            if any(st.name.startswith(n) for n in names):
                out[st.name] = {kv.key: kv.value for kv in st.values}
    return out


def unmatched(messages, names, graph_subscribers) -> list[str]:
    """['<status>: <topic> matched N of M', ...] for every ``matched_subscribers.<topic>`` value
    of the newest statuses that is below ``graph_subscribers(topic)``."""
    out = []
    for status, values in newest_statuses(messages, names).items():
        for key, value in values.items():
            if not key.startswith(PREFIX):
                continue
            topic = key[len(PREFIX):]
            want = graph_subscribers(topic)
            try:
                have = int(value)
            except ValueError:
                have = -1
            if have < want:
                out.append(f'{status}: {topic} matched {have} of {want}')
    return out

"""Publishing ``diagnostic_msgs/DiagnosticArray`` from the CoPAD nodes (one helper, both nodes)."""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
#: The main status of each node (its counters and last problem): published by the nodes, read by
#: tests and by a stack's monitoring.
FUSION_STATUS = 'copad_fusion: fusion'
PREDICTION_STATUS = 'copad_predictor: prediction'


class DiagnosticsPublisher:
    """Publishes statuses named ``<node>: <part>`` with key/value pairs on /diagnostics."""

    def __init__(self, node, topic: str = '/diagnostics'):
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, topic, 10)

    @staticmethod
    def status(name: str, level: int, message: str, values: dict, hardware_id: str = '') -> object:
        return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                                values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()])

    def publish(self, statuses: list) -> None:
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def values_of(msg) -> dict[str, dict]:
    """DiagnosticArray -> {status name: {'level': int, 'message': str, key: value...}} (for tests)."""
    out = {}
    for st in msg.status:
        d = {'level': int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else int(st.level),
             'message': st.message}
        d.update({kv.key: kv.value for kv in st.values})
        out[st.name] = d
    return out

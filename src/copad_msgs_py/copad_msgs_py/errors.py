"""The one error type of message conversion."""


class MessageConversionError(ValueError):
    """A message (or array) cannot be converted; names the offending field and element.

    Attributes: ``field`` (dotted path such as ``tracks[3].position.x``) and ``reason``.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f'{field}: {reason}')


class StartupError(RuntimeError):
    """A node cannot start (a parameter out of range, a file that cannot be read): its ``str()``
    is the one line :func:`copad_msgs_py.spin.run_node` prints before exiting with status 2
    (no traceback)."""

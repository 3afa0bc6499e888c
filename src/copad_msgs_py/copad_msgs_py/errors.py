"""The one error type of message conversion."""


class MessageConversionError(ValueError):
    """A message (or array) cannot be converted; names the offending field and element.

    Attributes: ``field`` (dotted path such as ``tracks[3].position.x``) and ``reason``.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f'{field}: {reason}')

"""The one error type a decoder raises."""


class ProtocolError(ValueError):
    """A message that cannot be trusted. `reason` is a short code, the message says why."""

    REASONS = ("header", "type", "version", "parts", "image", "value", "oversize")

    def __init__(self, reason: str, detail: str):
        assert reason in self.REASONS, reason
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")

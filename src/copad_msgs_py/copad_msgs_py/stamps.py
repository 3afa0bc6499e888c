"""Guarding the nodes against stamps far in the future without losing genuine time jumps.

A single frame stamped far ahead of the stream (a corrupt or hostile message) must not drag
the state forward; but a bag's next scene, or a clock jump, also moves the stamps far ahead,
and stays there. :class:`StampGuard` tells the two apart by confirmation: a frame more than
``max_jump_s`` ahead is *held*; if the next frame continues from it (within ``max_jump_s``) the
jump is genuine and both are released in order (nothing is lost); if the next frame continues
the old stream instead, the held frame is dropped and counted. Stamps going backwards are
always accepted (the nodes reset their state on them).
"""
from __future__ import annotations

NS = 1_000_000_000


class StampGuard:
    def __init__(self, max_jump_s: float = 5.0):
        self.max_jump_ns = int(max_jump_s * NS)
        self.newest: int | None = None
        self._held: tuple[int, object] | None = None
        self.dropped = 0
        self.last_reason = ''

    def admit(self, stamp_ns: int, payload=None) -> list:
        """Payloads to process now, in order (``[]`` while a far-future frame is held)."""
        stamp_ns = int(stamp_ns)
        held, self._held = self._held, None
        if held is not None and abs(stamp_ns - held[0]) <= self.max_jump_ns:
            self.newest = stamp_ns                       # the jump is confirmed
            return [held[1], payload]
        if held is not None:
            self.dropped += 1
            self.last_reason = (f'dropped a frame stamped {(held[0] - self.newest) / NS:.1f} s '
                                'ahead of the stream (not confirmed by the next frame)')
        if self.newest is None or stamp_ns <= self.newest + self.max_jump_ns:
            self.newest = stamp_ns
            return [payload]
        self._held = (stamp_ns, payload)
        return []

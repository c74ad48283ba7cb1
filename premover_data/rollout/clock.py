"""The streaming clock of the paper's Appendix D and the three action-start rules of its Table 1.

Typing starts at simulator step 0 (after the settle steps) and takes `steps_per_token` steps per tokenizer token
(12: 52.24 WPM at ~4 characters per token and ~13 Hz), so token j (1-based) of an n-token prompt is visible from
step j * 12 on and the whole prompt from step 12 n. Wall-clock time runs from step 0 to the terminal state, holds
included.

- `full`: idle (hold) until the whole prompt is visible, then act on it.
- `naive`: act from step 0 on whatever prefix has arrived.
- `premover`: hold while the readiness r_t < tau, commit at the first r_t >= tau, then act as `full` does (on the
  visible prefix, which keeps growing), with the focus-map injection.
- the paper's Table 3 ablations: `gate` (premover's gate, no injection) and `inject` (naive's timing, with the
  injection).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from premover_data.schema import POLICY_HZ, STEPS_PER_TOKEN


class Protocol(StrEnum):
    full = "full"
    naive = "naive"
    premover = "premover"
    gate = "gate"  # ablation: the readiness gate alone
    inject = "inject"  # ablation: the injection alone

    @property
    def gated(self) -> bool:
        """Holds until the readiness gate fires."""
        return self in (Protocol.premover, Protocol.gate)

    @property
    def injects(self) -> bool:
        return self in (Protocol.premover, Protocol.inject)


@dataclass(frozen=True)
class StreamingClock:
    tokens: int  # the prompt's instruction tokens
    steps_per_token: int = STEPS_PER_TOKEN

    def visible(self, step: int) -> int:
        """Tokens visible at `step`."""
        return min(self.tokens, max(step, 0) // self.steps_per_token)

    @property
    def complete_at(self) -> int:
        """The first step at which the whole prompt is visible: the full protocol's idle window."""
        return self.tokens * self.steps_per_token

    @staticmethod
    def seconds(steps: int) -> float:
        return steps / POLICY_HZ


@dataclass
class Gate:
    """Whether a protocol acts at a step; a gated one commits once, at the first readiness >= tau, and stays
    committed."""

    protocol: Protocol
    clock: StreamingClock
    committed_at: int | None = None

    def acts(self, step: int, ready: bool | None = None) -> bool:
        if self.committed_at is None:
            if self.protocol in (Protocol.naive, Protocol.inject):
                self.committed_at = step
            elif self.protocol == Protocol.full and step >= self.clock.complete_at:
                self.committed_at = step
            elif self.protocol.gated and ready:
                self.committed_at = step
        return self.committed_at is not None

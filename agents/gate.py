"""The agent's gate: every received candidate is checked once, before it can reach the optimizer.

A robot on a real network meets garbage, strangers and replays. :class:`Gate`
admits a candidate only if

- it is a candidate of a known peer (0 ≤ sender < N, not this robot),
- its step and iteration are plausible: p within 0..p̄-1, k at most one step behind
  and :data:`MAX_AHEAD` steps ahead of this agent (a bogus k = 10⁶ would otherwise
  be held for a step that never comes and crowd out the real messages),
- its codec octet and model fingerprint are this agent's codec, its code has the
  codec's length, and decodes to finite values,
- decoded, it lies within the input bounds up to :data:`BOUNDS_SLACK` of their range
  (a lossy codec overshoots a little; the optimizer clips that, paper eq. 18; a code
  far outside is not a candidate),
- it is not a second copy of a (sender, k, p) already admitted: an identical copy is
  a re-send (counted as a duplicate), a different one that would pass every check
  on its own is a *conflict*: two publishers claim the same sender, which only a
  stranger on the domain explains (a different one that fails a check is refused
  for that reason).

Each rejected sample is counted by reason and dropped: it never enters the policy's
held messages, so it can never displace a valid one. The decoded trajectory of an
admitted candidate is kept for the agent, so nothing is decoded twice.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Iterable

import numpy as np

from agents.codecs import Codec, CodecError
from netem.messages import Candidate

#: how many steps ahead of this agent a peer's candidate may be (a peer that runs ahead under
#: realtime pacing is at most one step ahead; two leaves room for a slow receiver)
MAX_AHEAD = 2
#: a decoded candidate may exceed the input box by this share of its width before it is refused
BOUNDS_SLACK = 0.5

#: np.any without its Python wrappers (a few µs per received sample)
_any = np.logical_or.reduce

#: codes kept per (codec, bounds) in a shared table before it starts afresh (a run uses each once)
ADMITTED_MAX = 4096

REASONS = ("malformed", "unknown_sender", "implausible_step", "replay", "codec", "length", "non_finite",
           "out_of_bounds", "conflict")


class Gate:
    """Admission of received candidates for agent ``i`` of ``n`` with ``codec``."""

    def __init__(self, i: int, n: int, codec: Codec, lower: np.ndarray, upper: np.ndarray, iterations: int):
        self.i, self.n, self.codec, self.iterations = i, n, codec, iterations
        width = np.asarray(upper, dtype=float) - np.asarray(lower, dtype=float)
        shape = (codec.horizon, 2)  # a decoded candidate's: comparing without broadcasting is 4x faster
        self._lo = np.broadcast_to(np.asarray(lower, dtype=float) - BOUNDS_SLACK * width, shape).copy()
        self._hi = np.broadcast_to(np.asarray(upper, dtype=float) + BOUNDS_SLACK * width, shape).copy()
        self.decoded: dict[tuple[int, int, int], tuple[bytes, np.ndarray]] = {}
        self._wire = (codec.wire_id, codec.fingerprint)
        self._admitted: dict[bytes, np.ndarray] | None = None  # see share_decoding
        self.rejected: Counter = Counter()
        self.duplicates = 0

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), (H, 2): a decoded candidate outside them is refused (out_of_bounds)."""
        return self._lo, self._hi

    def share_decoding(self, table: dict) -> None:
        """Share admitted candidates with the other gates of ``table`` (one run's, in one process).

        On the in-process engine all N - 1 peers receive the same bytes of a candidate, and
        decoding and checking them once instead of N - 1 times was a fifth of an N = 6 closed
        loop. Admitted codes are kept per (codec, bounds) by their bytes, read-only as they are
        shared (a codec decodes equal bytes to equal values); a message takes its candidate from
        there only if it carries this codec's octet and model fingerprint, and anything else goes
        the full way, so every refusal and its reason stay as they were.
        """
        self._admitted = table.setdefault((type(self.codec), self.codec.id, self._lo.tobytes(), self._hi.tobytes()),
                                          {})

    def admit(self, msgs: Iterable[Any], k_now: int) -> list[Candidate]:
        """The valid candidates of ``msgs`` (this agent is at step ``k_now``), in order."""
        out = []
        for m in msgs:
            reason = self._check(m, k_now)
            if reason is None:
                out.append(m)
            elif reason != "duplicate":
                self.rejected[reason] += 1
        if len(self.decoded) > 4 * self.n * self.iterations:
            self._forget(k_now)
        return out

    def _check(self, m: Any, k_now: int) -> str | None:
        if type(m) is not Candidate or not isinstance(m.code, bytes):
            return "malformed"
        if not (0 <= m.sender < self.n) or m.sender == self.i:
            return "unknown_sender"
        if not 0 <= m.p < self.iterations or m.k > max(k_now, 0) + MAX_AHEAD:
            return "implausible_step"
        if m.k < k_now - 1:
            return "replay"
        key = (m.sender, m.k, m.p)
        seen = self.decoded.get(key)
        if seen is not None:
            if seen[0] == m.code:
                self.duplicates += 1
                return "duplicate"
            # a second, different copy is a conflict only if it is a candidate in its own right: garbage
            # under a real key is refused for what it is (and displaces nothing either way)
            u = self._decode(m)
            return u if type(u) is str else "conflict"
        shared = self._admitted
        u = shared.get(m.code) if shared is not None and (m.codec, m.model) == self._wire else None
        if u is None:
            u = self._decode(m)
            if type(u) is str:
                return u
        self.decoded[key] = (m.code, u)
        return None

    def check_code(self, m: Candidate) -> np.ndarray | str:
        """The decoded candidate of ``m`` if its code passes the checks of :meth:`admit` (codec, length,
        finite, bounds), else why it is refused; nothing is recorded."""
        try:
            u = self.codec.unpack(m.codec, m.model, m.code)
        except CodecError as err:
            return _codec_reason(err)
        if _any(u < self._lo, None) or _any(u > self._hi, None):
            return "out_of_bounds"
        return u

    def _decode(self, m: Candidate) -> np.ndarray | str:
        """The decoded candidate of a message not admitted before, or why it is refused."""
        u = self.check_code(m)
        if type(u) is str:
            return u
        shared = self._admitted
        if shared is not None:
            u.flags.writeable = False
            if len(shared) >= ADMITTED_MAX:
                shared.clear()
            shared[m.code] = u
        return u

    def _forget(self, k_now: int) -> None:
        for key in [key for key in self.decoded if key[1] < k_now - 1]:
            del self.decoded[key]

    def admitted(self, m: Candidate) -> bool:
        """Whether this very message (its code) was admitted."""
        seen = self.decoded.get((m.sender, m.k, m.p))
        return seen is not None and seen[0] == m.code

    def trajectory(self, m: Candidate) -> np.ndarray:
        """The decoded candidate of an admitted message."""
        return self.decoded[(m.sender, m.k, m.p)][1]


def _codec_reason(err: CodecError) -> str:
    text = str(err)
    if "bytes" in text:
        return "length"
    if "non-finite" in text or "absurdly" in text:
        return "non_finite"
    return "codec"

"""Who really sent a telemetry sample: per-session Ed25519 signatures (docs/protocol.md, "Identity").

Zenoh does not tell a subscriber who published a sample: ``Sample.source_info`` is ``None`` unless
the publisher fills it, and when it does it is whatever the publisher chose (zenoh-python 1.10.2
lets any session build a ``SourceInfo`` from any ``EntityGlobalId``); liveliness samples carry no
session id at all. So a vehicle proves its samples itself:

- at every session start it makes a fresh Ed25519 key pair (`Signer`);
- its ``info`` reply carries the public key: ``"identity": {"alg": "ed25519", "key": <64 hex>}``;
- every put carries a Zenoh *attachment* (the payload itself is unchanged: the protocol's parsers
  and recorders see the same bytes):

  ``E1`` + sig(64)                        this payload, signed alone (``gains/active``);
  ``E0``                                  held: covered by the next ``E2`` of the same publisher;
  ``E2`` + n(1) + n x SHA-256(32) + sig   signs the n held payloads' digests and this payload's:
                                          sig = Ed25519(``E2`` + n + digests + SHA-256(payload)).

  ``E3`` + seq(8) + sig(64)                an announcement: sig = Ed25519(``E3`` + seq + topic + 0x00
                                          + payload), seq a big-endian counter of the session.

  Telemetry is signed in batches (`SignedStream`): one signature per ``batch`` samples, or sooner
  when the oldest held sample is ``max_hold`` s old, so signing and verifying cost a fraction of a
  signature per sample, and a sample is believed at most ``max_hold`` (+ one period) after it was
  sent. An ``E2`` with an empty payload seals the last held samples when the vehicle stops.

  Announcements, the other messages that change what a tuner shows (``gains/active`` puts and the
  replies of ``gains`` and ``info``: active set, arm state, model), carry ``E3``: one counter per
  session, taken under the lock that orders the vehicle's own state, so a larger seq is a later
  state. ``topic`` (``gains/active``, ``gains``, ``info``) keeps one kind from being replayed as
  another. A tuner believes an announcement only from the verified key and only when its seq is
  newer than the last one it believed of that kind (link/tuner.py): a replayed old ``gains/active``
  can no longer put an old active set back on the page.

Held samples wait in the tuner's `SampleGate` per claimed sender: the Zenoh source id a sample
carries (the vehicle puts its telemetry publisher's), so a flood of unsigned samples claiming any
other sender (or none) fills only its own bounded share and cannot push the vehicle's held samples
out before their signature arrives. A sender whose signature verified keeps its share; the others
share ``max_senders`` shares, the least recently used given up first. What remains: a flood that
also copies the vehicle's own source id (it is in every sample) shares the vehicle's share, whose
bound (``hold_max``) is then the margin.

A tuner takes the key from ``info`` (`Verifier`) and believes a sample only when a signature by that
key covers it; what no signature covers is counted as spoofed and dropped (link/stream.py). A
verbatim replay is caught by ``seq``: one session's seq never goes back (a restarted vehicle has a
new key). What this does not give: the key is only as trustworthy as the ``info`` reply. In a lab
the router's access control (docs/lab/) lets only vehicle v's login answer on ``eagle/v/info``; on an
open peer network whoever answers ``info`` could announce a key (the tuner asks all and reports a
``conflict`` when two keys answer).

Cost: benchmarks/bench_identity.py.
"""

from __future__ import annotations

import collections
import hashlib
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import zenoh
from nacl.bindings import crypto_sign, crypto_sign_keypair, crypto_sign_open
from nacl.exceptions import BadSignatureError

__all__ = [
    "Signer",
    "SignedStream",
    "Verifier",
    "SampleGate",
    "ALG",
    "SIG_LEN",
    "identity_of",
    "sender_of",
    "attachment_bytes",
    "digest",
]

ALG = "ed25519"
SIG_LEN = 64
SINGLE, HELD, BATCH, ANNOUNCE = b"E1", b"E0", b"E2", b"E3"
MAX_BATCH = 255  #: n fits one byte
_SEQ_LEN = 8


def digest(payload: bytes) -> bytes:
    return hashlib.sha256(payload).digest()


class Signer:
    """A vehicle session's key pair (new for every session: a restart cannot be replayed into)."""

    def __init__(self) -> None:
        public, self._secret = crypto_sign_keypair()
        self.public = public.hex()
        self._seq = 0
        self._seq_lock = threading.Lock()

    def announcement(self) -> dict:
        """The ``identity`` field of the vehicle's info reply."""
        return {"alg": ALG, "key": self.public}

    def sign(self, payload: bytes) -> bytes:
        """The ``E1`` attachment for ``payload`` (66 bytes)."""
        return SINGLE + self._sign_raw(payload)

    def put(self, publisher: zenoh.Publisher, payload: bytes) -> None:
        """``publisher.put(payload)`` signed alone (``E1``: no order; announcements use `announce`)."""
        publisher.put(payload, attachment=self.sign(payload))

    def announce(self, topic: str, payload: bytes) -> bytes:
        """The ``E3`` attachment of an announcement on ``topic`` (module doc), with the next seq.
        Call it under the lock that orders the state ``payload`` describes."""
        with self._seq_lock:
            self._seq += 1
            seq = self._seq.to_bytes(_SEQ_LEN, "big")
        return ANNOUNCE + seq + self._sign_raw(ANNOUNCE + seq + _topic(topic) + payload)

    def stream(self, publisher: zenoh.Publisher, *, batch: int = 8, max_hold: float = 0.020) -> SignedStream:
        """Batched signing for a high-rate publisher (telemetry); see the module doc."""
        return SignedStream(self, publisher, batch=batch, max_hold=max_hold)

    def _sign_raw(self, data: bytes) -> bytes:
        # libsodium's combined form is signature + message; Ed25519 is deterministic, so these are
        # the bytes any Ed25519 implementation signs ``data`` with under this key.
        return crypto_sign(data, self._secret)[:SIG_LEN]


class SignedStream:
    """One publisher's batched signatures. ``put`` is called from one thread (the control loop);
    ``seal`` when it has stopped. A lock makes a late put and the seal safe anyway."""

    def __init__(self, signer: Signer, publisher: zenoh.Publisher, *, batch: int, max_hold: float):
        if not 1 <= batch <= MAX_BATCH:
            raise ValueError(f"batch = {batch!r}: expected an integer in [1, {MAX_BATCH}]")
        self._signer = signer
        self._pub = publisher
        self.batch = batch
        self.max_hold = max_hold
        self._held: list[bytes] = []
        self._t_first = 0.0
        self._lock = threading.Lock()
        # Every put claims this publisher as its sender, so the tuner holds it apart (module doc).
        self._source = getattr(publisher, "id", None)
        self._sn = 0

    def _put(self, payload: bytes, att: bytes) -> None:
        if self._source is None:
            self._pub.put(payload, attachment=att)
            return
        self._sn = (self._sn + 1) & 0xFFFFFFFF
        self._pub.put(payload, attachment=att, source_info=zenoh.SourceInfo(self._source, self._sn))

    def put(self, payload: bytes) -> None:
        with self._lock:
            now = time.monotonic()
            if len(self._held) + 1 >= self.batch or (self._held and now - self._t_first >= self.max_hold):
                att = self._batch_attachment(payload)
            else:
                if not self._held:
                    self._t_first = now
                self._held.append(digest(payload))
                att = HELD
            self._put(payload, att)

    def seal(self) -> None:
        """Sign what is held with an empty payload (the vehicle stops: its last samples stay believable)."""
        with self._lock:
            if self._held:
                self._put(b"", self._batch_attachment(b""))

    def _batch_attachment(self, payload: bytes) -> bytes:
        head = BATCH + bytes([len(self._held)]) + b"".join(self._held)
        self._held = []
        return head + self._signer._sign_raw(head + digest(payload))


@dataclass(frozen=True)
class Verifier:
    """Checks attachments against one announced public key (hex)."""

    key: str

    def __post_init__(self) -> None:
        raw = bytes.fromhex(self.key)
        if len(raw) != 32:
            raise ValueError(f"key = {self.key!r}: expected an Ed25519 public key (64 hex digits)")
        object.__setattr__(self, "_pub", raw)

    def _ok(self, sig: bytes, data: bytes) -> bool:
        # libsodium (benchmarks/bench_identity.py: about twice as fast as OpenSSL's Ed25519 here).
        # Its check is RFC 8032's, and stricter where they differ: it also refuses a non-canonical
        # or small-order key or R. A signature by a session's own key verifies in both.
        try:
            crypto_sign_open(sig + data, self._pub)  # type: ignore[attr-defined]  # set in __post_init__ (frozen): not a declared field
        except BadSignatureError:
            return False
        return True

    def verify(self, payload: bytes, attachment: bytes | None) -> bool:
        """True only if ``attachment`` is ``E1`` + a valid signature of ``payload`` by this key."""
        if attachment is None or len(attachment) != 2 + SIG_LEN or not attachment.startswith(SINGLE):
            return False  # cheap refusals first: a forger without the key usually sends nothing
        return self._ok(attachment[2:], payload)

    def announcement(self, topic: str, payload: bytes, attachment: bytes | None) -> int | None:
        """The seq of a valid ``E3`` announcement of ``payload`` on ``topic`` by this key, else None."""
        if (
            attachment is None
            or len(attachment) != 2 + _SEQ_LEN + SIG_LEN
            or not attachment.startswith(ANNOUNCE)
        ):
            return None
        head = attachment[: 2 + _SEQ_LEN]
        if not self._ok(attachment[2 + _SEQ_LEN :], head + _topic(topic) + payload):
            return None
        return int.from_bytes(head[2:], "big")

    def covered(self, payload: bytes, attachment: bytes | None) -> list[bytes] | None:
        """For an ``E2`` attachment with a valid signature: the digests of the held payloads it covers
        (oldest first); None if it is not a valid ``E2`` by this key."""
        if attachment is None or len(attachment) < 3 + SIG_LEN or not attachment.startswith(BATCH):
            return None
        n = attachment[2]
        if len(attachment) != 3 + 32 * n + SIG_LEN:
            return None
        head = attachment[: 3 + 32 * n]
        if not self._ok(attachment[3 + 32 * n :], head + digest(payload)):
            return None
        return [head[3 + 32 * i : 3 + 32 * (i + 1)] for i in range(n)]


def _topic(topic: str) -> bytes:
    return topic.encode("ascii") + b"\0"


def identity_of(info_extra: Any) -> str | None:
    """The announced public key (hex) in an info reply's extra fields; None if there is none or it is malformed."""
    ident = info_extra.get("identity") if isinstance(info_extra, Mapping) else None
    if not isinstance(ident, Mapping) or ident.get("alg") != ALG:
        return None
    key = ident.get("key")
    if not isinstance(key, str) or len(key) != 2 * 32:
        return None
    try:
        bytes.fromhex(key)
    except ValueError:
        return None
    return key


def sender_of(sample: zenoh.Sample) -> tuple[Any, int] | None:
    """The sender a Zenoh sample claims: its source id (session zid, entity id), or None. The zid
    object itself is the key (hashable, equal across samples; its str() costs twice as much)."""
    try:
        info = sample.source_info
        if info is None:
            return None
        sid = info.source_id
        return (sid.zid, sid.eid)
    except Exception:
        return None


def attachment_bytes(sample: zenoh.Sample) -> bytes | None:
    """A Zenoh sample's attachment as bytes, or None."""
    att = sample.attachment
    if att is None:
        return None
    try:
        return att.to_bytes()
    except Exception:
        return None


class SampleGate:
    """Decides which samples of one vehicle's stream to believe (module doc); counts the rest.

    ``believe(raw, recv)`` is called, in order, for each sample a signature by the current key covers (or
    for every sample when the vehicle is ``unsigned``); it returns False for a replay, which is then
    counted as spoofed. States (set by the tuner from the vehicle's info): ``unknown`` (samples are
    kept, bounded, until a key is known), ``verified``, ``ended`` (the vehicle's token left: a
    sample its key does not cover is kept for the restarted vehicle's key), ``unsigned``,
    ``conflict`` (two keys announced: nothing is believed).

    Held samples (``E0``) wait per claimed sender (`sender_of`), at most ``hold_max`` each; a sender
    whose signature verified is *proven* and keeps its share, the others share ``max_senders``
    shares (least recently used given up first). A batch signature judges its own sender's held
    samples, and the other senders' held longer than ``max_age`` s (never covered: forgeries); a
    signature seen before (a replayed ``E2``: Ed25519 is deterministic) judges nothing.
    """

    def __init__(
        self,
        believe: Callable[[bytes, float], bool],
        *,
        hold_max: int = 256,
        early_max: int = 1024,
        max_senders: int = 8,
        max_age: float = 0.25,
    ):
        self._believe = believe
        self.state = "unknown"
        self.verifier: Verifier | None = None
        self.gen = 0  #: bumped on every new key
        self.spoofed = 0
        self.unverified = 0
        self.on_spoof: Callable[[], None] | None = (
            None  #: called (Zenoh's thread) when a sample was refused under a known key
        )
        # sender -> digest -> [payload, key generation, copies, arrival]: identical bytes are held
        # once, counted each
        self._held: dict[Any, collections.OrderedDict[bytes, list]] = {}
        self._proven: set = set()  # senders whose batch signature verified under the current key
        self._unproven: collections.OrderedDict[Any, None] = collections.OrderedDict()  # LRU order
        self._hold_max = hold_max
        self._max_senders = max_senders
        self._max_age = max_age  #: s a held sample of another sender waits (`_expire`)
        self._seen_sigs: collections.OrderedDict[bytes, None] = collections.OrderedDict()
        self._early: collections.deque[tuple[bytes, bytes | None, float, Any]] = collections.deque()
        self._early_max = early_max
        self._lock = threading.RLock()

    def set_identity(self, state: str, verifier: Verifier | None) -> None:
        with self._lock:
            if verifier != self.verifier:
                self.gen += 1
                self._proven.clear()  # a new key: nobody has signed with it yet
                self._seen_sigs.clear()
            self.state, self.verifier = state, verifier
            if state in ("verified", "unsigned") and self._early:
                early = list(self._early)
                self._early.clear()
                for raw, att, recv, sender in early:
                    self._take(raw, att, recv, sender)

    def offer(self, raw: bytes, att: bytes | None, recv: float, sender: Any = None) -> None:
        """One sample as it arrived (``recv``: its arrival time, handed on to ``believe``;
        ``sender``: who it claims to come from, `sender_of`)."""
        with self._lock:
            self._take(raw, att, recv, sender)

    @property
    def held(self) -> int:
        """Samples held now, waiting for a signature (all senders)."""
        with self._lock:
            return sum(len(h) for h in self._held.values())

    def _take(self, raw: bytes, att: bytes | None, recv: float, sender: Any) -> None:
        state, v = self.state, self.verifier
        if state == "unsigned":
            self._believe(raw, recv)
            return
        if state == "conflict":
            self.unverified += 1
            return
        if state == "unknown" or v is None:
            return self._stash(raw, att, recv, sender)
        kind = att[:2] if att else b""
        if kind == SINGLE:
            if v.verify(raw, att):
                self._accept(raw, recv)
            else:
                self._refused(raw, att, recv, sender)
        elif kind == BATCH:
            cover = v.covered(raw, att)
            if cover is None:
                return self._refused(raw, att, recv, sender)
            assert att is not None  # covered() refuses None
            sig = att[-SIG_LEN:]
            if sig in self._seen_sigs:  # a replayed batch: its samples were judged when it came
                self._spoof()
                return
            self._seen_sigs[sig] = None
            if len(self._seen_sigs) > 4 * self._hold_max:
                self._seen_sigs.popitem(last=False)
            self._prove(sender)
            held: dict[bytes, list] = self._held.pop(sender, {})
            for d in cover:
                entry = held.pop(d, None)
                if entry is not None:
                    self._accept(entry[0], entry[3])
                    self.spoofed += entry[2] - 1  # copies of a real sample: replays
            # Held from this sender before this signature and not covered by it: a publisher's
            # samples arrive in the order it sent them, so no later signature will cover these.
            for _, gen, copies, _ in held.values():
                if gen == self.gen and state == "verified":
                    self.spoofed += copies - 1
                    self._spoof()
                else:  # from before a key change: not provably anyone's
                    self.unverified += copies
            if raw:  # an empty payload only seals what was held (the vehicle stopped)
                self._accept(raw, recv)
            self._expire(recv - self._max_age)
        else:
            self._hold(raw, recv, sender)

    def _expire(self, before: float, senders: Iterable[Any] | None = None) -> None:
        """Samples of ``senders`` (default: all but the one just judged) held since ``before``: the
        vehicle signs within ``max_hold`` of sending, so no signature will come for them.
        Forgeries under a known key, else unverified."""
        for sender in list(self._held) if senders is None else senders:
            held = self._held.get(sender)
            while held:
                d, entry = next(iter(held.items()))
                if entry[3] > before:
                    break
                del held[d]
                if entry[1] == self.gen and self.state == "verified":
                    self.spoofed += entry[2] - 1
                    self._spoof()
                else:
                    self.unverified += entry[2]
            if held is not None and not held:
                del self._held[sender]
                self._unproven.pop(sender, None)

    def _hold(self, raw: bytes, recv: float, sender: Any) -> None:
        if sender not in self._proven:  # judged by age as they come, not only at the vehicle's next batch
            self._expire(recv - self._max_age, (sender,))
        held = self._held.get(sender)
        if held is None:
            held = self._held[sender] = collections.OrderedDict()
        if sender not in self._proven:
            self._unproven[sender] = None
            self._unproven.move_to_end(sender)
            while len(self._unproven) > self._max_senders:  # the least recently heard share goes
                old, _ = self._unproven.popitem(last=False)
                for gone in self._held.pop(old, {}).values():
                    self._drop_held(gone)
        d = digest(raw)
        entry = held.get(d)
        if entry is not None:
            entry[2] += 1
            return
        held[d] = [raw, self.gen, 1, recv]
        if len(held) > self._hold_max:
            gone = held.popitem(last=False)[1]
            if sender in self._proven:
                self.unverified += gone[2]
            else:
                self._drop_held(gone)

    def _drop_held(self, entry: list) -> None:
        """A held sample of a sender not proven, given up for room: a forgery once the vehicle has
        been seen signing under the current key (its own samples wait in its own share), else
        unverified."""
        if entry[1] == self.gen and self.state == "verified" and self._proven:
            self.spoofed += entry[2] - 1
            self._spoof()
        else:
            self.unverified += entry[2]

    def _prove(self, sender: Any) -> None:
        self._proven.add(sender)
        self._unproven.pop(sender, None)

    def _accept(self, raw: bytes, recv: float) -> None:
        if not self._believe(raw, recv):
            self._spoof()

    def _refused(self, raw: bytes, att: bytes | None, recv: float, sender: Any) -> None:
        if self.state == "ended":  # perhaps the restarted vehicle's: tried again with its key
            self._stash(raw, att, recv, sender)
        else:
            self._spoof()

    def _stash(self, raw: bytes, att: bytes | None, recv: float, sender: Any) -> None:
        if len(self._early) >= self._early_max:
            self._early.popleft()
            self.unverified += 1
        self._early.append((raw, att, recv, sender))

    def _spoof(self) -> None:
        self.spoofed += 1
        cb = self.on_spoof
        if cb is not None:
            cb()

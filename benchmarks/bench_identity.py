"""Cost of signing telemetry (link/identity.py) against its peers on the same path, in one run.

    python benchmarks/bench_identity.py [--n 2000]

Per message, medians of batches: encoding one eagle.telemetry/1 (what the vehicle does anyway),
signing it alone and batched (the vehicle's added cost: `SignedStream`, one signature per 8
samples), parsing it (the tuner's usual cost), verifying it alone and through the batched
`SampleGate` (the tuner's added cost), and refusing a forged sample without an attachment. The
share of a 238 Hz sample period is printed for the vehicle's and the tuner's added work.
Beside the link's Ed25519 (libsodium, through PyNaCl), the same signature signed and verified by
OpenSSL's (the `cryptography` package, the link's library before), when it is installed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from _timing import fmt, median_seconds  # noqa: E402

from eagle_tuner.link.identity import SampleGate, Signer, Verifier  # noqa: E402
from eagle_tuner.protocol.messages import parse_telemetry, telemetry_bytes  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000, help="messages per batch")
    a = ap.parse_args()
    n = a.n

    def encode():
        return telemetry_bytes(
            vehicle="sim-1",
            seq=123456,
            t=12.5,
            q=(1, 0, 0, 0),
            w=(0.01, -0.02, 0.0),
            n_hat=(0.1, 0.2, 0.3),
            u=(0.01, 0.02, 0.03),
            q_ref=(1, 0, 0, 0),
            gains_id="8af5c3713e37b6de",
            armed=True,
            thrust=0.5,
            stamp=time.time(),
            missed=0,
            saturated=False,
        )

    payload = encode()
    signer = Signer()
    att = signer.sign(payload)
    ver = Verifier(signer.public)
    assert ver.verify(payload, att) and not ver.verify(payload, None)

    class Sink:  # a publisher that keeps the last (payload, attachment)
        def put(self, p, attachment=None):
            self.last = (p, attachment)

    sink = Sink()
    stream = signer.stream(sink)  # the vehicle's telemetry: batched signatures
    sent = []
    for _ in range(n):
        stream.put(payload)
        sent.append(sink.last)

    def gate_all():
        gate = SampleGate(lambda raw, recv: True)
        gate.set_identity("verified", ver)
        for p, a in sent:
            gate.offer(p, a, 0.0)

    per = {}
    per["encode"] = median_seconds(lambda: [encode() for _ in range(n)], repeat=5) / n
    per["sign alone"] = median_seconds(lambda: [signer.sign(payload) for _ in range(n)], repeat=5) / n
    per["sign batched"] = median_seconds(lambda: [stream.put(payload) for _ in range(n)], repeat=5) / n
    per["parse"] = median_seconds(lambda: [parse_telemetry(payload) for _ in range(n)], repeat=5) / n
    per["verify alone"] = median_seconds(lambda: [ver.verify(payload, att) for _ in range(n)], repeat=5) / n
    per["gate batched"] = median_seconds(gate_all, repeat=5) / n
    per["refuse unsigned"] = (
        median_seconds(lambda: [ver.verify(payload, None) for _ in range(n)], repeat=5) / n
    )
    try:  # the peer: OpenSSL's Ed25519 on the same bytes (a test extra, not a dependency)
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    except ImportError:
        Ed25519PrivateKey = None
    if Ed25519PrivateKey is not None:
        ossl = Ed25519PrivateKey.generate()
        ossl_pub, ossl_sig = ossl.public_key(), ossl.sign(payload)
        per["sign, OpenSSL"] = median_seconds(lambda: [ossl.sign(payload) for _ in range(n)], repeat=5) / n
        per["verify, OpenSSL"] = (
            median_seconds(lambda: [ossl_pub.verify(ossl_sig, payload) for _ in range(n)], repeat=5) / n
        )
    period = 1 / 238.0
    print(f"per message ({len(payload)} bytes of telemetry), median of 5 batches of {n}:")
    for k, v in per.items():
        print(f"  {k:16s} {fmt(v)}")
    print(
        f"vehicle: batched sign / encode = {per['sign batched'] / per['encode']:.2f}x "
        f"(alone {per['sign alone'] / per['encode']:.2f}x); batched = {per['sign batched'] / period:.2%} of a 238 Hz period"
    )
    print(
        f"tuner:   batched gate / parse = {per['gate batched'] / per['parse']:.2f}x "
        f"(alone {per['verify alone'] / per['parse']:.2f}x); batched = {per['gate batched'] / period:.2%} of a period per stream"
    )
    if "verify, OpenSSL" in per:
        print(
            f"libsodium / OpenSSL: verify {per['verify alone'] / per['verify, OpenSSL']:.2f}x, "
            f"sign {per['sign alone'] / per['sign, OpenSSL']:.2f}x (lower is faster)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

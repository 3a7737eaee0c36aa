"""An independent client written only from the protocol page (../shared/protocol.md, restated in
docs/protocol.md): plain zenoh, json and hashlib, none of eagle_tuner's link or core code. If this
client and our vehicle agree, the contract holds on both sides."""

import hashlib
import json
import threading
import time

import numpy as np
import zenoh
from link_helpers import free_loopback_endpoint, vehicle_node


def canonical_id(gs: dict) -> str:
    body = {k: v for k, v in gs.items() if k not in ("id", "created", "author")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def open_plain(connect: str) -> zenoh.Session:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(cfg)


def ask(s, key, payload=None):
    kw = {"timeout": 2.0}
    if payload is not None:
        kw.update(payload=json.dumps(payload).encode(), encoding="application/json")
    replies = list(s.get(key, **kw))
    assert len(replies) == 1
    r = replies[0]
    return (
        (True, json.loads(r.ok.payload.to_bytes()))
        if r.ok is not None
        else (False, json.loads(r.err.payload.to_bytes()))
    )


def test_an_independent_client_pushes_and_receives_telemetry():
    ep = free_loopback_endpoint()
    with vehicle_node(ep, name="indep-1"):
        s = open_plain(ep)
        try:
            seen = threading.Event()
            alive = []
            s.liveliness().declare_subscriber(
                "eagle/*/alive", lambda smp: (alive.append(str(smp.key_expr)), seen.set()), history=True
            )
            assert seen.wait(5) and "eagle/indep-1/alive" in alive

            ok, info = ask(s, "eagle/indep-1/info")
            assert ok and info["schema"] == "eagle.info/1" and info["vehicle"] == "indep-1"
            fs = info["fs"]

            ok, active = ask(s, "eagle/indep-1/gains")
            assert ok and active["schema"] == "eagle.gains/1" and canonical_id(active) == active["id"]

            # Derive a new set from the active one by hand: a gentler K (0.9 K) is still stabilising
            # on the set's own Ad, Bd.
            new = dict(active, author="independent", created="2026-12-12T11:00:00Z", preset="by-hand")
            Ad, Bd = np.array(new["Ad"]), np.array(new["Bd"])
            new["K"] = (0.9 * np.array(new["K"])).tolist()
            assert max(abs(np.linalg.eigvals(Ad - Bd @ np.array(new["K"])))) < 1
            new["id"] = canonical_id(new)
            assert new["fs"] == fs

            actives = []
            s.declare_subscriber(
                "eagle/indep-1/gains/active", lambda smp: actives.append(json.loads(smp.payload.to_bytes()))
            )
            samples = []
            s.declare_subscriber(
                "eagle/indep-1/telemetry", lambda smp: samples.append(json.loads(smp.payload.to_bytes()))
            )
            # The vehicle knows both subscriptions once telemetry arrives (declared later, on the
            # same link): its gains/active announcement of the push below reaches this session.
            end = time.monotonic() + 10.0
            while not samples and time.monotonic() < end:
                time.sleep(0.02)
            assert samples, "no telemetry reached the independent client"

            ok, ack = ask(s, "eagle/indep-1/gains", new)
            assert ok, ack
            assert ack["schema"] == "eagle.ack/1" and ack["status"] == "applied"
            assert (
                ack["id"] == new["id"]
                and ack["previous_id"] == active["id"]
                and isinstance(ack["t"], (int, float))
            )

            ok, again = ask(s, "eagle/indep-1/gains", new)  # idempotent retry
            assert ok and again["status"] == "applied" and again["id"] == new["id"]

            bad = dict(new, fs=fs / 2)
            bad["id"] = canonical_id(bad)
            ok, rej = ask(s, "eagle/indep-1/gains", bad)
            assert (
                not ok
                and rej["schema"] == "eagle.reject/1"
                and rej["code"] == "rate"
                and rej["id"] == bad["id"]
            )

            tampered = dict(new, K=(0.8 * np.array(active["K"])).tolist())  # content changed, id not
            ok, rej = ask(s, "eagle/indep-1/gains", tampered)
            assert not ok and rej["code"] == "integrity"

            end = time.monotonic() + 10.0  # the announcement of the set, and telemetry since
            while not (actives and actives[-1]["id"] == new["id"] and len(samples) > 50):
                if time.monotonic() > end:
                    break
                time.sleep(0.02)
            assert actives and actives[-1]["id"] == new["id"]
            assert len(samples) > 50
            last = samples[-1]
            for key in (
                "schema",
                "vehicle",
                "seq",
                "t",
                "q",
                "w",
                "n_hat",
                "u",
                "q_ref",
                "gains_id",
                "armed",
                "thrust",
            ):
                assert key in last
            assert last["schema"] == "eagle.telemetry/1" and last["gains_id"] == new["id"]
            assert len(last["q"]) == 4 and len(last["w"]) == 3 and len(last["u"]) == 3
            seqs = [m["seq"] for m in samples]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # one per control sample, no gaps
        finally:
            s.close()

"""How fast can a password be guessed at the lab router? Failed logins per second on loopback.

    python benchmarks/bench_login.py [--attempts 50]

Writes a one-group lab with `eagle-tuner lab init` into a temporary folder, starts `eagle-tuner
router --config` on a loopback port picked at runtime, then makes ``--attempts`` (bounded: at most
500) client-mode logins as ``tuner-g1`` with wrong passwords, one after the other, as a guesser
would. Prints the median time per refused attempt, the rate, a correct login's time for
comparison, and what the rate means for a generated password (link/lab.py: 128 random bits).
Everything binds 127.0.0.1; the router is ended by its pid.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from link_helpers import spawn_cli  # noqa: E402

from eagle_tuner.link.config import LinkConfig, LinkConfigError, free_loopback_endpoint, open_session  # noqa: E402
from eagle_tuner.link.lab import PASSWORD_BYTES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--attempts", type=int, default=50)
    a = ap.parse_args()
    n = max(1, min(a.attempts, 500))
    with tempfile.TemporaryDirectory() as tmp:
        d, ep = Path(tmp) / "lab", free_loopback_endpoint()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "eagle_tuner",
                "lab",
                "init",
                "--groups",
                "g1",
                "--vehicles",
                "g1:v1",
                "-o",
                str(d),
                "--router",
                ep,
            ],
            check=True,
            capture_output=True,
        )
        with spawn_cli("router", "--config", str(d / "router.json5"), ready="router"):
            failed, refused = [], 0
            for i in range(n):
                t0 = time.perf_counter()
                try:
                    open_session(
                        LinkConfig(mode="client", connect=(ep,), user="tuner-g1", password=f"guess-{i:012d}")
                    ).close()
                except LinkConfigError:
                    refused += 1
                failed.append(time.perf_counter() - t0)
            good = []
            for _ in range(5):
                t0 = time.perf_counter()
                open_session(LinkConfig(config_file=str(d / "tuners" / "g1.json5"))).close()
                good.append(time.perf_counter() - t0)
    med = statistics.median(failed)
    rate = 1.0 / med
    bits = 8 * PASSWORD_BYTES
    years = 2 ** (bits - 1) / rate / (365.25 * 86400)
    print(
        f"{refused}/{n} wrong passwords refused; median {med * 1e3:.2f} ms per attempt -> {rate:.0f} guesses/s"
    )
    print(
        f"a correct login: median {statistics.median(good) * 1e3:.2f} ms (ratio failed/correct {med / statistics.median(good):.2f})"
    )
    print(
        f"generated password: {bits} bits; expected guesses 2^{bits - 1}; at {rate:.0f}/s: 10^{math.log10(years):.0f} years"
    )
    return 0 if refused == n else 1


if __name__ == "__main__":
    sys.exit(main())

"""Regenerate the golden recordings the suite replays: `python tests/golden/make_golden.py`.

Run this on purpose only — after a change that is meant to alter what the simulator, the
observation or a controller computes — and commit the new files with that change. Each file
is a real `shoal launch --record` run: lockstep, so its content is a pure function of the
arguments below (apart from wall-clock stamps and receive times).

`protocol_v1/` is not regenerated: it keeps a recording of protocol version 1 as it was recorded,
which replay must go on reading (tests/test_versions.py).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = {
    "lockstep_3fish_classical.mcap": ["--fish", "3", "--policy", "classical", "--steps", "100", "--seed", "3"],
    "lockstep_4fish_default.mcap": [
        "--fish",
        "4",
        "--policy",
        "default",
        "--steps",
        "100",
        "--seed",
        "1",
        "--radius",
        "70",
    ],
}


def main() -> None:
    for name, args in GOLDEN.items():
        path = HERE / name
        path.unlink(missing_ok=True)
        subprocess.run([sys.executable, "-m", "shoal", "launch", *args, "--record", str(path)], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        check = subprocess.run(
            [sys.executable, "-m", "shoal", "replay", "verify", str(path)], capture_output=True, text=True
        )
        print(f"{name}: {path.stat().st_size} bytes; {check.stdout.strip()}")
        if check.returncode != 0:
            sys.exit(f"{name} does not verify: {check.stdout}{check.stderr}")


if __name__ == "__main__":
    main()

"""Regenerate sample_logs/ bit for bit: CASE I and CASE II x 3 trials and one NO-PATH run,
made by `sanav simulate` (simulated clock, seeded), then their golden results.

Size budget: at most 20 MB for all logs. The simulated camera runs at 10 fps (not 30) and
frames are stored at JPEG quality 50: a 30 fps run of CASE I at quality 80 is ~20 MB alone.

    python scripts/make_sample_logs.py          # or: make sample-logs
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "sample_logs"
FPS = "10"
JPEG_QUALITY = 50
# Every other parameter is the default: the tracker's settings are in physical units (seconds,
# noise densities) and hold at 10, 15 and 30 fps (README, "Tracker settings across frame rates").
COMMON = ["--fps", FPS, "--set", f"camera.jpeg_quality={JPEG_QUALITY}", "--quiet"]
RUNS = [
    ("case1", 3, []),
    ("case2", 3, []),
    ("nopath", 1, ["--duration", "3"]),
]


def sanav(*args: str, ok: tuple[int, ...] = (0,)) -> None:
    """Run a sanav command; an exit code outside ``ok`` stops the script."""
    proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli", *args], cwd=ROOT)
    if proc.returncode not in ok:
        raise SystemExit(f"sanav {' '.join(args)}: exit {proc.returncode}")


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for old in OUT.glob("*.mcap"):
        old.unlink()
    for old in OUT.glob("*.golden.json"):
        old.unlink()
    for scenario, trials, extra in RUNS:
        # a no-path run ends with exit 1 by design (README, Exit codes)
        sanav("simulate", "--scenario", scenario, "--trials", str(trials), "--out", str(OUT), *COMMON, *extra,
              ok=(0, 1) if scenario == "nopath" else (0,))
    sanav("check", str(OUT), "--update-golden")
    total = sum(p.stat().st_size for p in OUT.glob("*.mcap"))
    print(f"sample_logs: {total / 1e6:.2f} MB in {len(list(OUT.glob('*.mcap')))} logs")
    return 0 if total <= 20e6 else 1


if __name__ == "__main__":
    sys.exit(main())

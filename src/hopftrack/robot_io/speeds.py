"""Where ``run`` takes the walking speed from: a profile (inline or a file) or stdin.

| `--profile` | meaning |
|---|---|
| `V:S,V:S,...` | hold V m/s for S seconds, in turn; the walk ends after the last |
| a file name | the same pairs, one per line or comma-separated (`#` starts a comment) |
| `-` | one speed per line on stdin, each taking over at once; end of input (or `q`) ends the walk |
"""

from __future__ import annotations

import math
import os
import sys
import threading

from hopftrack.errors import UsageError

MAX_SECONDS = 3600.0


def parse_profile(text: str, speed_range: tuple[float, float]) -> list[tuple[float, float]]:
    """[(speed, seconds), ...] of a ``--profile`` (inline or a file); UsageError naming the bad item."""
    if text != "-" and os.path.isfile(text):
        with open(text, encoding="utf-8") as f:
            body = ",".join(line.split("#")[0].strip() for line in f)
    else:
        body = text
    items = [s.strip() for s in body.replace("\n", ",").split(",") if s.strip()]
    if not items:
        raise UsageError(f"--profile {text!r}: no V:S pairs (speed m/s : seconds)")
    lo, hi = speed_range
    out = []
    for item in items:
        try:
            v, s = (float(x) for x in item.split(":"))
        except ValueError:
            raise UsageError(f"--profile item {item!r}: expected V:S (speed m/s : seconds), e.g. 0.6:10") from None
        if not (math.isfinite(v) and lo - 1e-9 <= v <= hi + 1e-9):
            raise UsageError(f"--profile item {item!r}: speed outside the controller's range {lo:g}-{hi:g} m/s")
        if not (math.isfinite(s) and 0 < s <= MAX_SECONDS):
            raise UsageError(f"--profile item {item!r}: seconds must be in (0, {MAX_SECONDS:g}]")
        out.append((v, s))
    if sum(s for _, s in out) > MAX_SECONDS:
        raise UsageError(f"--profile {text!r}: longer than {MAX_SECONDS:g} s")
    return out


class Profile:
    def __init__(self, pairs):
        self.pairs = list(pairs)

    def at(self, t: float) -> float | None:
        """The target at walk time t, None once the profile is over."""
        for v, s in self.pairs:
            if t < s:
                return v
            t -= s
        return None


class StdinSpeeds:
    """Speeds typed one per line; a bad line is reported on stderr and ignored (the walk goes on)."""

    def __init__(self, speed_range, stream=None):
        self.v, self.ended, self.range = speed_range[0], False, speed_range
        self.stream = stream or sys.stdin
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        lo, hi = self.range
        for line in self.stream:
            line = line.strip()
            if line in ("q", "quit"):
                break
            try:
                v = float(line)
            except ValueError:
                v = float("nan")
            if math.isfinite(v) and lo <= v <= hi:
                self.v = v
            elif line:
                print(f"run: ignored speed {line!r} (give a number in {lo:g}-{hi:g} m/s, or q)", file=sys.stderr)
        self.ended = True

    def at(self, t: float) -> float | None:
        return None if self.ended else self.v

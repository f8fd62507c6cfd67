"""Write ``wavy-part.csv``: the height field of the ``polish-heightfield-ur5`` example.

A part 0.5 m square, sampled every 10 mm as a scanner resampled onto a grid would give:
a 4-mm wave along u (wavelength 0.2 m, a crest at u = 0, slopes up to 7 deg) over a 2-mm wave across
(wavelength 0.3 m). Columns u, v, height [m]; run it from this folder.
"""

from __future__ import annotations

import csv
import math

STEP = 0.01  # grid spacing [m]
HALF = 0.25  # half the side [m]


def height(u: float, v: float) -> float:
    """The part's height [m] at (u, v) [m], along the outward normal."""
    return 0.004 * math.cos(2.0 * math.pi * u / 0.2) + 0.002 * math.cos(2.0 * math.pi * v / 0.3)


def main() -> None:
    n = round(2 * HALF / STEP) + 1
    grid = [-HALF + i * STEP for i in range(n)]
    with open("wavy-part.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["u", "v", "height"])
        for u in grid:
            for v in grid:
                writer.writerow([f"{u:.4f}", f"{v:.4f}", f"{height(u, v):.6f}"])


if __name__ == "__main__":
    main()

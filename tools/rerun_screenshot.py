"""A screenshot of a cmffc recording in the rerun viewer, taken headless (docs figures).

    python tools/rerun_screenshot.py RECORDING.rrd OUT.png [--time 3.5]

Runs ``rerun --headless`` (a software Vulkan driver will do: Debian's
mesa-vulkan-drivers), opens the file, pauses at ``--time`` seconds and saves the window.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import rerun as rr


def main() -> None:
    """Take the screenshot the command line asks for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording")
    parser.add_argument("out")
    parser.add_argument("--time", type=float, default=3.5, help="the moment to show [s]")
    parser.add_argument("--size", default="1400x800", help="window size in points")
    args = parser.parse_args()
    os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
    viewer = rr.Viewer.spawn(
        headless=True,
        port=9877,
        hide_welcome_screen=True,
        executable_path=str(Path(sys.executable).with_name("rerun")),
        extra_args=["--renderer", "vulkan", "--window-size", args.size],
    )
    try:
        viewer.open(Path(args.recording).resolve().as_uri())
        viewer.set_time("time", duration=args.time, play_state="paused")
        time.sleep(3.0)  # let the software renderer draw the paused frame
        viewer.save_screenshot(str(Path(args.out).resolve()))
    finally:
        viewer.quit()


if __name__ == "__main__":
    main()

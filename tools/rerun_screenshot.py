"""A screenshot of a cmffc recording or MCAP log in the rerun viewer, taken headless (docs figures).

    python tools/rerun_screenshot.py RECORDING.rrd OUT.png [--time 3.5]
    python tools/rerun_screenshot.py RUN.mcap OUT.png [--time 6.0]

Runs ``rerun --headless`` (a software Vulkan driver will do: Debian's
mesa-vulkan-drivers), opens the file, pauses at ``--time`` seconds and saves the window.

An MCAP file is read by rerun's own MCAP importer (ROS 2 messages decoded from their
``ros2msg`` schemas), not by cmffc. The viewer lays out a ROS 2 log's joint states by
itself; of its three plots, the efforts (which cmffc's logs leave empty) are turned into
the contact wrench's plot and the velocities into a table of ``/cmffc/status``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import rerun as rr

#: What the viewer's own views of a ROS 2 log are turned into: origin -> (origin, title, class).
MCAP_VIEWS = {
    "/joint_states/effort": (
        "/cmffc/contact_wrench",
        "/cmffc/contact_wrench [N, N·m], base frame",
        None,
    ),
    "/joint_states/velocity": ("/cmffc/status", "/cmffc/status (DiagnosticStatus)", "Dataframe"),
    "/joint_states/position": ("/joint_states/position", "/joint_states position [rad]", None),
}


def _mcap_views(viewer: Any, store: str) -> None:
    """Point the viewer's own views of a ROS 2 log at cmffc's topics."""
    changes: dict[str, Any] = {}
    for path, archetypes in viewer.get_blueprint().blueprint.items():
        view = archetypes.get("ViewBlueprint")
        if view is None or view.get("space_origin") not in MCAP_VIEWS:
            continue
        origin, title, kind = MCAP_VIEWS[view["space_origin"]]
        change: dict[str, Any] = {"space_origin": origin, "display_name": title}
        if kind is not None:
            change["class_identifier"] = kind
        changes[path] = {"ViewBlueprint": change}
    viewer.set_blueprint(changes, store_id=store, mode="partial")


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
        opened = viewer.open(Path(args.recording).resolve().as_uri())
        if args.recording.endswith(".mcap"):
            time.sleep(2.0)  # let the importer read the file and lay out its views
            store = opened.store_ids[0]
            _mcap_views(viewer, store)
            # MCAP times are timestamps: the run's own seconds from 1970-01-01
            viewer.set_time(
                "message_log_time", timestamp=args.time, play_state="paused", recording=store
            )
        else:
            viewer.set_time("time", duration=args.time, play_state="paused")
        time.sleep(3.0)  # let the software renderer draw the paused frame
        viewer.save_screenshot(str(Path(args.out).resolve()))
    finally:
        viewer.quit()


if __name__ == "__main__":
    main()

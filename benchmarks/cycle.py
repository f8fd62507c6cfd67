"""The driver cycle's own computation, without sockets: µs per datagram, and its parts.

    python benchmarks/cycle.py --interface egm --seconds 10
    python benchmarks/cycle.py --interface rsi --seconds 10
    python benchmarks/cycle.py --interface ur --cycle 2 --seconds 10

Records the datagrams a lock-step session gets from the emulated robot (``cmffc
emulate-rsi``/``emulate-egm``/``emulate-ur`` in its own process, the cmffc-critical
press; for UR the RTDE data packages' payloads), then feeds
them again, in the same order, to a fresh cycle of the same scenario in this process and
times each call: decode, controller step, correction, log and encode, the whole
``cycle(datagram)`` that `cmffc.drivers.udp.UdpSession` runs between receiving a packet and
sending its answer. The replayed answers must equal the recorded ones (checked: the cycle
is a pure function of its datagrams). Prints the median and tail of the whole call and
the median of its parts (the parts are timed in a second pass with wrappers, which add
their own cost). The soak (``benchmarks/soak.py``) measures the same call on a real clock
with the kernel and the scheduler in it. Not a test.

``--pause MS [--pause-by sleep|spin]`` waits between the calls as a live session waits
for its next packet (``--pause 1.8`` at a 2-ms cycle): the call then finds its caches as a
live cycle does, which is what separates a soak's response time from the replay's.

    python benchmarks/cycle.py --interface rsi --against c675e74 --turns 10

``--against REV`` replays the same recording on a git revision too (a temporary worktree,
its ``src`` on ``PYTHONPATH``), beside this version: two worker processes, each with its
version loaded, take turns replay by replay (a replay lasts a fraction of a second), so
that both see the same state of a machine whose speed changes by half within a minute.
Each worker checks its own replays against each other (the cycle is a pure function of
its datagrams) and counts the answers that differ from this version's recording (rounding
in the sixth decimal of a changed version shows there).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import pickle
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from cmffc.cli.session import correction_limits, scenario_at
from cmffc.drivers.cycle import CycleSettings, RobotCycle

CLI = [sys.executable, "-m", "cmffc.cli"]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cli_defaults(interface: str) -> argparse.Namespace:
    """The command line's defaults of ``cmffc rsi|egm|ur`` (the correction limits)."""
    from cmffc.cli.main import _build_parser

    extra = ["--host", UR_HOST] if interface == "ur" else []
    return _build_parser().parse_args([interface, "cmffc-critical", *extra])


#: The RTDE recipes of the recorded UR session (a replay's cycle takes the same ones).
_UR_RECIPES: list[Any] = []
UR_HOST = "127.0.0.78"  # a loopback address of its own: the RTDE ports are fixed


def make_cycle(interface: str, cycle_s: float, ur_kind: type | None = None) -> RobotCycle:
    """A fresh cycle for the cmffc-critical press, as ``cmffc rsi|egm|ur`` make it."""
    built = scenario_at("cmffc-critical", cycle_s)
    limits = correction_limits(_cli_defaults(interface), cycle_s)
    if interface == "ur":
        from cmffc.drivers.ur.client import UrCycle, UrForce

        settings = CycleSettings(cycle_s, "pose", limits, lockstep=True)
        output, inputs = _UR_RECIPES
        kind = ur_kind or UrCycle
        return kind(
            built.controller, built.robot, built.q0, settings, UrForce("base"), output,
            inputs, lambda: built.supervisor.normal, None, built.target_sink,
        )  # fmt: skip
    if interface == "egm":
        from cmffc.drivers.egm.client import EgmCycle, EgmForce

        settings = CycleSettings(cycle_s, "pose", limits, lockstep=True)
        return EgmCycle(
            built.controller, built.robot, built.q0, settings, EgmForce(),
            lambda: built.supervisor.normal, None, built.target_sink,
        )  # fmt: skip
    from cmffc.cli.rsi import _shipped_config
    from cmffc.drivers.rsi.client import ClientSettings, RsiCycle
    from cmffc.drivers.rsi.config import load_config
    from cmffc.drivers.rsi.force import TagForce

    config = load_config(_shipped_config())
    settings = ClientSettings(cycle_s, "absolute", limits, lockstep=True)
    return RsiCycle(
        built.controller, built.robot, built.q0, config, settings,
        TagForce(config, _cli_defaults("rsi").force_tag, "base"),
        lambda: built.supervisor.normal, None,
        built.target_sink,
    )  # fmt: skip


def record_ur(cycle_ms: int, seconds: float) -> tuple[list[bytes], list[bytes]]:
    """The data packages' payloads (and answers) of a lock-step RTDE session."""
    from cmffc.drivers.ur.client import RtdeSession, UrCycle

    frequency = round(1000 / cycle_ms)
    received: list[bytes] = []
    answers: list[bytes] = []

    class Recording(UrCycle):
        def __call__(self, payload: bytes) -> bytes | None:
            answer = super().__call__(payload)
            received.append(payload)
            answers.append(b"" if answer is None else answer)
            return answer

    def make(output: Any, inputs: Any) -> UrCycle:
        _UR_RECIPES[:] = [output, inputs]
        return cast(UrCycle, make_cycle("ur", cycle_ms / 1000, Recording))

    emulator = subprocess.Popen(
        [*CLI, "emulate-ur", "--scenario", "cmffc-critical", "--lockstep", "--host", UR_HOST,
         "--frequency", str(frequency), "--duration", str(seconds)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        cycle_s = cycle_ms / 1000
        limits = correction_limits(_cli_defaults("ur"), cycle_s)
        settings = CycleSettings(cycle_s, "pose", limits, lockstep=True, wait_first=60.0)
        RtdeSession(UR_HOST, float(frequency), make, settings).run()
    finally:
        out, _ = emulator.communicate(timeout=60)
    if emulator.returncode != 0:
        raise SystemExit(f"the emulator failed:\n{out}")
    return received, answers


def record(interface: str, cycle_ms: int, seconds: float) -> tuple[list[bytes], list[bytes]]:
    """The datagrams (and answers) of a lock-step session against the emulator."""
    if interface == "ur":
        return record_ur(cycle_ms, seconds)
    cycle = make_cycle(interface, cycle_ms / 1000)
    port = _free_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(120.0)
    received: list[bytes] = []
    answers: list[bytes] = []
    command = "emulate-egm" if interface == "egm" else "emulate-rsi"
    emulator = subprocess.Popen(
        [*CLI, command, "--scenario", "cmffc-critical", "--lockstep", "--target",
         f"127.0.0.1:{port}", "--duration", str(seconds), "--cycle", str(cycle_ms),
         "--timeout", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                break
            sock.settimeout(2.0)
            answer = cycle(data)
            received.append(data)
            answers.append(b"" if answer is None else answer)
            if answer is not None:
                sock.sendto(answer, addr)
    finally:
        sock.close()
        out, _ = emulator.communicate(timeout=60)
    if emulator.returncode != 0:
        raise SystemExit(f"the emulator failed:\n{out}")
    return received, answers


def replay(
    interface: str,
    cycle_ms: int,
    datagrams: list[bytes],
    answers: list[bytes],
    sent_out: list[bytes] | None = None,
    pause: float = 0.0,
    pause_by: str = "sleep",
) -> np.ndarray:
    """Feed the datagrams to a fresh cycle; the time of each call [µs].

    An answer that differs from the recorded one stops the benchmark, unless ``sent_out``
    is given: then the answers are appended to it for the caller to judge. ``pause`` [s] between
    calls, slept or spun in a loop on the clock (``pause_by``), leaves the cycle's caches
    as a live session's wait for the next packet does.
    """
    cycle = make_cycle(interface, cycle_ms / 1000)
    times = np.empty(len(datagrams))
    sent: list[bytes] = []
    clock = time.perf_counter
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for i, data in enumerate(datagrams):
            if pause > 0.0 and pause_by == "sleep":
                time.sleep(pause)
            elif pause > 0.0:
                end = clock() + pause
                while clock() < end:
                    pass
            t0 = time.perf_counter_ns()
            answer = cycle(data)
            times[i] = (time.perf_counter_ns() - t0) * 1e-3
            sent.append(b"" if answer is None else answer)
    finally:
        gc.unfreeze()
        gc.enable()
    if sent_out is not None:
        sent_out.extend(sent)
        return times
    for i, (got, wanted) in enumerate(zip(sent, answers, strict=True)):
        if got != wanted:
            raise SystemExit(f"datagram {i}: the replayed answer differs from the recorded one")
    return times


def serve(recording: Path) -> None:
    """A worker of ``--against``: one replay per line read, its result as a JSON line."""
    with recording.open("rb") as f:
        interface, cycle_ms, datagrams, answers, recipes = pickle.load(f)
    if recipes:
        from cmffc.drivers.ur.rtde import Recipe

        _UR_RECIPES[:] = [Recipe(*recipe) for recipe in recipes]
    first: list[bytes] | None = None
    for _ in sys.stdin:
        sent: list[bytes] = []
        times = replay(interface, cycle_ms, datagrams, answers, sent)
        # the replays of one version must agree with each other whatever the recording says
        consistent = first is None or sent == first
        first = sent if first is None else first
        differing = sum(got != wanted for got, wanted in zip(sent, answers, strict=True))
        p50, p99 = np.percentile(times, [50, 99])
        print(json.dumps({"median": p50, "p99": p99, "differing": differing,
                          "consistent": consistent}), flush=True)  # fmt: skip


def against(
    interface: str, cycle_ms: int, datagrams: list[bytes], answers: list[bytes], rev: str,
    turns: int,
) -> None:  # fmt: skip
    """Replays of a revision and of this version in turns, each in its own worker."""
    root = Path(__file__).resolve().parent.parent
    scratch = Path(tempfile.mkdtemp())
    tree, recording = scratch / "tree", scratch / "recording.pickle"
    with recording.open("wb") as f:
        recipes = [(r.id, r.names, r.types) for r in _UR_RECIPES]  # (a struct does not pickle)
        pickle.dump((interface, cycle_ms, datagrams, answers, recipes), f)
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev],
                   check=True, capture_output=True)  # fmt: skip
    versions = {rev[:9]: tree / "src", "this": root / "src"}
    workers: dict[str, subprocess.Popen[str]] = {}
    for label, src in versions.items():
        workers[label] = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(recording)],
            env={**os.environ, "PYTHONPATH": str(src)}, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
    seen: dict[str, list[dict[str, Any]]] = {label: [] for label in workers}
    try:
        for _ in range(turns):
            for label, worker in workers.items():
                assert worker.stdin is not None
                assert worker.stdout is not None
                worker.stdin.write("replay\n")
                worker.stdin.flush()
                line = worker.stdout.readline()
                if not line:
                    raise SystemExit(f"the worker of {label} stopped (see its error above)")
                seen[label].append(json.loads(line))
    finally:
        for worker in workers.values():
            if worker.stdin is not None:
                worker.stdin.close()
            worker.wait(timeout=60)
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)],
                       check=False, capture_output=True)  # fmt: skip
    print(f"  {turns} replays each, in turns (medians of the replays' medians and p99s):")
    for label, results in seen.items():
        medians = [r["median"] for r in results]
        name = "this version" if label == "this" else label
        print(
            f"    {name:<14} cycle(datagram) median {np.median(medians):.1f} us "
            f"(replays {min(medians):.1f}-{max(medians):.1f}), "
            f"p99 {np.median([r['p99'] for r in results]):.1f} us; answers differing from "
            f"this version's recording: {results[0]['differing']}; replays consistent: "
            f"{all(r['consistent'] for r in results)}"
        )
    ratios = [b["median"] / a["median"] for a, b in zip(*seen.values(), strict=True)]
    print(f"    ratio this / {rev[:9]}, per turn: median {np.median(ratios):.3f} "
          f"({min(ratios):.3f}-{max(ratios):.3f})")  # fmt: skip


def _timed(owner: Any, name: str, into: dict[str, list[float]], label: str) -> None:
    function: Callable[..., Any] = getattr(owner, name)
    into[label] = []

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter_ns()
        try:
            return function(*args, **kwargs)
        finally:
            into[label].append((time.perf_counter_ns() - t0) * 1e-3)

    setattr(owner, name, wrapper)


def parts(interface: str, cycle_ms: int, datagrams: list[bytes]) -> dict[str, list[float]]:
    """The time of the cycle's parts [µs] per call, with wrappers around them."""
    cycle = make_cycle(interface, cycle_ms / 1000)
    into: dict[str, list[float]] = {}
    _timed(cycle.controller, "step", into, "controller step (guard, CMFFC, policy)")
    _timed(cycle, "_correction", into, "correction (limits, pose)")
    _timed(cycle, "_velocity", into, "joint velocity")
    _timed(cycle, "step", into, "shared step (velocity+controller+correction+log)")
    _timed(cycle.force, "read", into, "force reading")
    for data in datagrams:
        cycle(data)
    return into


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interface", choices=["rsi", "egm", "ur"], default="egm")
    parser.add_argument("--cycle", type=int, default=4, help="cycle [ms]")
    parser.add_argument("--seconds", type=float, default=10.0, help="session length [s]")
    parser.add_argument("--turns", type=int, default=3, help="replays of the recording")
    parser.add_argument("--against", metavar="REV", help="a git revision replayed beside")
    parser.add_argument(
        "--pause", type=float, default=0.0, metavar="MS", help="a pause between calls [ms]"
    )
    parser.add_argument("--pause-by", choices=["sleep", "spin"], default="sleep")
    parser.add_argument("--serve", type=Path, help=argparse.SUPPRESS)  # a worker of --against
    args = parser.parse_args()
    if args.serve is not None:
        serve(args.serve)
        return
    datagrams, answers = record(args.interface, args.cycle, args.seconds)
    print(f"{args.interface} at {args.cycle} ms: {len(datagrams)} datagrams recorded")
    if args.against:
        against(args.interface, args.cycle, datagrams, answers, args.against, args.turns)
        return
    pause = args.pause * 1e-3
    runs = [
        replay(args.interface, args.cycle, datagrams, answers, None, pause, args.pause_by)
        for _ in range(args.turns)
    ]
    for turn, times in enumerate(runs, 1):
        p50, p99, p999 = np.percentile(times, [50, 99, 99.9])
        print(
            f"  replay {turn}: cycle(datagram) median {p50:.1f} us, p99 {p99:.1f} us, "
            f"p99.9 {p999:.1f} us, max {times.max():.1f} us"
        )
    print("  parts (second pass, wrapped; medians):")
    for label, values in parts(args.interface, args.cycle, datagrams).items():
        print(f"    {label:<52} {np.median(values):7.1f} us")
    whole = np.median(np.concatenate(runs))
    print(f"  whole call, all replays: median {whole:.1f} us")


if __name__ == "__main__":
    threading.current_thread().name = "cycle-benchmark"
    main()

"""Real-time soak of a robot driver against its emulator over loopback; prints a summary.

    python benchmarks/soak.py --interface rsi --cycle 4 --minutes 10 --realtime
    python benchmarks/soak.py --interface egm --cycle 4 --minutes 10 --realtime --busy
    python benchmarks/soak.py --interface egm --cycle 4 --minutes 10 --realtime --echo
    python benchmarks/soak.py --interface ros2 --cycle 2 --minutes 10 --realtime [--echo]

Starts the client (``cmffc rsi`` or ``cmffc egm``) and the emulated robot
(``cmffc emulate-rsi``/``emulate-egm``) as separate processes, each on its own core, for
a scenario long enough to keep pressing (cmffc-critical with the duration stretched),
and prints both sides' counts, the late answers per 10,000 cycles and the client's
response-time percentiles.

``--echo`` puts a bare echo in the client's place: a process that answers each packet
with a fixed, well-formed answer (the start pose) and does nothing else, under the same
``--realtime`` settings (for UR, an RTDE session of cmffc's whose cycle decodes the
package and answers the counter and the start pose). Its response times and late answers
are the floor of the machine and the emulator (kernel, scheduler, Python's socket calls):
how far the driver is from it is the driver's part. For ROS 2 the echo is a bare rclpy
node that answers each joint state with its positions on the command topic; the emulator
then prints the DDS round trip (state published -> command received) percentiles.
``--busy`` keeps both cores busy with one spinning process each (normal priority) during
the soak. Not a test.
"""

from __future__ import annotations

import argparse
import re
import socket
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.scenario import cases as paper

CLI = [sys.executable, "-m", "cmffc.cli"]
UR_HOST = "127.0.0.77"  # a loopback address of its own: the RTDE ports are fixed


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def echo(interface: str, port: int, seconds: float, realtime: bool, cpu: int) -> None:
    """Answer every packet at once with a fixed answer; print response percentiles."""
    import gc

    from cmffc.drivers.realtime import enter_realtime

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    if interface == "egm":
        from cmffc.drivers.egm.client import pose_to_egm
        from cmffc.drivers.egm.messages import MESSAGES, EgmSensor
        from cmffc.scenario import build

        built = build(paper.scenario("cmffc-critical"))
        answer = EgmSensor()
        answer.header.mtype = MESSAGES["EgmHeader"].MessageType.Value("MSGTYPE_CORRECTION")
        pose_to_egm(built.robot.pose(built.q0), answer.planned.cartesian)
        fixed = answer.SerializeToString()

        def reply(data: bytes) -> bytes:
            return fixed

    else:
        pattern = re.compile(rb"<IPOC>(\d+)</IPOC>")
        head = (
            b'<Sen Type="ImFree"><RKorr X="0.0000" Y="0.0000" Z="0.0000" A="0.0000" '
            b'B="0.0000" C="0.0000"/><IPOC>'
        )

        def reply(data: bytes) -> bytes:
            found = pattern.search(data)
            return head + (found.group(1) if found else b"0") + b"</IPOC></Sen>"

    for warning in enter_realtime(cpu) if realtime else []:
        print(f"echo: warning: {warning}", flush=True)
    times = np.zeros(int(seconds * 1000) + 10_000)
    count = 0
    print("echo: listening", flush=True)
    gc.collect()
    gc.freeze()
    gc.disable()
    sock.settimeout(30.0)
    try:
        while True:
            data, addr = sock.recvfrom(65535)
            t0 = time.perf_counter_ns()
            sock.sendto(reply(data), addr)
            if count < times.size:
                times[count] = (time.perf_counter_ns() - t0) / 1000.0
                count += 1
            sock.settimeout(2.0)
    except TimeoutError:
        pass
    v = times[:count]
    p = np.percentile(v, [50, 99, 99.9]) if count else [np.nan] * 3
    print(
        f"echo: response time: median {p[0]:.0f} us, p99 {p[1]:.0f} us, p99.9 {p[2]:.0f} us, "
        f"max {v.max() if count else float('nan'):.0f} us over {count} cycles"
    )


def ur_echo(cycle_ms: int, realtime: bool, cpu: int, spin: float | None) -> None:
    """The UR floor: an RTDE session whose cycle only decodes and answers; prints its times.

    The session is `cmffc ur`'s own (`RtdeSession`: set-up, the servo program, the
    polling receive, the same ``--spin``), but each data package's answer is the counter
    and the start pose, packed at once: what is left of the response is the RTDE
    protocol's decoding and packing, the sockets and the scheduler, without the
    controller's step.
    """
    from cmffc.cli.main import _build_parser
    from cmffc.cli.session import scenario_at, session_settings
    from cmffc.drivers.realtime import enter_realtime
    from cmffc.drivers.ur.client import RtdeSession, UrCycle, UrForce
    from cmffc.drivers.ur.program import RUNTIME_PLAYING

    spun = [] if spin is None else ["--spin", str(spin)]
    args = _build_parser().parse_args(["ur", "cmffc-critical", "--host", UR_HOST, *spun])
    cycle_s = cycle_ms / 1000
    built = scenario_at("cmffc-critical", cycle_s)
    settings = session_settings(args, cycle_s, "pose")

    class Echo(UrCycle):
        def __call__(self, payload: bytes) -> bytes | None:
            state = self.output.unpack(payload)
            if int(state["runtime_state"]) != RUNTIME_PLAYING:
                if self.started:
                    self.program_ended = "the program stopped"
                    return None
                return self.answer(0, self.start_pose)
            self.started = True
            self.report.heard = True
            self.report.cycles += 1
            self.counter += 1
            return self.answer(self.counter, self.start_pose)

    def make(output: Any, inputs: Any) -> UrCycle:
        return Echo(
            built.controller, built.robot, built.q0, settings, UrForce("base"), output,
            inputs,
        )  # fmt: skip

    for warning in enter_realtime(cpu) if realtime else []:
        print(f"echo: warning: {warning}", flush=True)
    report = RtdeSession(UR_HOST, round(1000 / cycle_ms), make, settings).run()
    v = report.times.values[: report.times.count] if report.times.count else np.array([np.nan])
    p = np.percentile(v, [50, 99, 99.9])
    print(
        f"echo: response time: median {p[0]:.0f} us, p99 {p[1]:.0f} us, p99.9 {p[2]:.0f} us, "
        f"max {np.max(v):.0f} us over {report.times.count} cycles; {report.stopped}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interface", choices=["rsi", "egm", "ur", "ros2"], default="rsi")
    parser.add_argument("--cycle", type=int, default=4, help="cycle [ms]")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--realtime", action="store_true", help="both sides with --realtime")
    parser.add_argument("--busy", action="store_true", help="keep both cores busy meanwhile")
    parser.add_argument("--echo", action="store_true", help="a bare echo as the client")
    parser.add_argument(
        "--spin", type=float, default=None, metavar="MS", help="the client's --spin [ms]"
    )
    parser.add_argument(
        "--mode", choices=["absolute", "relative"], default="absolute", help="RSI corrections"
    )
    parser.add_argument("--echo-server", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    seconds = args.minutes * 60.0
    if args.echo_server:
        if args.interface == "ur":
            ur_echo(args.cycle, args.realtime, 1, args.spin)
        elif args.interface == "ros2":
            ros2_echo(args.realtime, 1)
        else:
            echo(args.interface, args.port, seconds, args.realtime, 1)
        return
    rt = ["--realtime"] if args.realtime else []
    busy = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)
    ] if args.busy else []  # fmt: skip
    before = _cpu_times()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            scenario = Path(tmp) / "long.toml"
            scenario.write_text(
                paper.scenario_text("cmffc-critical").replace(
                    "duration = 5.0 ", f"duration = {seconds + 5:.1f} "
                )
            )
            if args.interface == "ur":
                robot, first, out = _ur_soak(args, scenario, seconds, rt)
            elif args.interface == "ros2":
                robot, first, out = _ros2_soak(args, scenario, seconds, rt)
            else:
                robot, first, out = _udp_soak(args, scenario, seconds, rt)
    finally:
        for p in busy:
            p.kill()
    _print(args, robot, first, out)
    print(_steal(before, _cpu_times()))


def _ur_soak(
    args: argparse.Namespace, scenario: Path, seconds: float, rt: list[str]
) -> tuple[subprocess.CompletedProcess[str], str, str]:
    """The UR soak: the emulated controller serves RTDE, ``cmffc ur`` connects to it."""
    host = UR_HOST
    frequency = str(round(1000 / args.cycle))
    robot = subprocess.Popen(
        [*CLI, "emulate-ur", "--scenario", str(scenario), "--host", host, "--frequency",
         frequency, "--duration", str(seconds), "--cpu", "0", *rt],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert robot.stdout is not None
    ready = robot.stdout.readline()
    while "RTDE on" not in ready:
        line = robot.stdout.readline()
        if not line:
            break
        ready += line
    client_cmd = [*CLI, "ur", str(scenario), "--host", host, "--frequency", frequency,
                  "--cpu", "1", *rt]  # fmt: skip
    if args.echo:
        client_cmd = [sys.executable, __file__, "--echo-server", "--interface", "ur",
                      "--cycle", str(args.cycle), *rt]  # fmt: skip
    if args.spin is not None:
        client_cmd += ["--spin", str(args.spin)]
    client = subprocess.Popen(client_cmd, stdout=subprocess.PIPE, text=True)
    robot_out, robot_err = robot.communicate()
    out, _ = client.communicate(timeout=120)
    done = subprocess.CompletedProcess(robot.args, robot.returncode, ready + robot_out, robot_err)
    return done, "", out


def ros2_echo(realtime: bool, cpu: int) -> None:
    """A bare rclpy node: each joint state's positions straight back as the command."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from cmffc.cli.session import pin_cpu
    from cmffc.drivers.realtime import enter_realtime

    if realtime:
        for warning in enter_realtime(cpu):
            print(f"echo: warning: {warning}", flush=True)
    else:
        pin_cpu(cpu)
    rclpy.init()
    node = rclpy.create_node("echo")
    pub = node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
    heard = [0.0]

    def answer(message: JointState) -> None:
        out = Float64MultiArray()
        out.data = list(message.position)
        pub.publish(out)
        heard[0] = time.perf_counter()

    node.create_subscription(JointState, "/joint_states", answer, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.perf_counter()
    while True:
        executor.spin_once(timeout_sec=0.01)
        now = time.perf_counter()
        if (heard[0] and now - heard[0] > 2.0) or (not heard[0] and now - start > 120.0):
            break
    print("echo: done", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def _ros2_soak(
    args: argparse.Namespace, scenario: Path, seconds: float, rt: list[str]
) -> tuple[subprocess.CompletedProcess[str], str, str]:
    """The ROS 2 soak: ``cmffc ros2`` (or the echo) and ``cmffc emulate-ros2`` over DDS."""
    import os
    import random

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randrange(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
    rate = str(round(1000 / args.cycle))
    if args.echo:
        client_cmd = [sys.executable, __file__, "--echo-server", "--interface", "ros2", *rt]
    else:
        client_cmd = [*CLI, "ros2", str(scenario), "--rate", rate, "--cpu", "1",
                      "--stop-after", "2", *rt]  # fmt: skip
    client = subprocess.Popen(client_cmd, stdout=subprocess.PIPE, text=True, env=env)
    robot = subprocess.run(
        [*CLI, "emulate-ros2", "--scenario", str(scenario), "--rate", rate, "--duration",
         str(seconds), "--cpu", "0", "--wait", "120", *rt],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    out, _ = client.communicate(timeout=120)
    return robot, "", out


def _udp_soak(
    args: argparse.Namespace, scenario: Path, seconds: float, rt: list[str]
) -> tuple[subprocess.CompletedProcess[str], str, str]:
    """An RSI or EGM soak: the client listens, the emulated robot sends to it."""
    port = _free_port()
    if args.interface == "rsi":
        config = str(resources.files("cmffc.drivers.rsi") / "data" / "cmffc_EthernetConfig.xml")
        common = ["--config", config, "--cycle", str(args.cycle), "--mode", args.mode]
    else:
        common = ["--cycle", str(args.cycle)]
    if args.echo:
        client_cmd = [sys.executable, __file__, "--echo-server", "--interface",
                      args.interface, "--port", str(port), "--minutes",
                      str(args.minutes), *rt]  # fmt: skip
    else:
        client_cmd = [*CLI, args.interface, str(scenario), *common, "--listen",
                      f"127.0.0.1:{port}", "--cpu", "1", *rt]  # fmt: skip
        if args.spin is not None:
            client_cmd += ["--spin", str(args.spin)]
    client = subprocess.Popen(client_cmd, stdout=subprocess.PIPE, text=True)
    assert client.stdout is not None
    first = client.stdout.readline()  # printed once the socket is bound
    while "listening" not in first:  # warnings (--realtime) come before it
        line = client.stdout.readline()
        if not line:
            break
        first += line
    robot = subprocess.run(
        [*CLI, f"emulate-{args.interface}", "--scenario", str(scenario), *common,
         "--target", f"127.0.0.1:{port}", "--duration", str(seconds), "--cpu", "0",
         *rt],
        capture_output=True, text=True,
    )  # fmt: skip
    out, _ = client.communicate(timeout=120)
    return robot, first, out


def _cpu_times() -> list[int]:
    """The machine's CPU time counters (/proc/stat's first line, in ticks); [] elsewhere."""
    try:
        with open("/proc/stat") as f:
            return [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return []


def _steal(before: list[int], after: list[int]) -> str:
    """The share of the cores' time the hypervisor took during the soak ("steal")."""
    if len(before) < 8 or len(after) < 8:
        return "steal time: not known here"
    spent = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(spent[:8])  # user nice system idle iowait irq softirq steal
    return f"steal time: {100 * spent[7] / max(total, 1):.2f} % of the cores during the soak"


def _print(
    args: argparse.Namespace, robot: subprocess.CompletedProcess[str], first: str, out: str
) -> None:
    late = re.search(r"cycles (\d+), late (\d+)", robot.stdout)
    bare = {"ur": "bare RTDE echo", "ros2": "bare rclpy echo"}
    what = bare.get(args.interface, "bare UDP echo") if args.echo else f"cmffc {args.interface}"
    print(
        f"{args.interface.upper()} soak: {what}, {args.cycle} ms cycle, {args.minutes:g} min"
        + (f", {args.mode} corrections" if args.interface == "rsi" else "")
        + (", --realtime" if args.realtime else "")
        + (f", client --spin {args.spin:g}" if args.spin is not None else "")
        + (", both cores busy" if args.busy else ", idle machine")
    )
    if late:
        cycles, count = int(late.group(1)), int(late.group(2))
        print(f"late answers: {count} of {cycles} ({1e4 * count / max(cycles, 1):.2f} per 10,000)")
    print(robot.stdout.strip())
    if robot.returncode != 0:
        print(robot.stderr.strip()[-2000:])
    print((first + out).strip())


if __name__ == "__main__":
    main()

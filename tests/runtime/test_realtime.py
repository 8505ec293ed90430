"""The rig in real time: ``hil-fdi demo`` at the paper preset's 1 ms over a kernel bus.

Every node is an OS process (the FCC, the ECU simulator, three gateways, and the demo watching
the bus) on python-can's ``udp_multicast`` interface, inside a network namespace this test
makes (``unshare -n``: ``lo`` up, IPv4 multicast routed to it), so nothing leaves that
namespace's loopback. The verdicts are decoded from the demo's bus log with cantools and the DBC,
never with the project's codec. Run with ``pytest -m realtime``; ``scripts/test`` runs them in
their own stage, on a quiet machine. Without namespaces they skip with what is missing, and
under ``CI=true`` that is a failure.
"""

from __future__ import annotations

import functools
import itertools
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from gateway.bus.codec import default_dbc_path
from gateway.cli import main
from gateway.store.config import load_scenario, preset_path
from gateway.workflows import DEMO_SCENARIO

pytestmark = pytest.mark.realtime

GROUP = "239.74.163.2"  # IPv4 multicast (IPv6 multicast does not route on lo here)
PERIOD = 0.001
STATE = {0: "OK", 1: "FAULT", 2: "COMM_LOST", 3: "NOT_READY", 4: "DATA_INVALID", 7: "-"}
NETNS = 'ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec "$@"'


def _namespace_problem() -> str | None:
    for tool in ("unshare", "ip", "nsenter"):
        if shutil.which(tool) is None:
            return f"{tool} (util-linux / iproute2) is not installed"
    probe = subprocess.run(
        ["unshare", "-n", "bash", "-c", NETNS, "netns", "true"],
        check=False,
        capture_output=True,
        text=True,
    )
    if probe.returncode != 0:
        return f"cannot make a network namespace (unshare -n, as root): {probe.stderr.strip()}"
    return None


@pytest.fixture(scope="module")
def netns() -> None:
    problem = _namespace_problem()
    if problem is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"the real-time tests must run in CI: {problem}")
    pytest.skip(problem)


@pytest.fixture(scope="module")
def artifacts(netns: None, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The paper preset's design and thresholds, as ``hil-fdi design`` and ``calibrate`` make
    them by default (the demo would otherwise make them while its nodes wait)."""
    out = tmp_path_factory.mktemp("artifacts")
    design, thresholds = out / "design.json", out / "thresholds.json"
    assert main(["design", "--out", str(design)]) == 0
    assert main(["calibrate", "--design", str(design), "--out", str(thresholds)]) == 0
    return design, thresholds


def start_demo(out: Path, artifacts: tuple[Path, Path], *extra: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "gateway", "demo", "--interface", "udp_multicast"]
    argv += ["--channel", GROUP, "--out-dir", str(out), "--design", str(artifacts[0])]
    argv += ["--thresholds", str(artifacts[1]), *extra]
    return subprocess.Popen(
        ["unshare", "-n", "bash", "-c", NETNS, "netns", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def running(demo: subprocess.Popen[str], mark: str, timeout: float) -> list[str]:
    """The demo's output lines up to the first that starts with ``mark`` (it is still running
    then); fails after ``timeout`` seconds, or at the end of its output, without one."""
    assert demo.stdout is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([demo.stdout], [], [], 1.0)
        if not ready:
            continue
        line = demo.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith(mark):
            return lines
    tail = "".join(lines)[-3000:]
    raise AssertionError(f"expected a line starting {mark!r} within {timeout:g} s, got:\n{tail}")


def children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def assert_isolated(demo: subprocess.Popen[str], expected: int) -> list[int]:
    """The demo and the ``expected`` nodes it started are in a namespace of their own, with
    only ``lo``."""
    deadline = time.monotonic() + 30
    while len(nodes := children(demo.pid)) < expected and time.monotonic() < deadline:
        assert demo.poll() is None, "the demo ended before it started its nodes"
        time.sleep(0.2)
    assert len(nodes) == expected, nodes
    ours = os.readlink("/proc/self/ns/net")
    theirs = os.readlink(f"/proc/{demo.pid}/ns/net")
    assert theirs != ours, "the demo runs in this machine's network namespace"
    for pid in nodes:
        try:
            assert os.readlink(f"/proc/{pid}/ns/net") == theirs, f"node {pid} left the namespace"
        except FileNotFoundError:
            continue  # a short-lived helper process that is gone again
    links = subprocess.run(
        ["nsenter", f"--net=/proc/{demo.pid}/ns/net", "ip", "-o", "link"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert [line.split(":")[1].strip() for line in links.splitlines()] == ["lo"], links
    return nodes


# --- the bus log, decoded with cantools ---------------------------------------------------------


@functools.cache
def dbc() -> cantools.database.can.Database:
    return cantools.database.load_file(str(default_dbc_path()), strict=True)  # type: ignore[return-value]


def read_log(path: Path) -> list[tuple[float, int, bytes]]:
    """``(timestamp, id, data)`` of a candump-format log (python-can adds " R"/" T")."""
    frames = []
    for line in path.read_text().splitlines():
        stamp, _, frame = line.split()[:3]
        can_id, _, data = frame.partition("#")
        frames.append((float(stamp.strip("()")), int(can_id, 16), bytes.fromhex(data)))
    return frames


def unwrapped(frames: list[tuple[float, int, bytes]]) -> list[tuple[float, str, int, dict]]:
    """``(time, message name, cycle, signals)`` of every frame the DBC knows, its 12-bit cycle
    counter unwrapped against the previous frame of the same message (the first of each
    against the latest SYNC). Each message comes in cycle order at most a few cycles after the
    one before, even from a gateway that runs seconds behind the bus, which the latest SYNC
    could not unwrap beyond 2,048 cycles."""
    modulo = 4096
    latest_sync: int | None = None
    last: dict[str, int] = {}
    out = []
    for t, fid, data in frames:
        try:
            message = dbc().get_message_by_frame_id(fid)
        except KeyError:
            continue
        signals = message.decode(data, decode_choices=False)
        counter = int(signals["Cycle"])
        reference = last.get(message.name, latest_sync)
        if reference is None:
            cycle = counter
        else:
            cycle = reference + (counter - reference + modulo // 2) % modulo - modulo // 2
        last[message.name] = max(cycle, last.get(message.name, cycle))
        if message.name == "FCC_Command":
            latest_sync = last[message.name]
        out.append((t, message.name, cycle, signals))
    return out


def verdicts(decoded: list[tuple[float, str, int, dict]], gateway: int) -> list[tuple[int, dict]]:
    """(cycle, {agent: state}) of every GW_Status frame of ``gateway``, in bus order."""
    return [
        (cycle, {a: STATE[int(sig[f"State_A{a}"])] for a in (1, 2, 3)})
        for _, name, cycle, sig in decoded
        if name == f"GW_Status_{gateway}"
    ]


def timing(decoded: list[tuple[float, str, int, dict]]) -> str:
    """SYNC-to-position latency per ECU and the SYNC period, as the watcher's bus saw them."""
    sync = {c: t for t, name, c, _ in decoded if name == "FCC_Command"}
    lines = []
    for agent in (1, 2, 3):
        lat = np.array(
            [
                t - sync[c]
                for t, name, c, _ in decoded
                if name == f"ECU_Position_{agent}" and c in sync
            ]
        )
        lines.append(
            f"ECU {agent}: {lat.size} positions, SYNC-to-position p50 {np.median(lat) * 1e3:.2f}"
            f" ms, p99 {np.quantile(lat, 0.99) * 1e3:.2f} ms, max {lat.max() * 1e3:.2f} ms,"
            f" later than 5 ms {np.mean(lat > 0.005):.3%}"
        )
    # After the last SYNC the gateways' watchdog reports COMM_LOST with the last cycle's counter
    # until they stop (seconds later): those frames are not late verdicts.
    end = max(sync.values()) + 0.05
    for gateway in (1, 2, 3):
        name = f"GW_Status_{gateway}"
        lag = np.array(
            [t - sync[c] for t, n, c, _ in decoded if n == name and c in sync and t <= end]
        )
        lines.append(
            f"GW_Status_{gateway}: {lag.size} frames, on the bus after their cycle's SYNC: p50"
            f" {np.median(lag) * 1e3:.2f} ms, p99 {np.quantile(lag, 0.99) * 1e3:.1f} ms, max"
            f" {lag.max() * 1e3:.0f} ms"
        )
    times = np.array([sync[c] for c in sorted(sync)])
    period = np.diff(times)
    lines.append(
        f"SYNC: {times.size} frames, period p50 {np.median(period) * 1e3:.3f} ms, p99"
        f" {np.quantile(period, 0.99) * 1e3:.3f} ms, max {period.max() * 1e3:.2f} ms"
    )
    return "\n".join(lines)


@pytest.mark.parametrize(
    ("grouping", "processes"),
    [
        (("--group-ecus",), 5),  # 3 gateways, the ECU simulator, the FCC
        (("--group-ecus", "--group-gateways"), 3),  # the gateways, the ECU simulator, the FCC
    ],
    ids=["a-process-per-gateway", "gateways-in-one-process"],
)
def test_paper_scenario_in_real_time_at_1_ms(
    artifacts: tuple[Path, Path], tmp_path: Path, grouping: tuple[str, ...], processes: int
) -> None:
    """The 44 s demo at 1 ms, the ECUs in one simulator process, one process per gateway (the
    mission's shape) or the three gateways in one, the FCC and the ECU simulator at
    SCHED_FIFO: every fault detected and isolated by every gateway, none before its onset."""
    out = tmp_path / "rig"
    started = time.perf_counter()
    demo = start_demo(out, artifacts, *grouping, "--rt-priority", "50")
    try:
        nodes = assert_isolated(demo, processes)
        output, _ = demo.communicate(timeout=300)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    print(output)
    print(f"demo in real time: {time.perf_counter() - started:.0f} s, {len(nodes)} node processes")
    assert demo.returncode == 0, output[-3000:]
    decoded = unwrapped(read_log(out / "bus.log"))
    print(timing(decoded))
    for log in sorted((out / "logs").glob("*.log")):
        print(*[line for line in log.read_text().splitlines() if "loop CPU" in line], sep="\n")
    scenario = load_scenario(preset_path(DEMO_SCENARIO))
    onsets = {f.agent: round(f.onset / PERIOD) for f in scenario.faults}
    for gateway in (1, 2, 3):
        history = verdicts(decoded, gateway)
        assert history, f"no GW_Status_{gateway} frames in the bus log"
        for agent, onset in onsets.items():
            first = next((c for c, s in history if s[agent] == "FAULT"), None)
            print(f"GW_Status_{gateway}: agent {agent} fault at cycle {onset}, FAULT at {first}")
            assert first is not None, f"gateway {gateway} never reported agent {agent} FAULT"
            # Detected and isolated, as the issue asks; how late is printed above, not bounded
            # here: on two cores the gateways can fall behind the bus (README, "Real time").
            assert onset <= first, (gateway, agent, first)
            early = [c for c, s in history if s[agent] == "FAULT" and c < onset]
            assert not early, (
                f"gateway {gateway}: agent {agent} FAULT before its onset: {early[:5]}"
            )


def test_one_process_per_node_stops_cleanly_on_sigterm(
    artifacts: tuple[Path, Path], tmp_path: Path
) -> None:
    """The mission's shape, one process per node (three ECU processes), stopped by SIGTERM
    mid-run: every node is gone, the recordings and the bus log are complete."""
    out = tmp_path / "rig"
    demo = start_demo(out, artifacts)
    try:
        nodes = assert_isolated(demo, 7)  # 3 gateways, 3 ECUs, the FCC
        # Mid-run: once the demo's first status line says the loop is ~5 s in (cycle ~5,000),
        # however long the FCC took to start (~9 s in a CI run, where a fixed 10 s sleep left
        # it 877 SYNCs).
        lines = running(demo, "demo: cycle ", timeout=120)
        demo.send_signal(signal.SIGTERM)
        rest, _ = demo.communicate(timeout=60)
        output = "".join(lines) + rest
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    print(output)
    for pid in nodes:
        assert not Path(f"/proc/{pid}").exists() or _zombie(pid), f"node {pid} still runs"
    assert sorted(p.name for p in out.glob("gateway_*.rrd")) == [
        f"gateway_{i}.rrd" for i in (1, 2, 3)
    ]
    decoded = unwrapped(read_log(out / "bus.log"))
    sync = [c for _, name, c, _ in decoded if name == "FCC_Command"]
    # The loop ran until the signal (the FCC process needs a few seconds to import and build
    # its scenario before its first SYNC), every SYNC of it on the bus.
    print(f"SIGTERM after {len(sync)} SYNCs")
    assert len(sync) > 1000, len(sync)
    assert all(b == a + 1 for a, b in itertools.pairwise(sync)), "SYNCs missing from the log"
    for gateway in (1, 2, 3):
        history = verdicts(decoded, gateway)
        assert history and all(s != "FAULT" for _, states in history for s in states.values()), (
            f"gateway {gateway}: FAULT in a fault-free stretch"
        )


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] == "Z"
    except OSError:
        return True

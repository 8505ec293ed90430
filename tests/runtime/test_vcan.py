"""The HIL loop as separate OS processes on a real SocketCAN ``vcan0``, watched by candump.

Run with ``bash scripts/vcan-tests``: natively where ``vcan0`` can be created, otherwise inside
a VM (virtme-ng + qemu) whose kernel has ``vcan.ko``. The frame rate is 12.5 Hz
(``gateway/presets/paper_vm.yaml``): code runs about 40x slower in the software-emulated
VM (4 ms per gateway cycle, measured). An independent peer, can-utils' ``candump -L``,
logs the bus; the test decodes that log
with cantools and the DBC, never with the project's codec.
"""

from __future__ import annotations

import functools
import itertools
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cantools
import pytest

from gateway.bus.codec import default_dbc_path
from gateway.cli import main
from gateway.runtime.node import WatchdogTiming
from gateway.store.config import load_system, preset_path

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
CONFIG = preset_path("paper_vm.yaml")
SIX = preset_path("six_vm.yaml")  # the six-actuator system at the same rate, over CAN FD
PERIOD = 0.08
# 1.28 s. Measured in the VM from candump's log (SYNC k to ECU_Position k): 11 ms median, 30 ms
# p99, 208 ms worst with the host otherwise idle; up to 1.17 s with the host's two cores busy
# with other work. A shorter deadline turns that scheduling jitter into COMM_LOST.
DEADLINE_CYCLES = 16
WARMUP_CYCLES = 25
# The loop's nodes run at SCHED_FIFO (the VM's root may), the FCC above the ECUs above the
# gateways, as on a rig: a node that starts meanwhile (the restarted ECU takes minutes to start
# on the VM's two emulated CPUs) then cannot starve them. Without it, CI once saw gateway 1
# report its own agent COMM_LOST while ecu_2 was starting.
FCC_PRIORITY, ECU_PRIORITY, GATEWAY_PRIORITY = 50, 49, 48
STATE = {0: "OK", 1: "FAULT", 2: "COMM_LOST", 3: "NOT_READY", 4: "DATA_INVALID", 7: "-"}
HOW = (
    "run the vcan tests with 'bash scripts/vcan-tests' (it uses a VM when the kernel has no"
    " SocketCAN), or create vcan0: 'sudo modprobe vcan && sudo ip link add dev vcan0 type vcan"
    " && sudo ip link set vcan0 mtu 72 && sudo ip link set up vcan0'"
)


def _vcan_problem() -> str | None:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (AttributeError, OSError) as exc:
        return f"this kernel has no SocketCAN (socket(AF_CAN) failed: {exc})"
    s.close()
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        return f"SocketCAN works but there is no {CHANNEL} interface"
    if shutil.which("candump") is None:
        return "candump (Debian package can-utils) is not installed"
    return None


def gateway_log_on(rig: Rig, gateway: int, words: tuple[str, ...], most: int = 40) -> str:
    """The lines of a gateway's log (its exit summary and events) that name one of ``words``:
    the post-mortem of a verdict the test did not expect, since the VM's files are gone after
    the run."""
    lines = [
        line for line in rig.err(f"gateway_{gateway}").splitlines() if any(w in line for w in words)
    ]
    return "\n".join(lines[:most])


@pytest.fixture(scope="module")
def vcan() -> str:
    problem = _vcan_problem()
    if problem is not None:
        message = f"{problem}; {HOW}"
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: the vcan tests must run, but {message}")
        pytest.skip(message)
    return CHANNEL


def vm_artifacts(
    tmp_path_factory: pytest.TempPathFactory, config: Path, prefix: str
) -> tuple[Path, Path]:
    """Design and thresholds for a VM configuration (12.5 Hz).

    ``scripts/vcan-tests`` makes them on the host before it boots the VM
    (``HIL_FDI_VCAN_ARTIFACTS``, files ``<prefix>design.json`` and
    ``<prefix>thresholds.json``): the VM would take minutes for the same numbers. Otherwise
    they are made here.
    """
    given = os.environ.get("HIL_FDI_VCAN_ARTIFACTS")
    if given:
        return Path(given) / f"{prefix}design.json", Path(given) / f"{prefix}thresholds.json"
    out = tmp_path_factory.mktemp("artifacts")
    design, thresholds = out / "design.json", out / "thresholds.json"
    assert main(["design", "--config", str(config), "--out", str(design)]) == 0
    assert (
        main(
            [
                "calibrate",
                "--config",
                str(config),
                "--design",
                str(design),
                "--runs",
                "20",
                "--duration",
                "60",
                "--out",
                str(thresholds),
            ]
        )
        == 0
    )
    return design, thresholds


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return vm_artifacts(tmp_path_factory, CONFIG, "")


@pytest.fixture(scope="module")
def six_artifacts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return vm_artifacts(tmp_path_factory, SIX, "six-")


class Rig:
    """The node processes of one run, started as a user would start them."""

    def __init__(
        self,
        workdir: Path,
        scenario: Path,
        design: Path,
        thresholds: Path,
        config: Path = CONFIG,
    ) -> None:
        self.workdir = workdir
        self.config = config
        self.scenario = scenario
        self.design = design
        self.thresholds = thresholds
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.listening: set[str] = set()
        self.candump: subprocess.Popen[bytes] | None = None
        self.log = workdir / "candump.log"

    def _bus(self) -> list[str]:
        return ["--interface", "socketcan", "--channel", CHANNEL]

    def start(self, name: str, argv: list[str]) -> None:
        """A node process; its stdout and stderr go to ``<name>.out`` / ``<name>.err`` (a pipe
        nobody reads would block a chatty node, and the files stay for the post-mortem)."""
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "gateway", *argv],
            stdout=(self.workdir / f"{name}.out").open("w"),
            stderr=(self.workdir / f"{name}.err").open("w"),
        )

    def err(self, name: str) -> str:
        return (self.workdir / f"{name}.err").read_text()

    def wait_listening(self, timeout: float = 600) -> None:
        """Until every started node says it listens (a start takes 60 to 90 s in the quiet VM,
        over 300 s with the host busy)."""
        deadline = time.monotonic() + timeout
        for name, proc in self.procs.items():
            while name not in self.listening:
                said = self.err(name)
                if "listening on" in said:
                    # As root (the VM) the loop's priority must have been granted.
                    if os.geteuid() == 0:
                        assert "SCHED_FIFO priority" in said, f"{name}: {said[-500:]}"
                    self.listening.add(name)
                    break
                if proc.poll() is not None:
                    raise AssertionError(
                        f"{name} exited before listening (code {proc.returncode}):"
                        f" {self.err(name)[-2000:]}"
                    )
                assert time.monotonic() < deadline, f"{name} did not start within {timeout} s"
                time.sleep(0.5)

    def wait_exit(self, timeout: float = 300) -> dict[str, int]:
        """Nodes leave by themselves 5 s after the last frame (after draining their queue)."""
        return {name: self.procs.pop(name).wait(timeout=timeout) for name in list(self.procs)}

    def gateway(self, agent: int) -> None:
        self.start(
            f"gateway_{agent}",
            [
                "gateway",
                "--agent",
                str(agent),
                "--config",
                str(self.config),
                *self._bus(),
                "--design",
                str(self.design),
                "--thresholds",
                str(self.thresholds),
                "--deadline-cycles",
                str(DEADLINE_CYCLES),
                "--warmup-cycles",
                str(WARMUP_CYCLES),
                "--record",
                str(self.workdir),
                "--recording-id",
                "vcan",
                "--idle-timeout",
                "5",
                "--rt-priority",
                str(GATEWAY_PRIORITY),
            ],
        )

    def ecu(self, agent: int, *, resume: bool = False) -> None:
        self.start(
            f"ecu_{agent}",
            [
                "ecu",
                "--agent",
                str(agent),
                "--config",
                str(self.config),
                *self._bus(),
                "--scenario",
                str(self.scenario),
                *(["--resume"] if resume else []),
                "--idle-timeout",
                "5",
                "--rt-priority",
                str(ECU_PRIORITY),
            ],
        )

    def start_candump(self) -> None:
        # Line-buffered, so the test can follow the bus while the run goes on.
        self.candump = subprocess.Popen(
            ["stdbuf", "-oL", "candump", "-L", CHANNEL], stdout=self.log.open("wb")
        )
        time.sleep(0.5)

    def wait_bus(
        self, until: Callable[[list[tuple[float, int, bytes]]], bool], what: str, timeout: float
    ) -> None:
        """Follow the candump log until ``until(new_frames)`` says so.

        The bus is the clock here: in the emulated VM a node process takes a minute to start,
        so wall-clock sleeps lie. ``until`` gets only the lines added since its last call (it
        keeps its own state): decoding the whole log at each poll would eat the VM's CPU.
        """
        deadline = time.monotonic() + timeout
        offset = 0
        while True:
            with self.log.open("rb") as f:
                f.seek(offset)
                chunk = f.read()
            complete = chunk[: chunk.rfind(b"\n") + 1]
            offset += len(complete)
            if until(parse_candump(complete.decode())):
                return
            assert time.monotonic() < deadline, f"{what}: not seen on {CHANNEL} in {timeout} s"
            time.sleep(0.5)

    def start_loop(self) -> subprocess.Popen[bytes]:
        """candump, three gateways and three ECUs listening, then the FCC (the SYNC)."""
        self.start_candump()
        for i in (1, 2, 3):
            self.gateway(i)
        for j in (1, 2, 3):
            self.ecu(j)
        self.wait_listening()
        return self.fcc()

    def fcc(self) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gateway",
                "fcc",
                "--config",
                str(self.config),
                *self._bus(),
                "--scenario",
                str(self.scenario),
                "--rt-priority",
                str(FCC_PRIORITY),
            ],
            stdout=(self.workdir / "fcc.out").open("w"),
            stderr=subprocess.STDOUT,
        )

    def stop(self, name: str, sig: int = signal.SIGTERM) -> int:
        proc = self.procs.pop(name)
        self.listening.discard(name)
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
        dead = self.workdir / f"{name}.err"
        dead.rename(dead.with_suffix(f".{proc.pid}.err"))  # a restarted node gets a fresh one
        return code

    def kill(self) -> None:
        """Whatever still runs (a failed test must not leave processes behind)."""
        for proc in self.procs.values():
            proc.kill()
            proc.wait()
        if self.candump is not None and self.candump.poll() is None:
            self.candump.kill()
            self.candump.wait()

    def close(self) -> dict[str, int]:
        codes = self.wait_exit()
        if self.candump is not None:
            self.candump.send_signal(signal.SIGINT)
            self.candump.wait(timeout=30)
        return codes


@pytest.fixture
def rig(vcan: str, artifacts: tuple[Path, Path], tmp_path: Path) -> Iterator[Rig]:
    design, thresholds = artifacts
    scenario = tmp_path / "scenario.yaml"
    r = Rig(tmp_path, scenario, design, thresholds)
    yield r
    r.kill()


def read_candump(path: Path) -> list[tuple[float, int, bytes]]:
    """``(timestamp, id, data)`` of every frame of a ``candump -L`` log."""
    return parse_candump(path.read_text())


def parse_candump(text: str) -> list[tuple[float, int, bytes]]:
    """``(timestamp, id, data)`` from ``candump -L`` lines: ``(t) vcan0 123#0011...``, and
    ``123##<flags><data>`` for a CAN FD frame."""
    frames = []
    for line in text.splitlines():
        stamp, _, frame = line.split()[:3]  # python-can adds " R"/" T"
        can_id, _, data = frame.partition("#")
        if data.startswith("#"):  # CAN FD: '#', one hex digit of flags, the data
            data = data[2:]
        frames.append((float(stamp.strip("()")), int(can_id, 16), bytes.fromhex(data)))
    return frames


@functools.cache
def dbc() -> cantools.database.can.Database:
    return cantools.database.load_file(str(default_dbc_path()), strict=True)  # type: ignore[return-value]


def status_history(
    frames: list[tuple[float, int, bytes]],
    gateway: int,
    agent: int,
    db: cantools.database.can.Database | None = None,
) -> list[tuple[int, float, str]]:
    """(cycle, time, state) of gateway's verdicts about agent, decoded with cantools (from
    ``db``, default the paper's ``dbc/hil_fdi.dbc``)."""
    message = (db or dbc()).get_message_by_name(f"GW_Status_{gateway}")
    return [
        (int(sig["Cycle"]), t, STATE[int(sig[f"State_A{agent}"])])
        for t, fid, data in frames
        if fid == message.frame_id
        for sig in [message.decode(data, decode_choices=False)]
    ]


def end_of_loop(frames: list[tuple[float, int, bytes]]) -> float:
    """The end of the loop in a candump log: one period short of the FCC-lost timeout after
    the last SYNC (1.52 s at 80 ms).

    After it the gateways' watchdog rightly reports the FCC lost, at times that depend on live
    scheduling: its frames cannot come before a whole timeout after the last SYNC, live or
    replayed. The statuses that answer the last SYNCs come when their position frames have
    been handled, which in the VM took up to 262 ms: two CI runs saw a live status fall just
    outside a window of two periods while its replay fell inside."""
    last_sync = max(t for t, fid, _ in frames if fid == 0x100)
    return last_sync + WatchdogTiming.for_period(PERIOD).sync_timeout - PERIOD


def assert_replay_gives_the_live_verdicts(
    rig: Rig,
    db: cantools.database.can.Database | None = None,
    gateways: tuple[int, ...] = (1, 2, 3),
) -> None:
    """``hil-fdi replay`` of candump's log (can-utils' own file, of separate processes on a real
    SocketCAN bus) sends the same GW_Status frames, byte for byte and in order, as the live
    gateways did, up to the last SYNC and the statuses that answer it.

    The window is :func:`end_of_loop`'s."""
    out = rig.workdir / "candump.replay.log"
    argv = ["replay", str(rig.log), "--config", str(rig.config), "--design", str(rig.design)]
    argv += ["--thresholds", str(rig.thresholds), "--out", str(out)]
    argv += ["--deadline-cycles", str(DEADLINE_CYCLES), "--warmup-cycles", str(WARMUP_CYCLES)]
    assert main(argv) == 0
    live, replayed = read_candump(rig.log), read_candump(out)
    end = end_of_loop(live)
    for gateway in gateways:
        fid = (db or dbc()).get_message_by_name(f"GW_Status_{gateway}").frame_id
        a = [data for t, f, data in live if f == fid and t <= end]
        b = [data for t, f, data in replayed if f == fid and t <= end]
        print(f"replay of candump's log: GW_Status_{gateway} {len(b)} frames, live {len(a)}")
        assert a and b == a, (
            f"gateway {gateway}: replayed status frames differ from the live ones\n"
            + replay_difference(live, replayed, fid, end)
        )


def replay_difference(
    live: list[tuple[float, int, bytes]],
    replayed: list[tuple[float, int, bytes]],
    fid: int,
    end: float,
) -> str:
    """Where the live and replayed status frames of ``fid`` part, and what candump logged
    from the SYNC before that frame on: what it takes to tell a replay defect from a log that
    lacks a frame the live gateway had."""
    a = [(t, data) for t, f, data in live if f == fid and t <= end]
    b = [(t, data) for t, f, data in replayed if f == fid and t <= end]
    first = next(
        (n for n, (x, y) in enumerate(zip(a, b, strict=False)) if x[1] != y[1]), min(len(a), len(b))
    )
    at = a[first][0] if first < len(a) else b[first][0] if first < len(b) else end
    syncs = [t for t, f, _ in live if f == 0x100 and t <= at]
    since = syncs[-2] if len(syncs) > 1 else at - 1.0
    lines = [f"first difference at status frame {first} (t {at:.6f}); end {end:.6f}"]
    lines += [f"  live   {t:.6f} {d.hex()}" for t, d in a[first : first + 3]]
    lines += [f"  replay {t:.6f} {d.hex()}" for t, d in b[first : first + 3]]
    lines.append(f"candump's log from {since:.6f}:")
    lines += [f"  {t:.6f} {f:03X}#{d.hex()}" for t, f, d in live if since <= t][:60]
    return "\n".join(lines)


def test_processes_on_vcan0_detect_and_isolate_every_fault(rig: Rig) -> None:
    rig.scenario.write_text(
        "name: vcan\nduration: 14.0\nseed: 21\nfaults:\n"
        "  - {agent: 1, kind: step, onset: 4.8, size: 0.3}\n"
        "  - {agent: 2, kind: step, onset: 8.0, size: -0.3}\n"
        "  - {agent: 3, kind: step, onset: 11.2, size: 0.3}\n"
    )
    fcc = rig.start_loop()
    assert fcc.wait(timeout=300) == 0
    codes = rig.close()
    assert all(code == 0 for code in codes.values()), codes  # clean exits, recordings flushed
    frames = read_candump(rig.log)
    print(f"candump -L {CHANNEL}: {len(frames)} frames logged")
    onsets = {1: 60, 2: 100, 3: 140}  # 4.8, 8.0, 11.2 s at 12.5 Hz
    end = end_of_loop(frames)
    for gateway in (1, 2, 3):
        for agent, onset in onsets.items():
            h = status_history(frames, gateway, agent)
            assert h, f"no GW_Status_{gateway} frames on {CHANNEL}"
            first = next((c for c, _, s in h if s == "FAULT"), None)
            print(
                f"GW_Status_{gateway}: agent {agent} fault at cycle {onset},"
                f" FAULT reported at cycle {first}"
            )
            states = sorted({s for _, _, s in h})
            assert first is not None, f"gateway {gateway} never reported agent {agent}: {states}"
            assert onset <= first <= onset + 5  # within 5 frames (persistence is 3 of 5)
            assert all(s != "FAULT" for c, _, s in h if c < onset)  # isolated, no false alarm
            bad = [
                (c, s)
                for c, t, s in h
                if 30 < c and t <= end and s in ("COMM_LOST", "DATA_INVALID")
            ]
            assert not bad, f"gateway {gateway} lost agent {agent} frames: {bad[:5]}"
    # Cycle times on the bus: a SYNC every 40 ms, a status frame at least every 10 cycles.
    sync = [t for t, fid, _ in frames if fid == 0x100]
    gaps = sorted(b - a for a, b in itertools.pairwise(sync))
    median = gaps[len(gaps) // 2]
    print(f"FCC_Command: {len(sync)} frames, median period {median * 1e3:.2f} ms")
    assert len(sync) == 175
    assert abs(median - PERIOD) < 0.1 * PERIOD
    for gateway in (1, 2, 3):
        cycles = [c for c, _, _ in status_history(frames, gateway, 1)]
        assert max(b - a for a, b in itertools.pairwise(cycles)) <= 10
    assert_replay_gives_the_live_verdicts(rig)
    assert sorted(p.name for p in rig.workdir.glob("gateway_*.rrd")) == [
        "gateway_1.rrd",
        "gateway_2.rrd",
        "gateway_3.rrd",
    ]


def sync_cycles(frames: list[tuple[float, int, bytes]]) -> list[int]:
    """Cycle counters of the FCC_Command frames, decoded with cantools."""
    message = dbc().get_message_by_name("FCC_Command")
    return [
        int(message.decode(data, decode_choices=False)["Cycle"])
        for _, fid, data in frames
        if fid == message.frame_id
    ]


def test_killed_ecu_is_comm_lost_not_fault_and_recovers_when_restarted(rig: Rig) -> None:
    # 600 s is a ceiling: the test stops the FCC (SIGTERM) once every gateway has reported the
    # restarted ECU OK again. A node started while the loop runs took 221 s and 252 s to listen
    # in the VM (CI, 2 emulated CPUs shared with the seven running nodes); with 240 s the loop
    # once ended before it was back.
    rig.scenario.write_text("name: vcan-kill\nduration: 600.0\nseed: 22\n")
    fcc = rig.start_loop()
    kill_cycle = 100  # 8 s into the loop
    rig.wait_bus(lambda new: max(sync_cycles(new), default=-1) >= kill_cycle, "cycle 100", 300)
    rig.stop("ecu_2", signal.SIGKILL)  # the ECU dies mid-run
    killed = time.time()
    rig.ecu(2, resume=True)  # and is restarted; the actuator kept moving meanwhile
    rig.wait_listening()
    restarted = time.time()
    print(f"ecu_2 killed at {killed:.2f}, restarted one listening at {restarted:.2f}")

    back: set[int] = set()

    def recovered(new: list[tuple[float, int, bytes]]) -> bool:
        for g in (1, 2, 3):
            if any(t > restarted and s == "OK" for _, t, s in status_history(new, g, 2)):
                back.add(g)
        return back == {1, 2, 3}

    try:
        rig.wait_bus(recovered, "agent 2 OK again on every gateway", 180)
    except AssertionError as exc:
        raise AssertionError(f"{exc}; restarted ecu_2 says: {rig.err('ecu_2')[-2000:]}") from exc
    time.sleep(2.0)  # a few more cycles of OK
    fcc.send_signal(signal.SIGTERM)  # the FCC stops cleanly on SIGTERM
    assert fcc.wait(timeout=60) == 0
    codes = rig.close()
    assert all(code == 0 for code in codes.values()), codes
    for gateway in (1, 2, 3):  # what each gateway counted: missing, invalid, jumps, reordered
        print(gateway_log_on(rig, gateway, ("alive-counter jumps",)))
    frames = read_candump(rig.log)
    end = end_of_loop(frames)
    for gateway in (1, 2, 3):
        h = status_history(frames, gateway, 2)
        before = [s for c, t, s in h if 30 < c and t < killed]
        assert before and set(before) == {"OK"}, f"gateway {gateway} before the kill: {before}"
        lost = [(c, t) for c, t, s in h if s == "COMM_LOST" and t > killed]
        assert lost, f"gateway {gateway} never reported agent 2 COMM_LOST"
        first_lost_t = lost[0][1]
        print(
            f"GW_Status_{gateway}: agent 2 COMM_LOST at {first_lost_t:.2f}"
            f" ({first_lost_t - killed:.2f} s after the kill, cycle {lost[0][0]})"
        )
        # Within the 16-cycle deadline (1.28 s) plus scheduling in the emulated VM.
        assert first_lost_t - killed < 2.5
        assert all(s != "FAULT" for _, _, s in h), "a lost ECU must never be reported FAULT"
        during = [(c, t, s) for c, t, s in h if t <= end]
        last_lost = max(t for c, t, s in during if s == "COMM_LOST")
        after = [(c, s) for c, t, s in during if t > last_lost]
        print(f"GW_Status_{gateway}: agent 2 back: {after[:1]} ... {after[-1:]}")
        assert after and after[-1][1] == "OK", f"gateway {gateway} did not recover: {after[-5:]}"
        for other in (1, 3):
            others = status_history(frames, gateway, other)
            assert all(s != "FAULT" for _, _, s in others)
            # The other agents are never lost (the killed ECU is not needed for them), except
            # on gateway 2, whose own position z_2j = y_2 - y_j needs.
            if gateway != 2:
                gone = [(c, s) for c, t, s in others if 30 < c and t <= end and s != "OK"]
                assert not gone, (
                    f"gateway {gateway}, agent {other}: {gone[:5]}; its log says:\n"
                    + gateway_log_on(rig, gateway, ("DATA_INVALID", "COMM_LOST", "cycles,"))
                )
            final = [s for _, t, s in others if t <= end][-1]
            assert final == "OK", f"gateway {gateway}, agent {other} ends {final}"
    assert_replay_gives_the_live_verdicts(rig)


@pytest.fixture
def six_rig(vcan: str, six_artifacts: tuple[Path, Path], tmp_path: Path) -> Iterator[Rig]:
    mtu = Path(f"/sys/class/net/{vcan}/mtu").read_text().strip()
    if mtu != "72":  # CAN FD frames need an FD-capable interface
        message = f"{vcan} has MTU {mtu}, CAN FD needs 72: 'sudo ip link set {vcan} mtu 72'"
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true: the vcan tests must run, but {message}")
        pytest.skip(message)
    design, thresholds = six_artifacts
    r = Rig(tmp_path, tmp_path / "scenario.yaml", design, thresholds, config=SIX)
    yield r
    r.kill()


def test_six_actuators_as_processes_over_can_fd_on_vcan0(six_rig: Rig) -> None:
    """The six-actuator ring (``six_vm.yaml``) on vcan0 with an MTU of 72: its bus description,
    generated from the configuration, is CAN FD (six commands in one 16-byte SYNC). Three
    processes, as a rig with few cores would group them: the six gateways, the six ECUs, the
    FCC. One fault per agent; each is detected and isolated by the three gateways that monitor
    it, and the replay of candump's log gives every gateway's status frames again."""
    rig = six_rig
    db_path = rig.workdir / "six.dbc"
    assert main(["dbc", "--config", str(SIX), "--fd", "--out", str(db_path)]) == 0
    db = cantools.database.load_file(str(db_path), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    onsets = {1: 40, 2: 60, 3: 80, 4: 100, 5: 120, 6: 140}  # cycles: 3.2 s, 4.8 s, ...
    rig.scenario.write_text(
        "name: vcan-six\nduration: 16.0\nseed: 23\nfaults:\n"
        + "".join(
            f"  - {{agent: {j}, kind: step, onset: {c * PERIOD:.1f}, size: {0.3 * (-1) ** j}}}\n"
            for j, c in onsets.items()
        )
    )
    agents = [str(j) for j in onsets]
    bus = ["--config", str(SIX), *rig._bus()]
    rig.start_candump()
    gateways = ["gateway", "--agent", *agents, *bus, "--design", str(rig.design)]
    gateways += ["--thresholds", str(rig.thresholds), "--deadline-cycles", str(DEADLINE_CYCLES)]
    gateways += ["--warmup-cycles", str(WARMUP_CYCLES), "--record", str(rig.workdir)]
    gateways += ["--recording-id", "vcan-six", "--idle-timeout", "5"]
    rig.start("gateways", [*gateways, "--rt-priority", str(GATEWAY_PRIORITY)])
    ecus = ["ecu", "--agent", *agents, *bus, "--scenario", str(rig.scenario)]
    rig.start("ecus", [*ecus, "--idle-timeout", "5", "--rt-priority", str(ECU_PRIORITY)])
    rig.wait_listening()
    fcc = rig.fcc()
    assert fcc.wait(timeout=300) == 0
    codes = rig.close()
    assert all(code == 0 for code in codes.values()), codes
    text = rig.log.read_text()
    frames = parse_candump(text)
    print(f"candump -L {CHANNEL}: {len(frames)} frames logged")
    sync_lines = [line for line in text.splitlines() if " 100#" in line]
    assert len(sync_lines) == 200 and all(" 100##" in line for line in sync_lines)  # CAN FD
    assert {len(data) for _, fid, data in frames if fid == 0x100} == {16}
    end = end_of_loop(frames)
    for gateway in onsets:
        for agent in load_system(SIX).topology.monitored(gateway):
            h = status_history(frames, gateway, agent, db)
            first = next((c for c, _, s in h if s == "FAULT"), None)
            print(
                f"GW_Status_{gateway}: agent {agent} fault at cycle {onsets[agent]},"
                f" FAULT reported at cycle {first}"
            )
            assert first is not None, f"gateway {gateway} never reported agent {agent}"
            assert onsets[agent] <= first <= onsets[agent] + 5
            assert all(s != "FAULT" for c, _, s in h if c < onsets[agent])
            bad = [
                (c, s)
                for c, t, s in h
                if 30 < c and t <= end and s in ("COMM_LOST", "DATA_INVALID")
            ]
            assert not bad, f"gateway {gateway} lost agent {agent} frames: {bad[:5]}"
    assert_replay_gives_the_live_verdicts(rig, db, tuple(onsets))
    assert len(list(rig.workdir.glob("gateway_*.rrd"))) == 6

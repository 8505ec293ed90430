"""The command line: help, errors and the design command end to end."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import can
import cantools
import pytest

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.bus.protocol import AgentState
from gateway.cli import main


def test_help_lists_the_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in ("design", "sweep", "calibrate", "simulate"):
        assert command in out


def test_python_dash_m_gateway_is_the_same_command() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "gateway", "--version"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0 and "hil-fdi" in done.stdout


def test_bad_config_gives_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "c.yaml"
    bad.write_text("frame_period: 0.001\nagents: all\n")
    assert main(["design", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "agents: expected a non-empty list of agents, got 'all'" in err


def test_design_writes_a_verified_artifact(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "accepted" in text and "REJECTED" not in text
    data = json.loads(out.read_text())
    assert data["format"] == "hil-fdi-design/2"
    assert [g["agent_id"] for g in data["gateways"]] == [1, 2, 3]
    assert all(g["verification"]["accepted"] for g in data["gateways"])


def test_every_hil_subcommand_explains_itself(capsys: pytest.CaptureFixture[str]) -> None:
    for command in ("fcc", "ecu", "gateway", "arbiter", "demo", "replay", "monitor", "bench"):
        with pytest.raises(SystemExit) as exc:
            main([command, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert "--interface" in out or command == "bench"
    for command in ("gateway", "demo", "replay", "simulate"):  # every command that records
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "--connect URL" in capsys.readouterr().out, command


@pytest.mark.parametrize(
    "bus", [[], ["--interface", "hil-embedded", "--channel", "demo-test"]], ids=["default", "named"]
)
def test_demo_on_the_embedded_bus_prints_the_table(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    bus: list[str],
) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "name: tiny\nduration: 2.0\nseed: 3\n"
        "faults:\n  - {agent: 2, kind: step, onset: 1.0, size: 0.3}\n"
    )
    monkeypatch.chdir(tmp_path)  # artifacts/ and runs/ are made here
    code = main(["demo", "--scenario", str(scenario), "--out-dir", str(tmp_path / "run"), *bus])
    out, err = capsys.readouterr()
    assert "demo on the embedded zero-copy bus" in err
    # Agent 2's fault is found by all three gateways; nothing else is blamed.
    assert code == 0, out
    # Said as it happened: each gateway's FAULT, a few cycles after the onset (cycle 1,000).
    raised = [line for line in err.splitlines() if "agent 2 OK -> FAULT" in line]
    assert [line.split(": ")[1] for line in raised] == ["gateway 1", "gateway 2", "gateway 3"]
    assert all(line.startswith("cycle 1,0") for line in raised), raised
    assert out.count("yes") == 3
    assert "no false alarm" in out
    assert sorted(p.name for p in (tmp_path / "run").glob("*.rrd")) == [
        "gateway_1.rrd",
        "gateway_2.rrd",
        "gateway_3.rrd",
        "scenario.rrd",  # the fault onsets, as events
    ]
    # The timing table (synthetic bus clock, said so) and its JSON files.
    assert "timing as the bus watcher saw it (synthetic timestamps" in out
    assert out.count("ECU ") == 3
    run = tmp_path / "run"
    assert json.loads((run / "timing.json").read_text())["sync_period"]["count"] == 1999
    for i in (1, 2, 3):
        faults = json.loads((run / f"gateway_{i}_timing.json").read_text())["faults"]
        assert [e["agent"] for e in faults] == [2]


def test_a_failed_demo_says_what_each_gateway_could_not_judge(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Most position frames dropped: the fault is missed, and the summary says why (agents
    COMM_LOST for most of the run, per gateway) instead of only counting the misses."""
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "name: lossy\nduration: 2.0\nseed: 3\n"
        "faults:\n  - {agent: 2, kind: step, onset: 1.0, size: 0.3}\n"
    )
    monkeypatch.chdir(tmp_path)
    argv = ["demo", "--scenario", str(scenario), "--out-dir", "run", "--drop", "0.9", "--no-log"]
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 1, out
    assert "DIAGNOSIS FAILED" in out
    why = out.split("what each gateway could not judge, from its status frames on the bus:")[1]
    lines = why.strip().splitlines()
    assert [line.split(":")[0].strip() for line in lines] == ["gateway 1", "gateway 2", "gateway 3"]
    assert all("COMM_LOST" in line for line in lines), lines


def test_bench_prints_its_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--cycles", "300"]) == 0
    out = capsys.readouterr().out
    assert "frames/s per gateway" in out and "bus ceiling" in out
    # The arbiter hears the first status frames after SYNC 0 and sends on SYNC 1, then every 10.
    assert "over 300 SYNCs with 90 status frames" in out
    assert "30 FDI_Consensus frames sent" in out
    assert "design (the deployed method)" not in out  # the design sweep only with --design
    sweep = ["--design", "--agents", "2,4", "--topology", "complete,ring"]
    assert main(["bench", "--cycles", "300", *sweep]) == 0
    out = capsys.readouterr().out
    rows = [
        r for r in (line.split() for line in out.splitlines()) if r[:1] in (["complete"], ["ring"])
    ]
    assert [(r[0], r[1], r[-1]) for r in rows] == [
        ("complete", "2", "yes"),
        ("complete", "4", "yes"),
        ("ring", "2", "yes"),
        ("ring", "4", "yes"),
    ]
    assert rows[1][6] == "2"  # x agents against the row above


def test_gateway_refuses_a_design_for_another_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import yaml

    from gateway.store.config import preset_path

    design = tmp_path / "d.json"
    assert main(["design", "--out", str(design)]) == 0
    data = yaml.safe_load(preset_path().read_text())
    data["frame_period"] = 0.002
    config = tmp_path / "other.yaml"
    config.write_text(yaml.safe_dump(data))
    code = main(
        [
            "gateway",
            "--agent",
            "1",
            "--config",
            str(config),
            "--design",
            str(design),
            "--interface",
            "virtual",
            "--channel",
            "x",
        ]
    )
    assert code == 2
    assert "run 'hil-fdi design' again" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--jitter", "0.05"],
            "argument --jitter: expected FRACTION:MAX_CYCLES, a fraction in [0, 1] and a whole"
            " number of cycles >= 1, e.g. 0.05:5, got '0.05'",
        ),
        (["--jitter", "1.5:5"], "got '1.5:5'"),
        (["--jitter", "0.05:0"], "got '0.05:0'"),
        (["--jitter", "0.05:2.5"], "got '0.05:2.5'"),
        (
            ["--drop", "-0.1"],
            "argument --drop: expected a fraction in [0, 1], e.g. 0.001, got '-0.1'",
        ),
        (
            ["--drop", "nan"],
            "argument --drop: expected a fraction in [0, 1], e.g. 0.001, got 'nan'",
        ),
        (["--jitter-seed", "x"], "argument --jitter-seed: expected an integer >= 0, got 'x'"),
        (["--jitter-seed", "4"], "--jitter-seed: expected with --jitter or --drop, got it alone"),
        (
            ["--jitter", "0.9:5", "--drop", "0.2"],
            "--jitter FRACTION + --drop FRACTION: expected at most 1 (a frame is delayed, dropped"
            " or on time), got 0.9 + 0.2",
        ),
        (
            ["--jitter", "0.05:5", "--interface", "socketcan", "--channel", "vcan0"],
            "--jitter/--drop: expected the embedded bus (no --interface/--channel), got"
            " --interface socketcan --channel vcan0: a real bus has its own jitter",
        ),
        (["--drop", "0.001", "--channel", "vcan0"], "got --channel vcan0: a real bus"),
    ],
)
def test_demo_refuses_bad_jitter_options_before_doing_anything(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["demo", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: hil-fdi demo")
    assert message in err


def test_demo_help_explains_the_jitter_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--jitter FRACTION:MAX_CYCLES" in out and "e.g. 0.05:5" in out
    assert "--drop FRACTION" in out and "--jitter-seed N" in out and "(default 2022)" in out
    assert "embedded bus only: not with --interface/--channel" in out


GROUPING = "--group-ecus/--group-gateways/--rt-priority"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["demo", "--rt-priority", "1"],
            "argument --rt-priority: expected an integer 2..99, got '1'",
        ),
        (
            ["demo", "--rt-priority", "x"],
            "argument --rt-priority: expected an integer 2..99, got 'x'",
        ),
        (["demo", "--group-ecus"], f"{GROUPING}: expected --interface/--channel"),
        (["demo", "--group-gateways"], f"{GROUPING}: expected --interface/--channel"),
        (["demo", "--rt-priority", "50"], f"{GROUPING}: expected --interface/--channel"),
    ],
)
def test_demo_refuses_bad_real_time_options(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["ecu", "--agent", "1", "1"],
            "--agent: expected distinct agents of [1, 2, 3], got [1, 1]",
        ),
        (
            ["ecu", "--agent", "1", "7"],
            "--agent: expected distinct agents of [1, 2, 3], got [1, 7]",
        ),
        (
            ["gateway", "--agent", "2", "2"],
            "--agent: expected distinct agents of [1, 2, 3], got [2, 2]",
        ),
        (
            ["gateway", "--agent", "1", "9"],
            "--agent: expected distinct agents of [1, 2, 3], got [1, 9]",
        ),
        (
            ["gateway", "--agent", "1", "--deadline-ms", "0"],
            "argument --deadline-ms: expected a number of ms > 0, got '0'",
        ),
        (
            ["gateway", "--agent", "1", "--deadline-ms", "nan"],
            "argument --deadline-ms: expected a number of ms > 0, got 'nan'",
        ),
        (
            ["gateway", "--agent", "1", "--rt-priority", "100"],
            "argument --rt-priority: expected an integer 1..99, got '100'",
        ),
    ],
)
def test_nodes_refuse_bad_options_with_what_was_expected(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main([*argv, "--interface", "virtual", "--channel", "bad-options"])
    except SystemExit as exc:  # refused by the option's own parser
        code = exc.code  # type: ignore[assignment]
    assert code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["fcc"],
        ["ecu", "--agent", "1"],
        ["gateway", "--agent", "1"],
        ["demo", "--no-log"],
    ],
)
def test_every_loop_command_refuses_a_bus_plan_over_its_limit_before_it_starts(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """500 kbit/s cannot carry the paper's loop at 1 ms (124 % worst case): refused, with the
    numbers and what would fit, before any bus is opened or any design is made (the channel
    named does not exist)."""
    code = main([*argv, "--interface", "no-such-interface", "--bitrate", "500000"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "bus plan: 4,600 frames/s at a frame period of 1 ms load 500,000 bit/s to 124.2%" in err
    assert "What would fit: a frame period of at least 1.55 ms" in err
    assert "cannot open the CAN bus" not in err


def test_the_bus_plan_limit_is_the_users(capsys: pytest.CaptureFixture[str]) -> None:
    """At 1 Mbit/s the loop takes 62.1 % worst case: refused under a 60 % limit, and the
    message says that no bit rate of classic CAN would fit."""
    code = main(["fcc", "--interface", "no-such-interface", "--max-bus-load", "60"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "over the limit of 60%" in err and "no bit rate fits" in err
    assert "(no --bitrate given: 1 Mbit/s assumed)" in err


@pytest.mark.parametrize("node", [["fcc"], ["ecu", "--agent", "2", "--idle-timeout", "0.2"]])
def test_a_node_says_it_does_not_apply_a_scenarios_bus_faults(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], node: list[str]
) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "name: faulty bus\nduration: 0.01\nseed: 3\nfaults: []\n"
        "bus_faults:\n  - {kind: drop, frame: ECU_Position_2, every: 3}\n"
    )
    channel = f"bus-faults-{node[0]}"
    # An ECU waits for the loop to start as long as it likes: one SYNC, then it idles out.
    sync = FrameCodec().encode_command(0, 0, {1: 0.0, 2: 0.0, 3: 0.0}).message
    with can.Bus(interface="virtual", channel=channel) as fcc:
        timer = threading.Timer(0.5, fcc.send, [sync])
        timer.start()
        try:
            code = main([*node, "--interface", "virtual", "--channel", channel, "--scenario",
                         str(scenario)])  # fmt: skip
        finally:
            timer.cancel()
            timer.join()
    err = capsys.readouterr().err
    assert code == 0, err
    assert f"{node[0]}: note: {scenario} has 1 bus_faults rules; a node does not apply" in err
    assert f"hil-fdi inject --faults {scenario}" in err


def test_the_arbiter_consolidates_the_status_frames_on_a_bus(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``hil-fdi arbiter`` on a python-can bus: 30 cycles of SYNCs and status frames, gateway
    3 saying OK about agent 2 where gateways 1 and 2 say FAULT. Its FDI_Consensus frames,
    decoded with cantools from the DBC: agent 2 FAULT, gateway 3 disagreeing."""
    codec = FrameCodec()
    ok, fault = AgentState.OK, AgentState.FAULT
    frames = []
    for k in range(30):
        frames.append(codec.encode_command(k, k % 16, {1: 0.0, 2: 0.0, 3: 0.0}).message)
        for g in (1, 2, 3):
            says = {1: ok, 2: fault if g != 3 else ok, 3: ok}
            frames.append(codec.encode_status(g, k, k % 16, says).message)
    channel = "arbiter-cli"

    def play(bus: can.BusABC) -> None:
        for msg in frames:
            bus.send(msg)

    db = cantools.database.load_file(str(default_dbc_path()), strict=True)
    with can.Bus(interface="virtual", channel=channel) as rig:
        timer = threading.Timer(0.5, play, [rig])
        timer.start()
        try:
            code = main(["arbiter", "--interface", "virtual", "--channel", channel,
                         "--idle-timeout", "0.5"])  # fmt: skip
        finally:
            timer.cancel()
            timer.join()
        sent = []
        while (msg := rig.recv(timeout=0.1)) is not None:
            if msg.arbitration_id == 0x130:
                sent.append(db.decode_message(msg.arbitration_id, msg.data, decode_choices=False))
    err = capsys.readouterr().err
    assert code == 0, err
    assert "arbiter: quorum agent 1: 2 of 3, agent 2: 2 of 3, agent 3: 2 of 3" in err
    # The first decision at the second SYNC, then every 10 SYNCs: cycles 1, 11, 21.
    assert [int(s["Cycle"]) for s in sent] == [1, 11, 21]
    last = sent[-1]
    assert (last["State_A1"], last["State_A2"], last["State_A3"]) == (0, 1, 0)
    assert (last["Disagreeing"], last["Silent"]) == (0b100, 0)
    assert "arbiter: 3 FDI_Consensus frames, bad frames 0" in err
    assert "arbiter: gateway 3: disagrees (cycle 1)" in err

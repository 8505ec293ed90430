"""Six and twelve actuators on the bus, end to end: ``hil-fdi demo --config six.yaml`` and
``twelve.yaml`` on the embedded bus with the CAN FD layout generated from the configuration,
every fault detected and isolated by every gateway that monitors it, the bus log decoded by
cantools with the bus description the demo wrote, and the log replayed to the same status
frames.

The six-actuator scenario is ``scenario_six.yaml`` compressed for the test (one fault per agent,
1 s apart from 2 s on, 9 s in all); the twelve-actuator one is ``scenario_twelve.yaml`` as
shipped (17 s at 2 ms).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import cantools
import pytest
import yaml

from gateway.bus.protocol import AgentState
from gateway.cli import main
from gateway.logs.buslog import audit_for, read_log
from gateway.store.config import load_system, preset_path, read_yaml

SIX = preset_path("six.yaml")
TWELVE = preset_path("twelve.yaml")


def compressed_scenario(path: Path) -> Path:
    data = dict(read_yaml(preset_path("scenario_six.yaml")))
    data["duration"] = 9.0
    data["faults"] = [{**f, "onset": 2.0 + (f["onset"] - 10.0) / 5.0} for f in data["faults"]]
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def status_frames(log: Path) -> dict[int, list[bytes]]:
    """The GW_Status data of each gateway in the log, in order."""
    frames: dict[int, list[bytes]] = defaultdict(list)
    for msg in read_log(log, audit_for(log, ())):
        if 0x121 <= msg.arbitration_id <= 0x126:
            frames[msg.arbitration_id - 0x120].append(bytes(msg.data))
    return frames


@pytest.mark.slow
def test_the_six_actuator_demo_runs_on_can_fd_and_replays_to_its_status_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = compressed_scenario(tmp_path / "scenario.yaml")
    run = tmp_path / "run"
    artifacts = ["--design", str(tmp_path / "design.json")]
    artifacts += ["--thresholds", str(tmp_path / "thresholds.json")]
    argv = ["--config", str(SIX), *artifacts]
    assert main(["demo", *argv, "--scenario", str(scenario), "--out-dir", str(run)]) == 0
    out = capsys.readouterr().out
    assert "CAN FD at 1,000,000/5,000,000 bit/s" in out and "47.4% worst case" in out
    assert "every fault detected and isolated by every gateway that monitors it" in out
    assert "no false alarm" in out

    # The bus log, decoded by cantools with the bus description the demo wrote beside it.
    db = cantools.database.load_file(str(run / "bus.dbc"), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    six = load_system(SIX)
    confirmed: dict[tuple[int, int], int] = {}
    commands = 0
    for msg in read_log(run / "bus.log", audit_for(run / "bus.log", ())):
        assert msg.is_fd and msg.bitrate_switch
        message = db.get_message_by_frame_id(msg.arbitration_id)
        if message.name == "FCC_Command":
            assert len(msg.data) == 16  # six 13-bit commands: one FD frame of 16 bytes
            commands += 1
        if message.name.startswith("GW_Status_"):
            g = int(message.name.rsplit("_", 1)[1])
            signals = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            for j in six.topology.monitored(g):
                if signals[f"State_A{j}"] == AgentState.FAULT:
                    confirmed.setdefault((g, j), 0)
                    confirmed[(g, j)] += 1
    assert commands == 9000
    watched = {(g, j) for g in six.agent_ids for j in six.topology.monitored(g)}
    assert set(confirmed) == watched  # 18 pairs: each fault, in every gateway watching it

    # Replayed, each gateway sends what it sent live, frame for frame.
    assert main(["replay", str(run / "bus.log"), *argv]) == 0
    live, replayed = status_frames(run / "bus.log"), status_frames(run / "bus.replay.log")
    assert sorted(live) == [1, 2, 3, 4, 5, 6]
    for g in live:
        assert replayed[g] == live[g], f"gateway {g}"


def test_a_bus_description_without_the_six_agents_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    shipped = Path(__file__).parents[2] / "dbc" / "hil_fdi.dbc"
    assert main(["demo", "--config", str(SIX), "--dbc", str(shipped)]) == 2
    err = capsys.readouterr().err
    assert "FCC_Command.'U4'" in err and "ECU_Position_6" in err and "GW_Residual_6" in err
    assert "Without --dbc the rig uses the bus description made from the configuration" in err
    assert not (tmp_path / "artifacts").exists()


@pytest.mark.slow
def test_twelve_actuators_in_a_ring_are_designed_calibrated_and_run_on_the_embedded_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    argv = ["demo", "--config", str(TWELVE), "--scenario", str(preset_path("scenario_twelve.yaml"))]
    argv += ["--design", str(tmp_path / "design.json")]
    argv += ["--thresholds", str(tmp_path / "thresholds.json"), "--out-dir", str(run)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "7,700 frames/s at a frame period of 2 ms" in out and "44.6% worst case" in out
    assert "every fault detected and isolated by every gateway that monitors it" in out
    assert "no false alarm" in out
    twelve = load_system(TWELVE)
    db = cantools.database.load_file(str(run / "bus.dbc"), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    assert db.get_message_by_name("FCC_Command").length == 24  # 12 x 13 bits after 24
    slots = {
        g: [s.name for s in db.get_message_by_name(f"GW_Status_{g}").signals if "State" in s.name]
        for g in twelve.agent_ids
    }
    assert slots[1] == ["State_A1", "State_A2", "State_A12"]  # its own and its two neighbours
    assert slots[12] == ["State_A1", "State_A11", "State_A12"]

"""The bus description generated from the system configuration (gateway.bus.generate).

The expected layouts are derived here from the topology and the frame rules of
``docs/frames.md``, and every generated file is read back by cantools' strict loader: nothing is
checked against the generator's own helpers.
"""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
from reference import cantools_dump

from gateway.bus.codec import FrameCodec, default_dbc_path
from gateway.bus.generate import BusLayout, dbc_text, generate_bus, system_dbc_text
from gateway.bus.protocol import AgentState
from gateway.cli import main
from gateway.errors import ConfigError
from gateway.model.system import SystemConfig
from gateway.store.config import load_system, read_yaml, replicated_system, system_from_mapping

FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)


def one_agent() -> SystemConfig:
    data = dict(read_yaml(Path("gateway/presets/paper.yaml")))
    data["agents"] = data["agents"][:1]
    data.pop("topology", None)
    return system_from_mapping(data)


def systems() -> dict[str, SystemConfig]:
    return {
        "1": one_agent(),
        "3 paper": load_system(),
        "6 ring": load_system("gateway/presets/six.yaml"),
        "12 ring": replicated_system(12, "ring"),
    }


def load(text: str) -> cantools.database.can.Database:
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


def test_the_shipped_dbc_is_the_generators_output_for_the_paper_preset() -> None:
    shipped = default_dbc_path().read_bytes()
    assert shipped == dbc_text(load_system()).encode("utf-8"), (
        "dbc/hil_fdi.dbc differs from a fresh generation: run"
        " `hil-fdi dbc --out dbc/hil_fdi.dbc` and commit the file"
    )


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
@pytest.mark.parametrize("name", list(systems()))
def test_the_generated_layout_follows_the_topology(name: str, fd: bool) -> None:
    system = systems()[name]
    agents = sorted(system.agent_ids)
    generated = generate_bus(system, BusLayout(fd=fd))
    db = load(generated.text)
    by_name = {m.name: m for m in db.messages}
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids) and max(ids) <= 0x7FF
    for m in db.messages:
        assert m.is_fd == fd and not m.is_extended_frame
        assert m.length in (FD_LENGTHS if fd else (8,))
        assert m.cycle_time in (1, 10)
        if fd:  # each frame the smallest FD length that holds its signals
            end = max(s.start + s.length for s in m.signals)
            smaller = [n for n in FD_LENGTHS if n < m.length]
            assert not smaller or 8 * smaller[-1] < end, m.name
    # Commands: the SYNC first at 0x100, then as many frames as needed, each agent once.
    commands = [m for m in db.messages if m.name.startswith("FCC_Command")]
    assert commands[0].name == "FCC_Command" and commands[0].frame_id == 0x100
    per_frame = 3 if not fd else 37
    assert len(commands) == -(-len(agents) // per_frame)
    carried = [s.name for m in commands for s in m.signals if s.name.startswith("U")]
    assert carried == [f"U{q}" for q in agents]
    for m in commands:
        assert {"CRC", "Alive", "Cycle"} <= {s.name for s in m.signals}
    for q in agents:
        monitored = system.topology.monitored(q)
        watchers = sorted(g for g in agents if q in system.topology.monitored(g))
        position = by_name[f"ECU_Position_{q}"]
        assert position.senders == [f"ECU_{q}"]
        signal = position.get_signal_by_name("Position")
        assert signal.scale == system.models[q].position_resolution
        assert sorted(signal.receivers) == sorted(f"GW_{g}" for g in watchers)
        status = by_name[f"GW_Status_{q}"]
        states = [s.name for s in status.signals if s.name.startswith("State_A")]
        assert states == [f"State_A{j}" for j in sorted(monitored)]
        for mask in ("FaultMask", "TestFailed"):
            assert status.get_signal_by_name(mask).length == len(monitored)
        residual = by_name[f"GW_Residual_{q}"]
        components = [s.name for s in residual.signals if s.name.startswith("R")]
        assert components == [f"R{n}" for n in range(1, len(monitored) + 1)]
    consensus_bits = 24 + 6 * len(agents)
    if consensus_bits <= (512 if fd else 64):
        consensus = by_name["FDI_Consensus"]
        assert [s.name for s in consensus.signals if s.name.startswith("State_A")] == [
            f"State_A{j}" for j in agents
        ]
        assert generated.notes == ()
    else:
        assert "FDI_Consensus" not in by_name
        assert "ARB" not in [n.name for n in db.nodes]
        (note,) = generated.notes
        assert f"{consensus_bits} bits" in note and note in db.buses[0].comment


@pytest.mark.parametrize(("system", "fd"), [("12 ring", False), ("6 ring", True)])
def test_cantools_dump_of_a_generated_dbc_is_clean(system: str, fd: bool, tmp_path: Path) -> None:
    path = tmp_path / "bus.dbc"
    path.write_text(dbc_text(systems()[system], BusLayout(fd=fd)), encoding="utf-8")
    expected = "GW_Status_12" if system == "12 ring" else "FCC_Command"
    assert expected in cantools_dump(path)


def test_the_codec_maps_the_slots_of_a_ring_gateway(tmp_path: Path) -> None:
    # Gateway 1 of the 12-agent ring monitors 1, 2 and 12: its status frame has the three
    # slots in ascending order, and the masks a bit per slot, not per agent id.
    path = tmp_path / "ring.dbc"
    path.write_text(dbc_text(replicated_system(12, "ring")), encoding="utf-8")
    codec = FrameCodec(path, (1, 2, 3))
    assert codec.status_slots(1) == (1, 2, 12)
    states = {1: AgentState.OK, 2: AgentState.FAULT, 12: AgentState.FAULT}
    encoded = codec.encode_status(1, 5, 6, states, test_failed=1 << 11)
    decoded = load(path.read_text(encoding="utf-8")).decode_message(
        0x121, encoded.message.data, decode_choices=False
    )
    assert (decoded["FaultMask"], decoded["TestFailed"]) == (0b110, 0b100)
    assert (decoded["State_A1"], decoded["State_A2"], decoded["State_A12"]) == (0, 1, 1)
    frame = codec.decode(encoded.message)
    assert frame is not None and frame.states == states  # type: ignore[union-attr]
    assert frame.fault_mask == (1 << 1) | (1 << 11)  # type: ignore[union-attr]
    assert frame.test_failed == 1 << 11  # type: ignore[union-attr]


def test_a_frame_that_cannot_hold_the_system_is_refused_with_the_numbers() -> None:
    # Six agents all-to-all: each residual frame needs 12 + 6 x 16 = 108 bits.
    with pytest.raises(ConfigError) as info:
        generate_bus(replicated_system(6, "complete"))
    text = str(info.value)
    assert "GW_Residual_1" in text and "108" in text and "64" in text and "--fd" in text
    fd = generate_bus(replicated_system(6, "complete"), BusLayout(fd=True)).database
    assert fd.get_message_by_name("GW_Residual_1").length == 16


def test_a_frame_period_that_is_not_whole_milliseconds_is_refused() -> None:
    data = dict(read_yaml(Path("gateway/presets/paper.yaml")))
    data["frame_period"] = 0.0015
    with pytest.raises(ConfigError, match=r"whole number of milliseconds.*0\.0015"):
        generate_bus(system_from_mapping(data))


def test_fd_layout_names_the_bus_and_its_data_rate() -> None:
    db = load(dbc_text(load_system("gateway/presets/six.yaml"), BusLayout(fd=True)))
    assert db.dbc is not None
    assert db.dbc.attributes["BusType"].value == "CAN FD"
    assert db.buses[0].baudrate == 1_000_000
    assert all(m.dbc is not None and m.dbc.attributes["CANFD_BRS"].value == 1 for m in db.messages)
    with pytest.raises(ConfigError, match="data_bitrate"):
        BusLayout(fd=True, data_bitrate=500_000)


def test_hil_fdi_dbc_writes_the_file_and_refuses_what_does_not_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "six_fd.dbc"
    assert main(["dbc", "--config", "gateway/presets/six.yaml", "--fd", "--out", str(out)]) == 0
    assert "FCC_Command" in capsys.readouterr().out
    assert load(out.read_text(encoding="utf-8")).get_message_by_name("FCC_Command").length == 16
    # by default the layout the nodes make from the configuration: CAN FD for six agents
    out = tmp_path / "six_default.dbc"
    assert main(["dbc", "--config", "gateway/presets/six.yaml", "--out", str(out)]) == 0
    assert "layout: CAN FD, the one the rig's nodes use" in capsys.readouterr().out
    assert out.read_bytes() == system_dbc_text(load_system("gateway/presets/six.yaml")).encode()
    out = tmp_path / "six.dbc"
    assert (
        main(["dbc", "--config", "gateway/presets/six.yaml", "--classic", "--out", str(out)]) == 0
    )
    printed = capsys.readouterr()
    assert "124.2% worst case" in printed.out  # 9,200 frames/s x 135 bits
    assert "over the limit of 80%" in printed.err and "frame period of at least" in printed.err


def test_the_codec_says_why_it_cannot_run_a_classic_layout_with_two_command_frames(
    tmp_path: Path,
) -> None:
    path = tmp_path / "six.dbc"
    path.write_text(dbc_text(load_system("gateway/presets/six.yaml")), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        FrameCodec(path, (1, 2, 3, 4, 5, 6))
    text = str(info.value)
    assert "FCC_Command.'U4', FCC_Command.'U5', FCC_Command.'U6' (in FCC_Command_2" in text
    assert "hil-fdi dbc --fd" in text
    FrameCodec(path, (1, 2, 3))  # the agents whose commands the SYNC carries still load


def test_the_id_plan_follows_the_highest_agent_id_not_the_count() -> None:
    # Agents 1, 2 and 20: the blocks are 32 ids wide, so ECU_Position_20 does not land on a
    # status frame's id.
    data = dict(read_yaml(Path("gateway/presets/paper.yaml")))
    data["agents"] = [dict(a) for a in data["agents"]]
    data["agents"][2]["id"] = 20
    data.pop("topology", None)
    db = load(dbc_text(system_from_mapping(data)))
    ids = {m.name: m.frame_id for m in db.messages}
    assert len(set(ids.values())) == len(ids)
    assert ids["ECU_Position_20"] == 0x100 + 32 + 20 and ids["GW_Status_1"] == 0x100 + 64 + 1
    assert ids["GW_Residual_20"] == 0x100 + 96 + 20 <= 0x7FF

"""The bench's floors: the reference cycle does the product's arithmetic, and the regression
check of ``hil-fdi bench --check`` compares ratios only."""

from __future__ import annotations

import json
from pathlib import Path

import cantools
import numpy as np
import pytest

from gateway.bus.codec import default_dbc_path
from gateway.cli import main
from gateway.fdi.thresholds import Thresholds
from gateway.logs.cost import rig_cost, shortened
from gateway.model.system import SystemConfig
from gateway.runtime.bench import bus_fanout, cycle_against_floor, gateway_frames
from gateway.runtime.floors import reference_cycle, regressions
from gateway.synthesis.design import FilterDesign
from gateway.workflows import hil_codec, hil_scenario


def test_the_reference_cycle_gives_the_products_residuals_on_the_same_frames(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    codec = hil_codec(system)
    _, signals = hil_scenario(system, None)
    frames = gateway_frames(system, codec, signals, 400)
    result = cycle_against_floor(system, codec, designs, thresholds, frames, repeats=1)
    # Same frames, same filter: equal but for the order of the sums in one fused product.
    assert 0.0 <= result.floor.residual_error < 1e-9
    assert result.frames_in == 4.0  # the SYNC and three positions per cycle
    assert result.product.units == result.floor.timing.units == 400
    assert result.decode.product.units == result.decode.cantools.units == 1600
    assert result.ratio > 0 and result.decode.ratio > 0


def test_the_residual_check_measures_the_difference(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    """Against residuals of zero, the check reports the largest residual itself; where the
    product evaluated nothing (NaN), there is nothing to compare."""
    codec = hil_codec(system)
    _, signals = hil_scenario(system, None)
    frames = gateway_frames(system, codec, signals, 200)
    db = cantools.database.load_file(str(default_dbc_path()), database_format="dbc", strict=True)
    assert isinstance(db, cantools.database.can.Database)
    g = thresholds.gateways[1]

    def error(against: np.ndarray) -> float:
        floor = reference_cycle(
            db, codec, designs[1], g, thresholds.persistence, frames, against, 1
        )
        return floor.residual_error

    assert error(np.zeros((200, 3))) > 1e-4  # the healthy residual's own size
    assert np.isnan(error(np.full((200, 3), np.nan)))


def test_a_ratio_more_than_twice_its_baseline_is_a_regression() -> None:
    baseline = {"gateway_cycle": 5.0, "decode": 1.0}
    assert regressions({"gateway_cycle": 9.9, "decode": 0.5}, baseline) == []
    problems = regressions({"gateway_cycle": 10.1, "decode": 1.0}, baseline)
    assert problems == ["gateway_cycle: ratio 10.1, expected at most 2 x the baseline's 5"]
    assert regressions({"gateway_cycle": float("nan"), "decode": 1.0}, baseline)  # NaN fails
    assert regressions({"decode": 1.0}, baseline) == [
        "gateway_cycle: in the baseline, not measured"
    ]
    assert regressions({**baseline, "new": 1.0}, baseline) == [
        "new: measured (1), not in the baseline"
    ]


def test_bench_check_fails_on_a_regressed_ratio_and_passes_within_the_factor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    figures = tmp_path / "now.json"
    assert (
        main(
            [
                "bench",
                "--cycles",
                "300",
                "--repeats",
                "1",
                "--rig-seconds",
                "0",
                "--json",
                str(figures),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "against the floor" in out and "gateway cycle, recording" in out
    written = json.loads(figures.read_text())
    assert written["cycles"] == 300
    assert set(written["ratios"]) == {"gateway_cycle", "decode", "bus_fanout"}
    # A baseline 10x better than anything measured: every ratio regressed.
    tight = tmp_path / "tight.json"
    ratios = {k: v / 10 for k, v in written["ratios"].items()}
    tight.write_text(json.dumps({**written, "ratios": ratios}))
    argv = ["bench", "--cycles", "300", "--repeats", "1", "--rig-seconds", "0", "--check"]
    argv.append(str(tight))
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "REGRESSED gateway_cycle" in err and "REGRESSED decode" in err
    assert "REGRESSED bus_fanout" in err
    # A baseline 10x worse: within the factor.
    loose = tmp_path / "loose.json"
    ratios = {k: v * 10 for k, v in written["ratios"].items()}
    loose.write_text(json.dumps({**written, "ratios": ratios}))
    assert main([*argv[:-1], str(loose)]) == 0
    assert "every ratio within 2x" in capsys.readouterr().out
    # A baseline of other cycles is refused, not compared.
    argv[2] = "200"
    assert main([*argv[:-1], str(loose)]) == 2
    assert "made with --cycles 300, this run has 200" in capsys.readouterr().err


def test_the_bus_fanout_times_both_buses_on_the_same_frames(system: SystemConfig) -> None:
    """Every frame reaches every receiver on both buses (a missing one raises), and the bus
    objects are shut down after (the no_leaks fixture checks both buses' channels)."""
    codec = hil_codec(system)
    _, signals = hil_scenario(system, None)
    frames = [m for cycle in gateway_frames(system, codec, signals, 50) for m in cycle]
    fanout = bus_fanout(frames, 6, 2)
    assert fanout.receivers == 6
    assert fanout.embedded.units == fanout.virtual.units == 200
    assert len(fanout.embedded.seconds) == len(fanout.virtual.seconds) == 2
    assert fanout.ratio == fanout.embedded.best / fanout.virtual.best > 0


def test_the_rig_is_timed_on_the_first_seconds_of_the_scenario(
    system: SystemConfig, designs: dict[int, FilterDesign], thresholds: Thresholds
) -> None:
    scenario, _ = hil_scenario(system, None)
    short = shortened(scenario, 0.3)
    assert short.duration == 0.3 and all(f.onset < 0.3 for f in short.faults)
    assert len(short.faults) < len(scenario.faults)  # the later ones dropped
    assert shortened(scenario, None) is scenario and shortened(scenario, 1e9) is scenario
    rig = rig_cost(system, designs, thresholds, short)
    assert rig.cycles == 300 and rig.simulated == pytest.approx(0.3)
    # The SYNC and three positions each cycle, and the gateways' status and residual frames.
    assert rig.frames > 4 * 300
    assert rig.demo.units == rig.replay.units == 300
    assert all(x > 0 for x in (*rig.times_real_time(rig.demo), *rig.times_real_time(rig.replay)))


def test_the_cantools_floor_makes_the_codecs_frame_values(system: SystemConfig) -> None:
    """The decode floor does the codec's whole work: the frames it builds from cantools' values
    are the codec's, field for field."""
    from gateway.runtime.floors import _builder

    codec = hil_codec(system)
    _, signals = hil_scenario(system, None)
    db = cantools.database.load_file(str(default_dbc_path()), database_format="dbc", strict=True)
    assert isinstance(db, cantools.database.can.Database)
    frames = [m for batch in gateway_frames(system, codec, signals, 50) for m in batch]
    for msg in frames:
        build = _builder(codec, msg.arbitration_id)
        assert build is not None
        values = db.get_message_by_frame_id(msg.arbitration_id).decode(
            bytes(msg.data), decode_choices=False
        )
        assert build(values) == codec.decode(msg)  # type: ignore[arg-type]
    assert _builder(codec, codec.frame_id("status", 1)) is None

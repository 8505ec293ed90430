"""The sequential test in the gateway: calibrated by ``hil-fdi calibrate --decision cusum``,
kept in the thresholds file, run by every gateway on the embedded bus, its verdicts decoded
with cantools from the GW_Status frames, for scenarios written for these tests."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from status_tap import fault_episodes, tapped_run

from gateway.cli import main
from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.store.artifacts import load_thresholds, save_thresholds
from gateway.synthesis.design import FilterDesign

JAM = Scenario(
    "test-jam", duration=8.0, faults=(FaultSpec(3, "jam", onset=2.0, size=0.0),), seed=41
)


def _step(size: float) -> Scenario:
    return Scenario(
        f"test-step-{size:g}",
        duration=6.0,
        faults=(FaultSpec(1, "step", onset=2.0, size=size),),
        seed=43,
    )


def _first_fault(history: list[tuple[int, str, bool]]) -> int | None:
    return next((c for c, s, _ in history if s == "FAULT"), None)


def test_the_thresholds_file_keeps_the_sequential_test(
    tmp_path: Path,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    cusum_thresholds: Thresholds,
) -> None:
    path = tmp_path / "thresholds.json"
    save_thresholds(path, cusum_thresholds)
    loaded = load_thresholds(path, system, designs)
    for i, g in cusum_thresholds.gateways.items():
        a, b = g.cusum, loaded.gateways[i].cusum
        assert a is not None and b is not None
        assert a.shifts == b.shifts
        for name in ("mean", "ar", "sigma"):
            assert np.array_equal(getattr(a.whitening, name), getattr(b.whitening, name))
        assert np.array_equal(a.limit, b.limit) and np.array_equal(a.observed_sup, b.observed_sup)
        np.testing.assert_allclose(a.limit, 1.25 * a.observed_sup)
        assert a.resonators is not None and a.resonators == b.resonators
        assert a.resonators.time_constant == 1000.0 and len(a.resonators.frequencies) == 37
    # What a gateway and the demo say when they start.
    assert loaded.decision() == (
        "the CUSUM bank and 37 oscillation resonators (0.001..0.01 per cycle, time constant"
        " 1000 cycles) on each whitened residual (order 8, shifts 0.01, 0.03, 0.1), 3 of 5 cycles"
    )
    # A file written before the resonators: the CUSUMs alone, as they were calibrated.
    data = json.loads(path.read_text(encoding="utf-8"))
    for g in data["gateways"]:
        del g["cusum"]["oscillation"]
    path.write_text(json.dumps(data), encoding="utf-8")
    older = load_thresholds(path, system, designs)
    assert all(g.cusum is not None and g.cusum.resonators is None for g in older.gateways.values())
    assert older.decision().startswith("the CUSUM bank on each whitened residual (order 8")


def test_a_jam_is_one_fault_held_while_it_lasts(
    system: SystemConfig, designs: dict[int, FilterDesign], cusum_thresholds: Thresholds
) -> None:
    tap = tapped_run(system, designs, cusum_thresholds, JAM)
    onset = round(2.0 / system.frame_period)
    for gateway in system.agent_ids:
        h = tap.history(gateway, 3)
        assert fault_episodes(h) == 1, gateway
        first = _first_fault(h)
        assert first is not None and onset <= first < onset + 300, (gateway, first)
        assert all(s == "FAULT" for c, s, _ in h if c >= first), gateway
        for other in (1, 2):
            assert fault_episodes(tap.history(gateway, other)) == 0, (gateway, other)


def test_the_sequential_test_finds_a_small_step_the_bands_miss(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    cusum_thresholds: Thresholds,
) -> None:
    """A step of 0.02 on agent 1 for 4 s: inside the bands (their half-width is ~0.045),
    found by the CUSUM, by every gateway, and blamed on agent 1 only."""
    scenario = _step(0.02)
    onset = round(2.0 / system.frame_period)
    with_bands = tapped_run(system, designs, thresholds, scenario)
    with_cusum = tapped_run(system, designs, cusum_thresholds, scenario)
    assert thresholds.decision() == "each residual against its band, 3 of 5 cycles"
    for gateway in system.agent_ids:
        assert _first_fault(with_bands.history(gateway, 1)) is None, gateway
        first = _first_fault(with_cusum.history(gateway, 1))
        assert first is not None and onset <= first < onset + 2_000, (gateway, first)
        for other in (2, 3):
            assert fault_episodes(with_cusum.history(gateway, other)) == 0, (gateway, other)


def test_the_resonators_find_an_oscillation_the_cusums_alone_miss(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    cusum_thresholds: Thresholds,
) -> None:
    """An oscillation of 0.03 at 5 Hz on agent 1 for 6 s: its mean is 0, so the CUSUMs see
    nothing; the 5 Hz resonator finds it, in every gateway, blamed on agent 1 only."""
    scenario = Scenario(
        "test-oscillation",
        duration=8.0,
        faults=(FaultSpec(1, "oscillation", onset=2.0, size=0.03, frequency_hz=5.0),),
        seed=47,
    )
    onset = round(2.0 / system.frame_period)
    cusums_alone = dataclasses.replace(
        cusum_thresholds,
        gateways={
            i: dataclasses.replace(g, cusum=dataclasses.replace(g.cusum, resonators=None))
            for i, g in cusum_thresholds.gateways.items()
            if g.cusum is not None
        },
    )
    with_resonators = tapped_run(system, designs, cusum_thresholds, scenario)
    without = tapped_run(system, designs, cusums_alone, scenario)
    for gateway in system.agent_ids:
        assert _first_fault(without.history(gateway, 1)) is None, gateway
        first = _first_fault(with_resonators.history(gateway, 1))
        assert first is not None and onset <= first < onset + 4_000, (gateway, first)
        for other in (2, 3):
            assert fault_episodes(with_resonators.history(gateway, other)) == 0, (gateway, other)


def test_calibrate_cli_writes_the_sequential_test(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], system: SystemConfig
) -> None:
    out = tmp_path / "thr.json"
    design = tmp_path / "design.json"
    args = ["calibrate", "--runs", "2", "--duration", "5", "--design", str(design)]
    code = main([*args, "--decision", "cusum", "--cusum-shifts", "0.02,0.2", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "CUSUM limit" in text and "shifts 0.02, 0.2" in text
    from gateway.store.artifacts import load_designs

    loaded = load_thresholds(out, system, load_designs(design, system))
    assert all(
        g.cusum is not None and g.cusum.shifts == (0.02, 0.2) for g in loaded.gateways.values()
    )
    again = ["--decision", "cusum", "--cusum-oscillation-hz", "2,5", "--out", str(out)]
    assert main([*args, *again, "--cusum-oscillation-time", "0.5"]) == 0
    assert "2 resonators 2..5 Hz, 0.5 s" in capsys.readouterr().out
    loaded = load_thresholds(out, system, load_designs(design, system))
    for g in loaded.gateways.values():
        assert g.cusum is not None and g.cusum.resonators is not None
        assert g.cusum.resonators.frequencies == (0.002, 0.005)
        assert g.cusum.resonators.time_constant == 500.0
    none = ["--decision", "cusum", "--cusum-oscillation-hz", "none", "--out", str(out)]
    assert main([*args, *none]) == 0
    assert "no resonators" in capsys.readouterr().out
    loaded = load_thresholds(out, system, load_designs(design, system))
    assert all(g.cusum is not None and g.cusum.resonators is None for g in loaded.gateways.values())


@pytest.mark.parametrize("shifts", ["0.1,-1", "x", ""])
def test_calibrate_cli_refuses_bad_shifts(capsys: pytest.CaptureFixture[str], shifts: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "--decision", "cusum", "--cusum-shifts", shifts])
    assert exc.value.code == 2
    assert "expected comma-separated numbers > 0, e.g. 0.01,0.03,0.1" in capsys.readouterr().err
